"""What acts: the policy and value networks, their distributions and Fisher, the observation and
action spaces, the environments, the normalisers and the NumPy behaviour policy the samplers run."""
