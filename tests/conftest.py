import os

import gymnasium as gym
import pytest
import torch

torch.set_num_threads(1)

# A CartPole whose episodes are cut by a short time limit, to exercise truncation handling.
if "ShortCartPole-v1" not in gym.envs.registry:
    gym.register("ShortCartPole-v1", entry_point="gymnasium.envs.classic_control:CartPoleEnv", max_episode_steps=12)


@pytest.fixture(autouse=True)
def _in_tmp_cwd(tmp_path, monkeypatch):
    """Run every test in its own directory, so MuJoCo's MUJOCO_LOG.TXT and any output stay out of the repo."""
    monkeypatch.chdir(tmp_path)
    os.environ.setdefault("MPLBACKEND", "Agg")
