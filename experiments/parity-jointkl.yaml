# What sb3-contrib's per-dimension KL is worth: our TRPO with the zoo preset but the KL of the joint action
# distribution (kl_per_action_dim false, the setting the zoo preset first had), on Hopper-v5, against the
# per-dimension runs of experiments/parity.yaml. The same δ = 0.01 then allows a third of sb3-contrib's step.
# Reproduce: qntrpo sweep experiments/parity-jointkl.yaml --out runs/parity-jointkl --report docs/results/parity-jointkl
envs: [Hopper-v5]
algos:
  trpo-zoo: {algo: trpo, preset: zoo, kl_per_action_dim: false}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
