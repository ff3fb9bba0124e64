# Ablation of the final KL check (docs/design.md): QNTRPO in the paper's mode (no check) against checks at
# 0.02 and 0.05, with TRPO for reference; small batches on the small tasks, batch 5000 on Hopper.
# Reproduce: qntrpo sweep experiments/ablation-kl.yaml --out runs/ablation-kl --report docs/results/ablation-kl
envs:
  CartPole-v1: {total_steps: 80000, batch_size: 2048}
  InvertedPendulum-v5: {total_steps: 50000, batch_size: 2048}
  Hopper-v5: {total_steps: 150000, batch_size: 5000}
algos:
  qntrpo: {}
  qntrpo-kl0.02: {algo: qntrpo, final_kl_limit: 0.02}
  qntrpo-kl0.05: {algo: qntrpo, final_kl_limit: 0.05}
  trpo: {}
preset: paper   # the library's defaults when these runs were made (the paper's, Fisher on a fifth)
seeds: [0, 1, 2]
fisher_fraction: 0.2
thresholds: {CartPole-v1: 475, InvertedPendulum-v5: 950, Hopper-v5: 1000}
budgets: [50000, 150000]
eval_episodes: 10
