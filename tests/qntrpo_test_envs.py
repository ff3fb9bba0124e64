"""Test environments, registered on import. CLI subprocesses reach them as ``qntrpo_test_envs:<id>``
(Gymnasium imports the module named before the colon), with this directory on PYTHONPATH."""

import gymnasium as gym

# A CartPole whose episodes are cut by a short time limit, to exercise truncation handling.
if "ShortCartPole-v1" not in gym.envs.registry:
    gym.register("ShortCartPole-v1", entry_point="gymnasium.envs.classic_control:CartPoleEnv", max_episode_steps=12)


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
# Spaces the engine does not take, each with the one-line refusal's words that name it.
UNSUPPORTED = {
    "TupleObs-v0": (gym.spaces.Tuple((_BOX, _BOX)), gym.spaces.Discrete(2)),
    "NestedDictObs-v0": (gym.spaces.Dict({"a": gym.spaces.Dict({"b": _BOX})}), gym.spaces.Discrete(2)),
    "TextObs-v0": (gym.spaces.Text(8), gym.spaces.Discrete(2)),
    "TupleAct-v0": (_BOX, gym.spaces.Tuple((gym.spaces.Discrete(2), gym.spaces.Discrete(2)))),
    "MultiDiscrete2dAct-v0": (_BOX, gym.spaces.MultiDiscrete([[2, 3], [2, 2]])),
    "ImageAct-v0": (_BOX, gym.spaces.Box(-1.0, 1.0, (2, 2))),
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


class _ScriptedEnv(_SpaceEnv):
    """Episodes of 20 steps; ``fault(step_index)`` may return a reward, an observation or raise."""

    def __init__(self, fault=None, reward=1.0):
        super().__init__(_BOX, gym.spaces.Discrete(2))
        self.fault, self.reward, self.t, self.total = fault, reward, 0, 0

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return super().reset(seed=seed, options=options)

    def step(self, action):
        self.t += 1
        self.total += 1
        obs, reward = self.observation_space.sample(), self.reward
        if self.fault is not None:
            obs, reward = self.fault(self.total, obs, reward)
        return obs, reward, self.t >= 20, False, {}


def _raise_late(total, obs, reward):
    if total == 300:  # in the third iteration of batch 512 over 4 envs (128 steps per env each)
        raise RuntimeError("simulator exploded")
    return obs, reward


def _nan_reward(total, obs, reward):
    return obs, (float("nan") if total % 97 == 0 else reward)


def _nan_obs(total, obs, reward):
    if total % 89 == 0:
        obs = obs.copy()
        obs[0] = float("nan")
    return obs, reward


def _nan_second_batch(total, obs, reward):
    # Every reward of each env's second batch of 128 steps (batch 512 over 4 envs) is NaN: every episode of
    # that batch is dropped, and the batches around it are clean.
    return obs, (float("nan") if 128 < total <= 256 else reward)


for _name, _kwargs in {
    "NaNSecondBatch-v0": {"fault": _nan_second_batch},
    "RaisingLate-v0": {"fault": _raise_late},
    "NaNReward-v0": {"fault": _nan_reward},
    "NaNObservation-v0": {"fault": _nan_obs},
}.items():
    if _name not in gym.envs.registry:
        gym.register(_name, entry_point=_ScriptedEnv, kwargs=_kwargs)


class _CueEnv(gym.Env):
    """A contextual bandit for one kind of space: each step shows a random cue in the observation, and the
    reward is the share of the action's parts that answer it (1.0 for a perfect answer, about half for a
    random one). Episodes last 8 steps. A policy learns it only if it reads that kind of observation and
    acts in that kind of action space.

    ``kind``: ``"image"`` (a uint8 image, HWC, with a bright patch in its left or right half; Discrete(2)),
    ``"dict"`` (Dict of a one-hot cue and a noise vector; Discrete(2)), ``"multidiscrete"`` (one-hot cues
    of 2 and 3 values; MultiDiscrete([2, 3])) or ``"multibinary"`` (a 0/1 vector; MultiBinary(3)).
    """

    EPISODE = 8
    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}  # noqa: RUF012  (Gymnasium's own form)

    def __init__(self, kind, size=36, channels=1, render_mode=None):
        self.kind, self.size, self.channels, self.render_mode = kind, size, channels, render_mode
        box = gym.spaces.Box
        if kind == "image":
            self.observation_space = box(0, 255, (size, size, channels), dtype="uint8")
            self.action_space = gym.spaces.Discrete(2)
        elif kind == "dict":
            self.observation_space = gym.spaces.Dict({"cue": box(0.0, 1.0, (2,)), "noise": box(-1.0, 1.0, (3,))})
            self.action_space = gym.spaces.Discrete(2)
        elif kind == "multidiscrete":
            self.observation_space = box(0.0, 1.0, (5,))
            self.action_space = gym.spaces.MultiDiscrete([2, 3])
        elif kind == "multibinary":
            self.observation_space = box(0.0, 1.0, (3,))
            self.action_space = gym.spaces.MultiBinary(3)
        else:
            raise ValueError(f"unknown cue kind {kind!r}")

    def _observe(self):
        import numpy as np

        rng = self.np_random
        if self.kind in ("image", "dict"):
            self.cue = np.array([rng.integers(2)])
        elif self.kind == "multidiscrete":
            self.cue = np.array([rng.integers(2), rng.integers(3)])
        else:
            self.cue = rng.integers(2, size=3)
        if self.kind == "image":
            image = np.zeros((self.size, self.size, self.channels), dtype=np.uint8)
            half, patch = self.size // 2, max(1, self.size // 4)
            row = int(rng.integers(self.size - patch + 1))
            col = int(rng.integers(half - patch + 1)) + half * int(self.cue[0])
            image[row : row + patch, col : col + patch, :] = 255
            return image
        if self.kind == "dict":
            return {
                "cue": np.eye(2, dtype=np.float32)[self.cue[0]],
                "noise": rng.uniform(-1, 1, 3).astype(np.float32),
            }
        if self.kind == "multidiscrete":
            return np.concatenate([np.eye(2)[self.cue[0]], np.eye(3)[self.cue[1]]]).astype(np.float32)
        return self.cue.astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._observe(), {}

    def render(self):
        """A 32×32 frame, white on the side of the first cue's value."""
        import numpy as np

        frame = np.zeros((32, 32, 3), dtype=np.uint8)
        frame[:, 16 * int(self.cue[0] % 2) :][:, :16] = 255
        return frame

    def step(self, action):
        import numpy as np

        reward = float(np.mean(np.asarray(action).reshape(-1) == self.cue))
        self.t += 1
        return self._observe(), reward, False, self.t >= self.EPISODE, {}


