# Trains only at an older qntrpo, its options retired: quadratic_model (qntrpo at commit fcf9f36 trains qntrpo-structured). This qntrpo reports and evaluates its runs (docs/results/curvature-screen/runs.tar.gz).
# Screen of a step that uses the surrogate's curvature (the step issue's design 1), on the four development
# tasks, 300k steps, seeds 0-1: it chooses what to confirm at 1M steps; it is not a finding.
# docs/results/curvature/reading.md measured why today's quasi-Newton step does no work: along the inner
# steps the surrogate curves down (sᵀy < 0 in most inner iterations), which no positive definite model
# can hold, so the dogleg ends on its gradient leg.
# - qntrpo is the library's defaults (Powell-damped BFGS with the dogleg, the ratio guard at c = 20, the
#   inner KL guard and final check at 0.01 per action dimension, the guard stop).
# - qntrpo-structured: the model B = λF + S (the damped Fisher scaled by TRPO's λ for the inner KL guard's
#   bound, plus an SR1 correction that may curve down) with Steihaug–Toint CG, which follows negative
#   curvature to the boundary; no ratio guard. Everything else is the defaults'.
# - trpo-zoo is our TRPO with the zoo preset, the benchmark's TRPO.
# HalfCheetah-v5 gets the zoo's target KL of 0.04 on every line, as in the benchmark.
# Reproduce: qntrpo sweep experiments/curvature-screen.yaml --out runs/curvature-screen --workers 2 --report docs/results/curvature-screen
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5:
    qntrpo: &cheetah {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-structured: *cheetah
  Ant-v5: {}
algos:
  qntrpo: {algo: qntrpo}
  qntrpo-structured: {algo: qntrpo, quadratic_model: structured, ratio_limit: null}
  trpo-zoo: {algo: trpo, preset: zoo}
seeds: 2
total_steps: 300000
thresholds: {Hopper-v5: 1000, Walker2d-v5: 1000, HalfCheetah-v5: 1000, Ant-v5: 1000}
budgets: [100000, 200000, 300000]
eval_episodes: 10
