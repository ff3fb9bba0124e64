# Trains only at an older qntrpo, its options retired: initial_hessian (qntrpo at commit 2d34c5c trains qntrpo-zoo-guardstop-ratio20-fisher). This qntrpo reports and evaluates its runs (docs/results/ratio-screen-1m/runs.tar.gz).
# A screen around the ratio-guard configuration of experiments/ratio-guard-1m.yaml (the guard stop with
# --ratio-limit 20), whose steps end at the ratio guard in nearly every inner loop and so take less KL per
# iteration than the zoo TRPO: 0.0043 against 0.0050 on Walker2d-v5, 0.0047 against 0.026 on
# HalfCheetah-v5. A larger ratio limit c (50, 100) lets the step grow towards the KL guard, a smaller
# one (10, HalfCheetah only, after the larger ones lost there) shortens it further. The guarded step's
# inner steps are the dogleg's scaled gradient steps -βF⁻¹∇f, whose length β the model B sets; B₀ = the
# damped Fisher (initial_hessian fisher; the fair-test issue's part 3) makes that model TRPO's quadratic
# one (β = 1) and lets BFGS correct it from there. 1M steps, seeds 0-1: a screen,
# to choose what to confirm. The c = 20 and trpo-zoo cells are those of experiments/headline.yaml and
# parity.yaml.
# Reproduce: qntrpo sweep experiments/ratio-screen-1m.yaml --out runs/parity --workers 2 --report docs/results/ratio-screen-1m
envs:
  HalfCheetah-v5:
    qntrpo-zoo-guardstop-ratio20: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-zoo-guardstop-ratio50: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-zoo-guardstop-ratio100: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-zoo-guardstop-ratio20-fisher: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-zoo-guardstop-ratio10: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
  Walker2d-v5:
    skip: [qntrpo-zoo-guardstop-ratio10]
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
  qntrpo-zoo-guardstop-ratio50: {<<: *ratio, ratio_limit: 50}
  qntrpo-zoo-guardstop-ratio100: {<<: *ratio, ratio_limit: 100}
  qntrpo-zoo-guardstop-ratio20-fisher: {<<: *ratio, initial_hessian: fisher}
  qntrpo-zoo-guardstop-ratio10: {<<: *ratio, ratio_limit: 10}
  trpo-zoo: {algo: trpo, preset: zoo}
seeds: 2
total_steps: 1000000
thresholds: {Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
