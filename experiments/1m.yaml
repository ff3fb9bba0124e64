# A 1M-step version of the paper's experiment that fits a 2-core machine: Hopper, Walker2d and
# HalfCheetah with QNTRPO, TRPO and sb3-contrib's TRPO (rl-zoo hyperparameters); Humanoid with QNTRPO
# and TRPO. Batch 5000 instead of 15000 gives 200 iterations in 1M steps; TRPO and QNTRPO share every
# setting but QNTRPO's final KL check. Fisher products on a fifth of the batch in float32
# (experiments/speedups.yaml).
# Reproduce: qntrpo sweep experiments/1m.yaml --out runs/1m --report docs/results/1m
# At this batch QNTRPO stalls as its entropy collapses; at the paper's 15000 it beats TRPO with the same
# settings (experiments/ablation-batch-1m.yaml; docs/design.md, "What QNTRPO's policy step does").
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5: {}
  Humanoid-v5: {skip: [sb3-trpo], total_steps: 500000}   # what fit on 2 cores beside the rest in one session
algos: [qntrpo, trpo, sb3-trpo]
preset: paper   # the library's defaults when these runs were made (the paper's, Fisher on a fifth)
seeds: 3
total_steps: 1000000
batch_size: 5000
fisher_fraction: 0.2
fisher_precision: float32
final_kl_limit: 0.05   # QNTRPO only: best on Hopper in experiments/ablation-kl.yaml (docs/design.md)
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500, Humanoid-v5: 1000}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
