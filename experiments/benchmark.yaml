# The benchmark: the eleven Gymnasium MuJoCo v5 tasks at 1M steps, QNTRPO with the library's defaults
# beside our TRPO with the zoo preset and sb3-contrib's TRPO with rl-baselines3-zoo's MuJoCo settings,
# the same final evaluation (10 deterministic episodes) and AUC (mean training return over the run) for all.
# The defaults were frozen on 2026-12-22 (docs/results/step-confirm-1m/reading.md) and are the same on
# every task. The zoo's own exceptions are given to every algorithm alike: HalfCheetah's target KL 0.04
# (QNTRPO's final check and inner guard; the zoo preset and the peer set TRPO's) and Swimmer's γ 0.9999
# (the zoo preset and the peer set TRPO's).
# Hopper, Walker2d and HalfCheetah are the development tasks every setting was chosen on: 5 seeds, all
# reused. QNTRPO's are the headline's qntrpo-zoo-guardstop-ratio20-powell, the defaults written out
# (seeds 0-2 in docs/results/bfgs-1m/runs.tar.gz, 3-4 in docs/results/headline/qntrpo-powell-runs.tar.gz,
# moved into the qntrpo label folder); trpo-zoo's and sb3-trpo's are the parity study's
# (docs/results/parity/runs.tar.gz). The other eight tasks are held out: run once, 3 seeds, reported as
# they come, never retuned on.
# Run task by task (qntrpo sweep --env), each stage committed with an archive of its new runs, packed
# with --final, in docs/results/benchmark/; docs/results/benchmark/reading.md lists the stages.
# Stage 1 (InvertedDoublePendulum-v5, Reacher-v5; 18 runs) ran on 2026-12-22 on a 2-core AMD EPYC in about
# 100 minutes: docs/results/benchmark/stage1-runs.tar.gz. Stage 2 (InvertedPendulum-v5; 9 runs) the same day, about
# 45 minutes: docs/results/benchmark/stage2-runs.tar.gz. Stage 3 (Pusher-v5, Swimmer-v5; 18 runs) the same day on a
# 2-core Intel Xeon, 81 minutes: docs/results/benchmark/stage3-runs.tar.gz. Stage 4 (Ant-v5; 9 runs) the same day on the
# Intel Xeon, 76 minutes: docs/results/benchmark/stage4-runs.tar.gz. Stage 5 (Humanoid-v5; 9 runs) the same day on
# a 2-core AMD EPYC, 104 minutes: docs/results/benchmark/stage5-runs.tar.gz.
# Stage 6 (HumanoidStandup-v5) runs in parts, each archive holding only the runs it finished: 6a (QNTRPO's
# seeds 0-1) and 6b (QNTRPO's seed 2, trpo-zoo's seed 0), the same day on the AMD EPYC, 24 minutes each:
# docs/results/benchmark/stage6a-runs.tar.gz and stage6b-runs.tar.gz; 6c (trpo-zoo's seeds 1-2, sb3-trpo's
# seeds 0-2) on 2026-12-23 on the AMD EPYC, 69 minutes: docs/results/benchmark/stage6c-runs.tar.gz.
# Reproduce one stage: qntrpo sweep experiments/benchmark.yaml --out runs/benchmark --workers 2 --env Swimmer-v5
# The report: qntrpo report runs/benchmark --spec experiments/benchmark.yaml --out docs/results/benchmark
envs:
  Hopper-v5: {seeds: 5}
  Walker2d-v5: {seeds: 5}
  HalfCheetah-v5:
    seeds: 5
    qntrpo: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
  Ant-v5: {}
  Humanoid-v5: {}
  HumanoidStandup-v5: {}
  InvertedDoublePendulum-v5: {}
  InvertedPendulum-v5: {}
  Pusher-v5: {}
  Reacher-v5: {}
  Swimmer-v5:
    qntrpo: {gamma: 0.9999}
algos:
  qntrpo: {}
  trpo-zoo: {algo: trpo, preset: zoo}
  sb3-trpo: {}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
