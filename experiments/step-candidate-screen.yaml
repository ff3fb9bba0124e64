# Screen of QNTRPO with TRPO's step beside QNTRM's (the step issue), on the four development tasks, 300k
# steps, seeds 0-1: it chooses what to confirm at 1M steps; it is not a finding.
# The curvature study (docs/results/curvature/reading.md) found that a guard, not the model, ends QNTRPO's
# inner loop, and that on the high-dimensional tasks it ends it below TRPO's KL. Two ways to keep QNTRPO's
# step from gaining less than TRPO's, both with the rest of the defaults:
# - qntrpo-compare: TRPO's step from θ_old (the natural gradient scaled to the final KL check's bound, TRPO's
#   line search) is taken beside QNTRM's, and the one that gains more surrogate is kept (the trust region's
#   Cauchy decrease: the step is never worse on the model than the steepest step to the boundary).
# - qntrpo-start: QNTRM starts from TRPO's step, its guards and the final check still measured from θ_old.
# - qntrpo is the library's defaults and trpo-zoo our TRPO with the zoo preset; their runs are the curvature
#   screen's (docs/results/curvature-screen/runs.tar.gz, the same settings): unpack it into runs/step-candidate-screen
#   and only the two new lines train.
# HalfCheetah-v5 gets the zoo's target KL of 0.04 on every line, as in the benchmark.
# Reproduce: qntrpo sweep experiments/step-candidate-screen.yaml --out runs/step-candidate-screen --workers 2 --report docs/results/step-candidate-screen
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5:
    qntrpo: &cheetah {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-compare: *cheetah
    qntrpo-start: *cheetah
  Ant-v5: {}
algos:
  qntrpo: {algo: qntrpo}
  qntrpo-compare: {algo: qntrpo, trpo_candidate: compare}
  qntrpo-start: {algo: qntrpo, trpo_candidate: start}
  trpo-zoo: {algo: trpo, preset: zoo}
seeds: 2
total_steps: 300000
thresholds: {Hopper-v5: 1000, Walker2d-v5: 1000, HalfCheetah-v5: 1000, Ant-v5: 1000}
budgets: [100000, 200000, 300000]
eval_episodes: 10
