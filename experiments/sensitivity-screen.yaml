# The sensitivity study the paper names as future work ("the stability of the proposed algorithm to the
# size of trust region radius and batch size"; the fair-test issue's part 2), on the zoo engine: our best
# QNTRPO, the library's defaults (the ratio-guard configuration of experiments/ratio-guard-1m.yaml with
# Powell-damped BFGS and B₀ = σI, the -powell line of experiments/bfgs-1m.yaml: the guard stop with
# --ratio-limit 20, inner KL guard and final check 0.01, HalfCheetah-v5 0.04) over the inner radius δ̄ and
# the batch size, and over the inner iterations K; our TRPO over its step size max_kl and the batch size.
# On Hopper-v5 the δ̄ grid gave the same runs bit for bit at 0.2, 0.4 and 0.8, and K 20 the same as K 10:
# the guards end the inner loop before the radius, doubling from δ₀ = 0.01, passes 0.048. So on Walker2d-v5
# and HalfCheetah-v5 QNTRPO's grid is the batch alone (qntrpo-b), and on all three the radius that does
# bind, δ₀ (qntrpo-r0; δ₀ 0.01 is the defaults' point of the other grids).
# A grid over one or two settings gets a heatmap of the final return and of the AUC per task in the report.
# 96 runs of 300k steps (2 seeds). Ran on 2026-12-15 on a 2-core AMD EPYC, two at a time: 97 minutes,
# 34 for Hopper-v5's first 32 runs with the δ̄ grid, 63 for the 64 others (two Walker2d-v5 runs of the δ̄
# grid, made before it was dropped there, are not in the report). The runs are not packed (18.7 MB): the
# report's metrics.json has their numbers, and the command regenerates them. A screen, to choose what to
# confirm at 1M steps with 5 seeds; it is not a finding.
# Reproduce: qntrpo sweep experiments/sensitivity-screen.yaml --out runs/sensitivity --workers 2 --report docs/results/sensitivity-screen
envs:
  Hopper-v5:
    skip: [qntrpo-b]
  Walker2d-v5:
    skip: [qntrpo, qntrpo-k]
  HalfCheetah-v5:
    skip: [qntrpo, qntrpo-k]
    qntrpo-b: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-r0: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
algos:
  qntrpo: &defaults
    algo: qntrpo
    preset: zoo
    max_radius: 0.4
    inner_iterations: 10
    final_kl_limit: 0.01
    inner_kl_limit: 0.01
    guard_stop: true
    ratio_limit: 20
    curvature_test: powell
    scale_initial_hessian: true
    grid: {max_radius: [0.2, 0.4, 0.8], batch_size: [2048, 5000]}
  qntrpo-k: {<<: *defaults, grid: {inner_iterations: [5, 20]}}
  qntrpo-b: {<<: *defaults, grid: {batch_size: [2048, 5000]}}
  qntrpo-r0: {<<: *defaults, grid: {initial_radius: [0.0025, 0.005, 0.02, 0.04]}}
  trpo-zoo:
    algo: trpo
    preset: zoo
    grid: {max_kl: [0.005, 0.01, 0.02, 0.04], batch_size: [2048, 5000]}
seeds: 2
total_steps: 300000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [100000, 200000, 300000]
eval_episodes: 10
