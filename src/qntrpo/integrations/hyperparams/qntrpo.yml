# rl-baselines3-zoo hyperparameters for qntrpo.integrations.sb3.QNTRPO, in the zoo's format (read by
# `qntrpo zoo train --algo qntrpo`, or pass your own with --conf-file). Each entry is the zoo's tuned TRPO
# entry for the task (rl_zoo3/hyperparams/trpo.yml) with QNTRM as the policy step: the library's default step
# (the one `qntrpo train` and qntrpo.QNTRPO take), its KL limits at the task's target_kl, so that QNTRPO and
# TRPO take steps of the same size. The MuJoCo entries name the step's δ̄ 0.4, K 10 and KL limits (the
# defaults; 0.04 on HalfCheetah, the zoo's target there). docs/results/sb3 measured those values on the
# paper's step (experiments/sb3.yaml, which still runs it); on the default step they are not yet measured in
# SB3.
default:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  final_kl_limit: 0.01

CartPole-v1:
  n_envs: 2
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 512
  cg_damping: !!float 1e-3
  gae_lambda: 0.98
  gamma: 0.99
  learning_rate: !!float 1e-3
  n_critic_updates: 20
  final_kl_limit: 0.01

Pendulum-v1:
  n_envs: 2
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 1024
  gamma: 0.9
  n_critic_updates: 15
  use_sde: True
  sde_sample_freq: 4
  final_kl_limit: 0.01

Hopper-v5: &mujoco-defaults
  normalize: true
  n_envs: 2
  policy: 'MlpPolicy'
  n_timesteps: !!float 1e6
  batch_size: 128
  n_steps: 1024
  gamma: 0.99
  gae_lambda: 0.95
  sub_sampling_factor: 1
  cg_max_steps: 25
  cg_damping: 0.1
  n_critic_updates: 20
  learning_rate: !!float 1e-3
  max_radius: 0.4
  inner_iterations: 10
  final_kl_limit: 0.01
  inner_kl_limit: 0.01

Walker2d-v5:
  <<: *mujoco-defaults

HalfCheetah-v5:
  <<: *mujoco-defaults
  final_kl_limit: 0.04
  inner_kl_limit: 0.04

Ant-v5:
  <<: *mujoco-defaults

Swimmer-v5:
  <<: *mujoco-defaults
  gamma: 0.9999

Humanoid-v5:
  <<: *mujoco-defaults
  n_timesteps: !!float 2e6
