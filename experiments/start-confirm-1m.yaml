# Confirmation at 1M steps of the step-candidate screen's lead (experiments/step-candidate-screen.yaml,
# docs/results/step-candidate-screen): QNTRM started from TRPO's step (qntrpo-start: trpo_candidate=start,
# the rest of the defaults), on the four development tasks, beside the library's defaults, our TRPO with
# the zoo preset and sb3-contrib's TRPO with the rl-zoo settings. Every line but qntrpo-start is reused:
# - qntrpo (the defaults of 2026-12-22): on Hopper-v5, Walker2d-v5 and HalfCheetah-v5 the headline's
#   qntrpo-zoo-guardstop-ratio20-powell (seeds 0-2 in docs/results/bfgs-1m/runs.tar.gz, 3-4 in
#   docs/results/headline/qntrpo-powell-runs.tar.gz), moved into the qntrpo label folder; on Ant-v5 the
#   benchmark's (docs/results/benchmark/stage4-runs.tar.gz);
# - trpo-zoo and sb3-trpo: the parity study's (docs/results/parity/runs.tar.gz) and, on Ant-v5, the
#   benchmark's stage 4.
# HalfCheetah-v5 gets the zoo's target KL of 0.04 on every line, as in the benchmark.
# 5 seeds on Hopper-v5, Walker2d-v5 and HalfCheetah-v5, 3 on Ant-v5. Staged, each stage committing an archive
# of its new runs in docs/results/start-confirm-1m/: stage 1 (the spec at seeds: 3 everywhere) was HalfCheetah-v5
# and Ant-v5, the tasks where the defaults are behind; stage 2 is the rest (Hopper-v5 and Walker2d-v5 seeds 0-4,
# HalfCheetah-v5 seeds 3-4). Stage 1 ran on 2026-12-25 on a 2-core AMD EPYC (6 runs, about 45 minutes):
# docs/results/start-confirm-1m/stage1-runs.tar.gz. Stage 2's Hopper-v5 and Walker2d-v5 runs the same day (10 runs,
# about 60 minutes): docs/results/start-confirm-1m/stage2-runs.tar.gz; its HalfCheetah-v5 seeds 3-4 (2 runs, about 5 minutes):
# docs/results/start-confirm-1m/stage3-runs.tar.gz.
# Reproduce one stage: qntrpo sweep experiments/start-confirm-1m.yaml --out runs/start-confirm-1m --workers 2 --env Hopper-v5 --env Walker2d-v5 --env HalfCheetah-v5
# The report: qntrpo report runs/start-confirm-1m --spec experiments/start-confirm-1m.yaml --out docs/results/start-confirm-1m
envs:
  Hopper-v5: {seeds: 5}
  Walker2d-v5: {seeds: 5}
  HalfCheetah-v5:
    seeds: 5
    qntrpo: &cheetah {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-start: *cheetah
  Ant-v5: {}
algos:
  qntrpo: {}
  qntrpo-start: {algo: qntrpo, trpo_candidate: start}
  trpo-zoo: {algo: trpo, preset: zoo}
  sb3-trpo: {}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500, Ant-v5: 1000}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
