# Parity of the engine: our TRPO with the zoo preset (rl-baselines3-zoo's MuJoCo settings and sb3-contrib's
# line search; qntrpo presets) against sb3-contrib's TRPO with the rl-zoo settings, on the same env steps.
# Reproduce: qntrpo sweep experiments/parity.yaml --out runs/parity --report docs/results/parity
# The AUC of both is the mean training return (the environment's own reward, episodes finished in each
# 2048-step rollout) over the run; the final return is the deterministic policy over 10 episodes.
# Run in two stages (seeds 0-2, then 3-4); docs/results/parity/runs.tar.gz holds all 30 runs:
# qntrpo unpack docs/results/parity/runs.tar.gz --out runs/parity regenerates the report without training.
envs: [Hopper-v5, Walker2d-v5, HalfCheetah-v5]
algos:
  trpo-zoo: {algo: trpo, preset: zoo}
  sb3-trpo: {}
seeds: 5
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
