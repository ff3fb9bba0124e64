# The first release's comparison (issue 2): QNTRPO vs TRPO on CartPole-v1, InvertedPendulum-v5 and Hopper-v5.
# Reproduce: qntrpo sweep experiments/small.yaml --out runs/small --report docs/results/small
# Same code, same batches, same networks: only the policy-step solver differs. Batches are smaller than the
# paper's 15000 so that the whole sweep fits in minutes on 2 cores.
envs:
  # At batch 2048 the paper mode's late steps can undo a solved policy: final KL check on (docs/design.md).
  CartPole-v1: {total_steps: 80000, batch_size: 2048, qntrpo: {final_kl_limit: 0.02}}
  InvertedPendulum-v5: {total_steps: 50000, batch_size: 2048, qntrpo: {final_kl_limit: 0.02}}
  Hopper-v5: {total_steps: 300000, batch_size: 5000}
algos: [qntrpo, trpo]
preset: paper   # the library's defaults when these runs were made (the paper's, Fisher on a fifth)
seeds: [0, 1]
fisher_fraction: 0.2
thresholds: {CartPole-v1: 475, InvertedPendulum-v5: 950, Hopper-v5: 1000}
budgets: [50000, 100000, 300000]
eval_episodes: 10
