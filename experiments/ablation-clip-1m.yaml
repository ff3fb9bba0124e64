# Trains only at an older qntrpo, its options retired: surrogate_clip (qntrpo at commit 2b650ba trains qntrpo-clip0.2). This qntrpo reports and evaluates its runs.
# QNTRPO with the clipped surrogate (surrogate_clip, docs/design.md) against experiments/1m.yaml's QNTRPO
# on the tasks where the latter plateaus: every other setting as in experiments/1m.yaml (final KL check 0.05).
# Reproduce: qntrpo sweep experiments/ablation-clip-1m.yaml --out runs/ablation-clip-1m --report docs/results/ablation-clip-1m
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
algos:
  qntrpo-clip0.2: {algo: qntrpo, surrogate_clip: 0.2}
preset: paper   # the library's defaults when these runs were made (the paper's, Fisher on a fifth)
seeds: [0]
total_steps: 1000000
batch_size: 5000
fisher_fraction: 0.2
fisher_precision: float32
final_kl_limit: 0.05
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
