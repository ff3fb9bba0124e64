# The headline (the fair-test issue): the best QNTRPO configuration of the screens, our TRPO with the zoo
# preset and sb3-contrib's TRPO with the rl-zoo settings, 1M steps, 5 seeds, the same final evaluation
# (10 deterministic episodes) and AUC (mean training return over the run) for all.
# qntrpo-zoo-guardstop-ratio20-powell is the library's defaults: the third screen's best
# (docs/results/ratio-guard-1m; the zoo engine, δ̄ 0.4, K 10, the inner KL guard and the final check at
# TRPO's target, 0.01 per action dimension, HalfCheetah 0.04, the ratio guard at 20 and the guard stop)
# with the BFGS model of experiments/bfgs-1m.yaml's -powell line (Powell's damping, B₀ = σI rescaled by
# the first pair). qntrpo-zoo-guardstop-ratio20 is the same with the paper's model (sᵀy ≥ 1e-3, B₀ = I),
# the defaults before it.
# qntrpo-zoo-innerkl is the second screen's best (docs/results/guard-screen), the same without the ratio
# guard and the guard stop; qntrpo-zoo is the first screen's best (docs/results/fair-screen), without any
# guard, its HalfCheetah cells left out when the guard superseded it.
# trpo-zoo-kl0.02 is our TRPO at the sensitivity study's best step on Hopper-v5 (max_kl 0.02, twice the
# zoo's; experiments/sensitivity-1m.yaml, whose runs it reuses, packed in
# docs/results/sensitivity-1m/runs.tar.gz): on Hopper-v5 the best TRPO of ours, on the other tasks the zoo's.
# The trpo-zoo and sb3-trpo cells are those of experiments/parity.yaml (the same settings): sweeping into
# the parity directory reuses them (qntrpo unpack docs/results/parity/runs.tar.gz --out runs/parity; the
# QNTRPO runs are docs/results/headline/qntrpo-ratio-runs.tar.gz, qntrpo-innerkl-runs.tar.gz,
# qntrpo-runs.tar.gz and qntrpo-powell-runs.tar.gz, whose seeds 0-2 are in docs/results/bfgs-1m/runs.tar.gz,
# to unpack elsewhere and move into the same tree). The -powell seeds 3-4 ran on 2026-12-15 on a 2-core AMD
# EPYC, 6 runs in about 25 minutes.
# Reproduce: qntrpo sweep experiments/headline.yaml --out runs/parity --workers 2 --report docs/results/headline
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5:
    skip: [qntrpo-zoo]
    qntrpo-zoo-guardstop-ratio20: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-zoo-guardstop-ratio20-powell: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-zoo-innerkl: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
algos:
  qntrpo-zoo-guardstop-ratio20: &ratio
    algo: qntrpo
    preset: zoo
    max_radius: 0.4
    inner_iterations: 10
    final_kl_limit: 0.01
    inner_kl_limit: 0.01
    guard_stop: true
    ratio_limit: 20
  qntrpo-zoo-guardstop-ratio20-powell: {<<: *ratio, curvature_test: powell, scale_initial_hessian: true}
  qntrpo-zoo-innerkl:
    algo: qntrpo
    preset: zoo
    max_radius: 0.4
    inner_iterations: 10
    final_kl_limit: 0.01
    inner_kl_limit: 0.01
  qntrpo-zoo: {algo: qntrpo, preset: zoo, final_kl_limit: 0.01, max_radius: 0.4, inner_iterations: 10}
  trpo-zoo: {algo: trpo, preset: zoo}
  trpo-zoo-kl0.02: {algo: trpo, preset: zoo, max_kl: 0.02}
  sb3-trpo: {}
seeds: 5
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