CUES = {
    "CueImage-v0": {"kind": "image"},
    "CueImageSmall-v0": {"kind": "image", "size": 10, "channels": 4},
    "CueDict-v0": {"kind": "dict"},
    "CueMultiDiscrete-v0": {"kind": "multidiscrete"},
    "CueMultiBinary-v0": {"kind": "multibinary"},
}
for _name, _kwargs in CUES.items():
    if _name not in gym.envs.registry:
        gym.register(_name, entry_point=_CueEnv, kwargs=_kwargs)


# Hostile environments (tests/test_hostile_envs.py). Episodes of _ScriptedEnv are 20 steps; ``total`` counts
# one env's steps over the run, so with --batch-size 64 --n-envs 1 a fault at total 100 is in iteration 2.
def _huge_reward(total, obs, reward):
    return obs, (1e308 if total == 100 else reward)


def _huge_obs(total, obs, reward):
    if total == 100:
        obs = obs.astype("float64")  # a float32 would round 1e308 to inf
        obs[1] = 1e308
    return obs, reward


def _shape_change(total, obs, reward):
    import numpy as np

    return (np.zeros(4, dtype=np.float32) if total == 100 else obs), reward


def _exit_late(total, obs, reward):
    if total == 150:  # in the third iteration of --batch-size 64 --n-envs 1, after two checkpoints
        raise SystemExit(0)
    return obs, reward


class EnvAbort(BaseException):
    """A BaseException of an env's own, as some frameworks raise to unwind: not an Exception."""


def _abort(total, obs, reward):
    if total == 10:
        raise EnvAbort("gave up")
    return obs, reward


for _name, _kwargs in {
    "AbortingStep-v0": {"fault": _abort},
    "HugeReward-v0": {"fault": _huge_reward},
    "HugeObservation-v0": {"fault": _huge_obs},
    "ShapeChange-v0": {"fault": _shape_change},
    "ExitingStep-v0": {"fault": _exit_late},
}.items():
    if _name not in gym.envs.registry:
        gym.register(_name, entry_point=_ScriptedEnv, kwargs=_kwargs)


class _LazySpaceEnv(_SpaceEnv):
    """A :class:`_SpaceEnv` whose spaces are built when the env is (some are too large to build on import)."""

    def __init__(self, spaces):
        super().__init__(*spaces())


def _box(*shape, dtype="float32"):
    return gym.spaces.Box(0, 255, shape, dtype=dtype) if dtype == "uint8" else gym.spaces.Box(-1.0, 1.0, shape)


# Spaces whose networks or batch could not be allocated, or that no network can read: name → spaces.
UNFIT = {
    "HugeDiscreteAct-v0": lambda: (_box(3), gym.spaces.Discrete(2**40)),
    "HugeDiscreteObs-v0": lambda: (gym.spaces.Discrete(2**40), gym.spaces.Discrete(2)),
    "HugeBoxObs-v0": lambda: (_box(20_000_000), gym.spaces.Discrete(2)),
    "HugeBoxAct-v0": lambda: (_box(3), _box(20_000_000)),
    "HugeImageObs-v0": lambda: (_box(2000, 2000, 3, dtype="uint8"), gym.spaces.Discrete(2)),
    "TinyImageObs-v0": lambda: (_box(2, 2, 3, dtype="uint8"), gym.spaces.Discrete(2)),
    "TinyImageInDict-v0": lambda: (
        gym.spaces.Dict({"screen": _box(40, 2, 1, dtype="uint8"), "x": _box(2)}),
        gym.spaces.Discrete(2),
    ),
    "EmptyBoxAct-v0": lambda: (_box(3), _box(0)),
    "EmptyMultiDiscreteAct-v0": lambda: (_box(3), gym.spaces.MultiDiscrete([])),
    "EmptyBoxObs-v0": lambda: (_box(0), gym.spaces.Discrete(2)),
}
for _name, _spaces in UNFIT.items():
    if _name not in gym.envs.registry:
        gym.register(_name, entry_point=_LazySpaceEnv, kwargs={"spaces": _spaces})

# 200k observation entries: networks of 0.4 GB, a batch of 6.4 MB a step; fits at small batch sizes only.
if "WideBoxObs-v0" not in gym.envs.registry:
    gym.register(
        "WideBoxObs-v0", entry_point=_LazySpaceEnv, kwargs={"spaces": lambda: (_box(200_000), gym.spaces.Discrete(2))}
    )
