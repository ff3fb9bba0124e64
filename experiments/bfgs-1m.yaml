# Trains only at an older qntrpo, its options retired: curvature_test=cosine (qntrpo at commit 2d34c5c trains qntrpo-zoo-guardstop-ratio20-bfgs); initial_hessian (qntrpo at commit 2d34c5c trains qntrpo-zoo-guardstop-ratio20-fisher). This qntrpo reports and evaluates its runs (docs/results/bfgs-1m/runs.tar.gz).
# The quasi-Newton model at work, at 1M steps (the fair-test issue's part 3): the ratio-guard configuration
# of experiments/ratio-guard-1m.yaml (the guard stop with --ratio-limit 20, the zoo engine, δ̄ 0.4, K 10)
# with a BFGS model that learns, against the same configuration with the paper's model (sᵀy ≥ κ = 1e-3,
# B₀ = I), which takes a pair in few inner iterations. The guarded step's inner steps are the dogleg's
# scaled gradient steps −βF⁻¹∇f, whose length β the model B sets, so what B learns changes each step.
#   -bfgs:   the scale-free test sᵀy ≥ κ‖s‖‖y‖ and B₀ = σI rescaled to yᵀy/sᵀy with the first pair;
#   -powell: Powell's damping (every pair enters, B shrinks where the surrogate curves down), B₀ rescaled;
#   -fisher: B₀ = the damped Fisher, the paper's test (TRPO's quadratic model, corrected by BFGS).
# Seeds 0-2 on Hopper-v5, Walker2d-v5 and HalfCheetah-v5 (the ratio guard's per-task KL limit 0.04 on
# HalfCheetah, as in its own spec). The qntrpo-zoo-guardstop-ratio20 and trpo-zoo cells are those of
# ratio-guard-1m and parity.yaml, and the -fisher cell's seeds 0-1 on Walker2d and HalfCheetah those of
# ratio-screen-1m: sweeping into their directory reuses them. The cells run env by env in the order
# listed, the -fisher seeds last within each task.
# Ran on 2026-12-15 on a 2-core AMD EPYC, about 80 minutes: every cell but Hopper-v5's -fisher seeds 0-2,
# which the next stage runs. The 20 new complete runs are packed in docs/results/bfgs-1m/runs.tar.gz
# (5.0 MB); the report was made from the complete runs.
# Reproduce: qntrpo sweep experiments/bfgs-1m.yaml --out runs/parity --workers 2 --report docs/results/bfgs-1m
envs:
  Walker2d-v5: {}
  HalfCheetah-v5:
    qntrpo-zoo-guardstop-ratio20: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-zoo-guardstop-ratio20-bfgs: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-zoo-guardstop-ratio20-powell: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-zoo-guardstop-ratio20-fisher: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
  Hopper-v5: {}
algos:
  trpo-zoo: {algo: trpo, preset: zoo}
  qntrpo-zoo-guardstop-ratio20: &ratio
    algo: qntrpo
    preset: zoo
    max_radius: 0.4
    inner_iterations: 10
    final_kl_limit: 0.01
    inner_kl_limit: 0.01
    guard_stop: true
    ratio_limit: 20
  qntrpo-zoo-guardstop-ratio20-bfgs: {<<: *ratio, curvature_test: cosine, scale_initial_hessian: true}
  qntrpo-zoo-guardstop-ratio20-powell: {<<: *ratio, curvature_test: powell, scale_initial_hessian: true}
  qntrpo-zoo-guardstop-ratio20-fisher: {<<: *ratio, initial_hessian: fisher}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
