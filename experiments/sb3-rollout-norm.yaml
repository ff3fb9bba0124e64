# Why the SB3 class learns less than the engine at the same defaults (docs/results/sb3-defaults/reading.md):
# its step is the engine's on the same batch (tests/test_sb3.py), so the gap lies in the data. The first
# difference a line-by-line reading found is when the observation statistics learn: VecNormalize updates
# them at every step, the engine once per batch, after normalising the batch by the statistics from
# before it. This check runs the class with VecNormalize's statistics learning once per rollout
# (obs_norm_update: rollout, qntrpo.integrations.sb3.RolloutMeanStd; since these ran, the class's default) beside the
# class as it was (obs_norm_update: step) and the engine, on the
# three tasks of experiments/sb3-defaults.yaml, 1M steps, seeds 0-2; HalfCheetah's target KL of 0.04 goes
# to every line, as there.
# The qntrpo cells are the benchmark's and the sb3-qntrpo-defaults cells those of experiments/sb3-defaults.yaml
# (its two archives): a runs/sb3-rollout-norm tree holds them unpacked, and only the 9
# sb3-qntrpo-rollout-norm runs are new.
# Run: qntrpo sweep experiments/sb3-rollout-norm.yaml --out runs/sb3-rollout-norm --workers 2
# Stage 1 (Hopper-v5 and Walker2d-v5 seeds 0-2, HalfCheetah-v5 seed 0; 7 runs) ran on 2026-12-23 on a 2-core
# AMD EPYC, one --env and one worker per sweep: docs/results/sb3-rollout-norm/stage1-runs.tar.gz. Stage 2
# (HalfCheetah-v5 seeds 1-2; 2 runs) on 2026-12-24 on the AMD EPYC, --env HalfCheetah-v5 --workers 2:
# docs/results/sb3-rollout-norm/stage2-runs.tar.gz (docs/results/sb3-rollout-norm/reading.md).
# Report: qntrpo report runs/sb3-rollout-norm --spec experiments/sb3-rollout-norm.yaml --out docs/results/sb3-rollout-norm
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5:
    qntrpo: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    sb3-qntrpo-defaults: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    sb3-qntrpo-rollout-norm: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
algos:
  qntrpo: {}
  sb3-qntrpo-defaults: {algo: sb3-qntrpo, obs_norm_update: step}
  sb3-qntrpo-rollout-norm: {algo: sb3-qntrpo, obs_norm_update: rollout}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
