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


class _SpaceEnv(gym.Env):
    """A trivial env with the given spaces, to check that unsupported ones are refused."""

    def __init__(self, observation_space, action_space):
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


_BOX = gym.spaces.Box(-1.0, 1.0, (3,))
UNSUPPORTED = {
    "DictObs-v0": (gym.spaces.Dict({"a": _BOX}), gym.spaces.Discrete(2)),
    "TupleObs-v0": (gym.spaces.Tuple((_BOX, _BOX)), gym.spaces.Discrete(2)),
    "ImageObs-v0": (gym.spaces.Box(0, 255, (16, 16, 3), dtype="uint8"), gym.spaces.Discrete(2)),
    "MultiDiscreteAct-v0": (_BOX, gym.spaces.MultiDiscrete([2, 3])),
    "TupleAct-v0": (_BOX, gym.spaces.Tuple((gym.spaces.Discrete(2), gym.spaces.Discrete(2)))),
}
for _name, (_obs, _act) in UNSUPPORTED.items():
    if _name not in gym.envs.registry:
        gym.register(_name, entry_point=_SpaceEnv, kwargs={"observation_space": _obs, "action_space": _act})


class _RaisingEnv(_SpaceEnv):
    """Raises in its 5th step: an environment that crashes mid-episode."""

    def __init__(self):
        super().__init__(_BOX, gym.spaces.Discrete(2))
        self.steps = 0

    def step(self, action):
        self.steps += 1
        if self.steps == 5:
            raise RuntimeError("simulator exploded")
        return self.observation_space.sample(), 0.0, False, False, {}


if "RaisingStep-v0" not in gym.envs.registry:
    gym.register("RaisingStep-v0", entry_point=_RaisingEnv)
