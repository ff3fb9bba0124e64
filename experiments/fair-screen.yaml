# Trains only at an older qntrpo, its options retired: holdout_fraction (qntrpo at commit 2b650ba trains qntrpo-zoo-holdout); curvature_test=cosine (qntrpo at commit 2d34c5c trains qntrpo-zoo-bfgs). This qntrpo reports and evaluates its runs (docs/results/fair-screen/runs.tar.gz).
# Screen of the fair test (issue: the fair test of the paper's claim): QNTRPO on the engine of the parity
# report (the zoo preset: batch 2048, λ 0.95, normalised rewards, Adam critic) against our TRPO with the
# same preset, both bounded by the same KL per iteration — QNTRPO's final KL check at sb3-contrib's target 0.01 per
# action dimension, TRPO's max_kl 0.01 — so that what differs is the step rule, not the step size.
# A grid over the inner radius δ̄ and the inner iterations K, and two remedies at one grid point: the
# scale-free curvature test with B₀ = σI (BFGS learns), and inner steps judged on a held-out fifth.
# Short budget and 2 seeds: it chooses what to confirm at 1M steps with 5 seeds; it is not a finding. The cells
# run in the order listed, so that a stage cut short has the most telling ones: the remedies and the grid
# from δ̄ 0.2 on, the radius at which the step-ratio diagnostic finds QNTRPO's KL per iteration equal to
# TRPO's (docs/results/ratios-zoo).
# Reproduce: qntrpo sweep experiments/fair-screen.yaml --out runs/fair-screen --report docs/results/fair-screen
envs: [Hopper-v5]
algos:
  trpo-zoo: {algo: trpo, preset: zoo}
  qntrpo-zoo-bfgs:
    algo: qntrpo
    preset: zoo
    final_kl_limit: 0.01
    max_radius: 0.2
    curvature_test: cosine
    scale_initial_hessian: true
  qntrpo-zoo-holdout:
    algo: qntrpo
    preset: zoo
    final_kl_limit: 0.01
    max_radius: 0.2
    holdout_fraction: 0.2
  qntrpo-zoo:
    algo: qntrpo
    preset: zoo
    final_kl_limit: 0.01
    grid: {max_radius: [0.2, 0.1, 0.4], inner_iterations: [10, 3]}
seeds: 2
total_steps: 300000
thresholds: {Hopper-v5: 1000}
budgets: [100000, 200000, 300000]
eval_episodes: 10
