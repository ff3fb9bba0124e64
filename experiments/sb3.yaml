# sb3-contrib's TRPO against qntrpo.sb3.QNTRPO, both in Stable-Baselines3 with the rl-zoo MuJoCo settings:
# the cleanest comparison there is, the policy step the only difference, in the peer's own code.
# Reproduce: qntrpo sweep experiments/sb3.yaml --out runs/sb3 --report docs/results/sb3
# The sb3-trpo cells are those of experiments/parity.yaml (the same settings): sweeping into the parity
# directory reuses them instead of running them again.
envs: [Hopper-v5, Walker2d-v5, HalfCheetah-v5]
algos:
  sb3-trpo: {}
  sb3-qntrpo: {}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
