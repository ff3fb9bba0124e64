# Learning check for the speed-ups of issue 3: Fisher-vector products on a fifth (or a tenth) of the batch,
# in float32, against the full batch in float64. Same seeds, same everything else.
# Reproduce: qntrpo sweep experiments/speedups.yaml --out runs/speedups --report docs/results/speedups
envs:
  Hopper-v5: {total_steps: 150000, batch_size: 5000}
algos:
  qntrpo-exact: {algo: qntrpo, fisher_fraction: 1.0, fisher_precision: float64}
  qntrpo-fast: {algo: qntrpo, fisher_fraction: 0.2, fisher_precision: float32}
  qntrpo-tenth: {algo: qntrpo, fisher_fraction: 0.1, fisher_precision: float32}
  trpo-exact: {algo: trpo, fisher_fraction: 1.0, fisher_precision: float64}
  trpo-fast: {algo: trpo, fisher_fraction: 0.2, fisher_precision: float32}
  trpo-tenth: {algo: trpo, fisher_fraction: 0.1, fisher_precision: float32}
preset: paper   # the library's defaults when these runs were made (the paper's, Fisher on a fifth)
seeds: [0, 1]
thresholds: {Hopper-v5: 500}
budgets: [50000, 100000, 150000]
eval_episodes: 10
