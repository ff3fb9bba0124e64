# Why the SB3 class learns less than the engine at the same defaults (docs/results/sb3-defaults/reading.md):
# its step is the engine's on the same batch (tests/test_sb3.py), so the gap lies in the data. The first
# difference a line-by-line reading found is when the observation statistics learn: VecNormalize updates
# them at every step, the engine once per batch, after normalising the batch by the statistics from
# before it. This check runs the class with VecNormalize's statistics learning once per rollout
# (obs_norm_update: rollout, qntrpo.sb3.RolloutMeanStd) beside the class as it is and the engine, on the
# two tasks with the widest gap, 1M steps, seeds 0-2.
# The qntrpo cells are the benchmark's and the sb3-qntrpo-defaults cells those of experiments/sb3-defaults.yaml
# (its stage 1 archive): a runs/sb3-rollout-norm tree holds them unpacked, and only the 6
# sb3-qntrpo-rollout-norm runs are new.
# Run: qntrpo sweep experiments/sb3-rollout-norm.yaml --out runs/sb3-rollout-norm --workers 2
# Report: qntrpo report runs/sb3-rollout-norm --spec experiments/sb3-rollout-norm.yaml --out docs/results/sb3-rollout-norm
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
algos:
  qntrpo: {}
  sb3-qntrpo-defaults: {algo: sb3-qntrpo}
  sb3-qntrpo-rollout-norm: {algo: sb3-qntrpo, obs_norm_update: rollout}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
