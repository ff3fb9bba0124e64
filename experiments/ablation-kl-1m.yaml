# Ablation of QNTRPO's final KL check at 1M steps, on the tasks where the check at 0.05 (experiments/1m.yaml)
# plateaus: every setting of experiments/1m.yaml, the check at 0.01 (TRPO's own bound δ) and 0.02; and, as
# the control for step size, TRPO with its bound at 0.05. The QNTRPO 0.05 and TRPO 0.01 cells are those of
# experiments/1m.yaml.
# Reproduce: qntrpo sweep experiments/ablation-kl-1m.yaml --out runs/ablation-kl-1m --report docs/results/ablation-kl-1m
envs:
  Hopper-v5: {}
  Walker2d-v5: {skip: [trpo-kl0.05]}   # the step-size control on Hopper only, for time
algos:
  qntrpo-kl0.01: {algo: qntrpo, final_kl_limit: 0.01}
  qntrpo-kl0.02: {algo: qntrpo, final_kl_limit: 0.02}
  trpo-kl0.05: {algo: trpo, max_kl: 0.05}
preset: paper   # the library's defaults when these runs were made (the paper's, Fisher on a fifth)
seeds: [0, 1]
total_steps: 1000000
batch_size: 5000
fisher_fraction: 0.2
fisher_precision: float32
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
