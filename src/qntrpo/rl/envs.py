"""Environment checks: a known id and supported spaces, refused with a clear message before any work."""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from ..errors import ConfigError


@dataclass(frozen=True)
class EnvInfo:
    env_id: str
    obs_dim: int
    discrete: bool
    act_dim: int  # number of actions if discrete, else the action dimension
    action_low: np.ndarray | None
    action_high: np.ndarray | None
    max_episode_steps: int | None


def check_env_id(env_id: str) -> None:
    """Raise ConfigError for an id Gymnasium does not know, suggesting close names."""
    if not isinstance(env_id, str) or not env_id:
        raise ConfigError("env must be a Gymnasium environment id such as Hopper-v5")
    if ":" in env_id:  # Gymnasium's "module:EnvId" form: importing the module registers the env
        module, env_id = env_id.split(":", 1)
        try:
            import importlib

            importlib.import_module(module)
        except ImportError as exc:
            raise ConfigError(f"cannot import module {module!r} for environment {env_id!r}: {exc}") from None
    if env_id in gym.envs.registry:
        return
    close = difflib.get_close_matches(env_id, list(gym.envs.registry), n=3, cutoff=0.6)
    hint = (
        f"; did you mean {', '.join(close)}?"
        if close
        else "; `python -c 'import gymnasium; gymnasium.pprint_registry()'` lists them"
    )
    raise ConfigError(f"unknown environment id {env_id!r}{hint}")


def make_env(env_id: str, render_mode: str | None = None) -> gym.Env:
    """The registered env with its registered wrappers (TimeLimit among them), without the env checker.

    The checker (``PassiveEnvChecker``) inspects every step's output; :func:`inspect_env` checks the spaces
    once instead.
    """
    if render_mode is None:
        return gym.make(env_id, disable_env_checker=True)
    return gym.make(env_id, disable_env_checker=True, render_mode=render_mode)


def inspect_env(env_id: str) -> EnvInfo:
    """Build one env, check its spaces and describe them; raise ConfigError if unsupported."""
    check_env_id(env_id)
    try:
        env = make_env(env_id)
    except Exception as exc:
        backend = os.environ.get("MUJOCO_GL")
        hint = f" (MUJOCO_GL={backend} is set: unset it, or choose a GL backend this machine has)" if backend else ""
        raise ConfigError(f"environment {env_id!r} could not be created: {type(exc).__name__}: {exc}{hint}") from None
    try:
        return describe_spaces(
            env_id, env.observation_space, env.action_space, env.spec.max_episode_steps if env.spec else None
        )
    finally:
        env.close()


def describe_spaces(env_id: str, obs_space: gym.Space, act_space: gym.Space, max_steps: int | None) -> EnvInfo:
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        shape = getattr(obs_space, "shape", None)
        raise ConfigError(
            f"environment {env_id!r} has observation space {type(obs_space).__name__}{'' if shape is None else shape}; "
            f"qntrpo supports flat Box observations only (wrap it, e.g. with gymnasium.wrappers.FlattenObservation)"
        )
    if isinstance(act_space, gym.spaces.Discrete):
        return EnvInfo(env_id, int(obs_space.shape[0]), True, int(act_space.n), None, None, max_steps)
    if isinstance(act_space, gym.spaces.Box) and len(act_space.shape) == 1:
        return EnvInfo(
            env_id,
            int(obs_space.shape[0]),
            False,
            int(act_space.shape[0]),
            act_space.low.astype(np.float64),
            act_space.high.astype(np.float64),
            max_steps,
        )
    raise ConfigError(
        f"environment {env_id!r} has action space {type(act_space).__name__}; "
        f"qntrpo supports Box (1-D) or Discrete actions only"
    )
