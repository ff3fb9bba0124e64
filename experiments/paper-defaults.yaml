# The paper's Humanoid-v5 run at its own length (experiments/paper.yaml) with the best QNTRPO configuration
# of the fair test instead of the paper's: the library's defaults (the headline's
# qntrpo-zoo-guardstop-ratio20-powell: the zoo engine at batch 2 × 1024, δ̄ 0.4, K 10, the inner KL guard
# and the final check at 0.01 per action dimension, the ratio guard at 20 and the guard stop, Powell's
# damping with B₀ = σI rescaled by the first pair), beside our TRPO on the same engine (the zoo preset,
# max_kl 0.01: the library's TRPO defaults), so that the comparison is like with like. The same seeds as
# paper.yaml (0-2) and its 5.25M steps (2563 iterations of 2048 steps). 6 runs, 31.5M steps, in stages,
# each packed and committed before the next (qntrpo pack runs/paper-defaults --out
# docs/results/paper-defaults/runs.tar.gz; a new machine starts each stage with qntrpo unpack
# docs/results/paper-defaults/runs.tar.gz --out runs/paper-defaults):
#   qntrpo sweep experiments/paper-defaults.yaml --out runs/paper-defaults --workers 2 --until 1000000
#   qntrpo sweep experiments/paper-defaults.yaml --out runs/paper-defaults --workers 2 --until 2000000
#   qntrpo sweep experiments/paper-defaults.yaml --out runs/paper-defaults --workers 2 --until 3500000
#   qntrpo sweep experiments/paper-defaults.yaml --out runs/paper-defaults --workers 2 --until 4000000
#   qntrpo sweep experiments/paper-defaults.yaml --out runs/paper-defaults --workers 2 --report docs/results/paper-defaults
# Stage 1 (every run to 1,001,472 steps, 489 iterations) ran on 2026-12-15 on a 2-core Intel Xeon in 44
# minutes, two runs at a time; stage 2 (to 2,000,896 steps, 977 iterations) on the same machine in 39
# minutes; stage 3 (to 3,500,032 steps, 1709 iterations) on 2026-12-17 on a 2-core AMD EPYC in 110
# minutes, stage 4 (to 4,001,792 steps, 1954 iterations) on that machine in 46 minutes, and stage 5 (to the
# end, 5,251,072 steps, 2564 iterations) later that day on a 2-core AMD EPYC in 100 minutes. The archive
# holds the finished runs (7.2 MB, 1.2 MB per run, most of it the final checkpoint:
# Humanoid-v5's 348 inputs, and the Adam state of the critic), and
# docs/results/paper-defaults/report.md reports them (qntrpo report runs/paper-defaults --out
# docs/results/paper-defaults --spec experiments/paper-defaults.yaml).
envs:
  Humanoid-v5: {}
algos:
  qntrpo-defaults:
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
  trpo-zoo: {algo: trpo, preset: zoo}
seeds: 3
total_steps: 5250000
thresholds: {Humanoid-v5: 3000}
budgets: [1000000, 3000000, 5250000]
eval_episodes: 10
