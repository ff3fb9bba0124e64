# Trains only at an older qntrpo, its options retired: surrogate_clip (qntrpo at commit 2b650ba trains qntrpo-zoo-clip). This qntrpo reports and evaluates its runs (docs/results/guard-screen/runs.tar.gz).
# Second screen of the fair test: the remedies for inner steps that fit the surrogate on a few samples
# (docs/design.md), on the engine and at the grid point of the first screen (experiments/fair-screen.yaml:
# the zoo preset, δ̄ 0.4, K 10, the final KL check at sb3-contrib's target 0.01 per action dimension):
# the ratio guard (an inner step that moves any sample's ratio π/π_old out of [1/c, c] is rejected), the
# inner KL guard (one whose trial point is further than the final check's KL from θ_old is rejected),
# both, and the clipped surrogate, against TRPO with the same preset and KL.
# The trpo-zoo and unguarded qntrpo-zoo cells are the first screen's (the same settings): sweeping into its
# directory (qntrpo unpack docs/results/fair-screen/runs.tar.gz --out runs/fair-screen) reuses them.
# Short budget and 2 seeds: it chooses what to confirm at 1M steps; it is not a finding.
# Reproduce: qntrpo sweep experiments/guard-screen.yaml --out runs/fair-screen --report docs/results/guard-screen
envs: [Hopper-v5]
algos:
  trpo-zoo: {algo: trpo, preset: zoo}
  qntrpo-zoo:
    algo: qntrpo
    preset: zoo
    final_kl_limit: 0.01
    grid: {max_radius: [0.4], inner_iterations: [10]}
  qntrpo-zoo-ratio:
    algo: qntrpo
    preset: zoo
    final_kl_limit: 0.01
    max_radius: 0.4
    grid: {ratio_limit: [2.0, 1.5, 4.0]}
  qntrpo-zoo-innerkl: {algo: qntrpo, preset: zoo, final_kl_limit: 0.01, max_radius: 0.4, inner_kl_limit: 0.01}
  qntrpo-zoo-ratio-innerkl:
    algo: qntrpo
    preset: zoo
    final_kl_limit: 0.01
    max_radius: 0.4
    ratio_limit: 2.0
    inner_kl_limit: 0.01
  qntrpo-zoo-clip: {algo: qntrpo, preset: zoo, final_kl_limit: 0.01, max_radius: 0.4, surrogate_clip: 0.2}
seeds: 2
total_steps: 300000
thresholds: {Hopper-v5: 1000}
budgets: [100000, 200000, 300000]
eval_episodes: 10
