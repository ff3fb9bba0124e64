"""qntrpo with other libraries: Stable-Baselines3 (:mod:`qntrpo.integrations.sb3`) and its sweep peers,
rl-baselines3-zoo, TensorBoard and video recording."""
