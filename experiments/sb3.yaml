# sb3-contrib's TRPO against qntrpo.integrations.sb3.QNTRPO, both in Stable-Baselines3 with the rl-zoo MuJoCo settings:
# the cleanest comparison there is, the policy step the only difference, in the peer's own code.
# QNTRPO's step is the headline's (experiments/headline.yaml): δ̄ 0.4, K 10, the inner KL guard and the
# final KL check at the zoo's target KL (0.01, HalfCheetah 0.04; per action dimension, as sb3-contrib
# measures it), from the paper's step (preset: paper), which was the class's default when these ran, with
# VecNormalize's observation statistics learning at every step (obs_norm_update: step), as they then did.
# Reproduce: qntrpo sweep experiments/sb3.yaml --out runs/parity --workers 2 --report docs/results/sb3
# The 9 sb3-qntrpo runs are docs/results/sb3/sb3-qntrpo-runs.tar.gz.
# The sb3-trpo cells are those of experiments/parity.yaml (the same settings): sweeping into the parity
# directory (qntrpo unpack docs/results/parity/runs.tar.gz --out runs/parity) reuses them.
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5: {sb3-qntrpo: {final_kl_limit: 0.04, inner_kl_limit: 0.04}}
algos:
  sb3-trpo: {}
  sb3-qntrpo: {preset: paper, max_radius: 0.4, inner_iterations: 10, final_kl_limit: 0.01, inner_kl_limit: 0.01, obs_norm_update: step}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
