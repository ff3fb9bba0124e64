# The paper's batch of 15000 steps (67 iterations in 1M steps) against experiments/1m.yaml's 5000, for
# QNTRPO (final KL check 0.05, as in experiments/1m.yaml) and TRPO; every other setting as there.
# Reproduce: qntrpo sweep experiments/ablation-batch-1m.yaml --out runs/ablation-batch-1m --report docs/results/ablation-batch-1m
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5: {}
algos:
  qntrpo-b15000: {algo: qntrpo, final_kl_limit: 0.05}
  trpo-b15000: {algo: trpo}
preset: paper   # the library's defaults when these runs were made (the paper's, Fisher on a fifth)
seeds: [0, 1, 2]
total_steps: 1000000
batch_size: 15000
fisher_fraction: 0.2
fisher_precision: float32
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
