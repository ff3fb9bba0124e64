# The learning comparison of the two environment backends (the speed issue, part 1): our TRPO with the zoo
# preset on Hopper-v5, stepped by Gymnasium (the reference; the parity cells of experiments/parity.yaml,
# reused) and by EnvPool (--env-backend envpool: the same v5 task to 1e-5, bench/results/envpool-equivalence.md,
# with its own seeding), 1M steps, seeds 0-2. A run on EnvPool cannot resume, so its runs go straight through.
# Reproduce: qntrpo sweep experiments/envpool-1m.yaml --out runs/parity --workers 2 --report docs/results/envpool-1m
envs:
  Hopper-v5: {}
algos:
  trpo-zoo: {algo: trpo, preset: zoo}
  trpo-zoo-envpool: {algo: trpo, preset: zoo, env_backend: envpool}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
