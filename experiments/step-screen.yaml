# Trains only at an older qntrpo, its options retired: ratio_quantile (qntrpo at commit 6f196ce trains qntrpo-quantile99); state_kl_limit (qntrpo at commit 6f196ce trains qntrpo-statekl0.2); carry_radius (qntrpo at commit 6f196ce trains qntrpo-carry). This qntrpo reports and evaluates its runs (docs/results/step-screen/runs.tar.gz).
# Screen of QNTRPO steps that bound each sample or state without stopping the whole step, and of a
# trust-region radius carried between policy steps. These are the levers of the benchmark issue's first
# part, on the three development tasks, 300k steps, seeds 0-1. The settings of the benchmark are chosen
# here and frozen before it runs.
#
# qntrpo is the library's defaults: the zoo engine, δ̄ 0.4, K 10, Powell-damped BFGS, the inner KL guard and
# final check at 0.01 per action dimension, the ratio guard at c = 20 on every sample, and the guard stop.
# Each other qntrpo line changes one thing:
# - -quantile99: the ratio guard bounds the 99th percentile of |log π/π_old|, not the largest, so the
#   furthest 1% of the samples may pass c.
# - -statekl0.2: the ratio guard is replaced by a per-state KL guard. No state's KL(π_old‖π) may exceed 0.2
#   per action dimension. TRPO's step late in a Walker2d run has a largest per-state KL of 0.14
#   (docs/results/ratios-bfgs), and the inner-KL-guard-only step has 0.77.
# - -carry: each policy step's QNTRM starts at the radius the last one ended with, within [δ₀, δ̄],
#   instead of at δ₀ = 0.01.
# trpo-zoo is our TRPO with the zoo preset. HalfCheetah-v5 gets the zoo's target KL of 0.04 on every line:
# the preset gives it to TRPO, and the spec gives it to QNTRPO's KL guard and final check.
# Reproduce: qntrpo sweep experiments/step-screen.yaml --out runs/step-screen --workers 2 --report docs/results/step-screen
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5:
    qntrpo: &cheetah {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-quantile99: *cheetah
    qntrpo-statekl0.2: *cheetah
    qntrpo-carry: *cheetah
algos:
  qntrpo: {algo: qntrpo}
  qntrpo-quantile99: {algo: qntrpo, ratio_quantile: 0.99}
  qntrpo-statekl0.2: {algo: qntrpo, ratio_limit: null, state_kl_limit: 0.2}
  qntrpo-carry: {algo: qntrpo, carry_radius: true}
  trpo-zoo: {algo: trpo, preset: zoo}
seeds: 2
total_steps: 300000
thresholds: {Hopper-v5: 1000, Walker2d-v5: 1000, HalfCheetah-v5: 1000}
budgets: [100000, 200000, 300000]
eval_episodes: 10
