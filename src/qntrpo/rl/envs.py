"""Environment checks: a known id and supported spaces, refused with a clear message before any work."""

from __future__ import annotations

import difflib
import os
import re
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from ..errors import ConfigError
from .spaces import ObservationLayout, unsupported_observation


@dataclass(frozen=True)
class EnvInfo:
    """What the engine needs to know of an environment's spaces.

    ``obs_dim`` is the length of the flat observation (:class:`~qntrpo.rl.spaces.ObservationLayout`);
    ``action_kind`` is ``"box"``, ``"discrete"``, ``"multidiscrete"`` or ``"multibinary"``; ``act_dim`` the
    number of actions of a Discrete space, else the number of action components; ``nvec`` the choices of
    each MultiDiscrete component (a Discrete is one component of ``act_dim`` choices).
    """

    env_id: str
    obs_dim: int
    discrete: bool  # not a Box: no clipping, no per-dimension KL
    act_dim: int
    action_low: np.ndarray | None
    action_high: np.ndarray | None
    max_episode_steps: int | None
    action_kind: str = "box"
    nvec: tuple[int, ...] = ()
    observation: ObservationLayout | None = None

    @property
    def layout(self) -> ObservationLayout:
        assert self.observation is not None
        return self.observation


MODULE_NAME = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")  # an absolute, dotted module name

# Namespaces whose environments a package registers only when asked: namespace → (module, function,
# the extra that installs it). ``MinAtar/Breakout-v1`` works once ``minatar.gym.register_envs()`` ran.
REGISTRARS: dict[str, tuple[str, str, str]] = {"MinAtar": ("minatar.gym", "register_envs", "minatar")}


def register_namespace(env_id: str) -> None:
    """Register the environments of ``env_id``'s namespace if a package does so only when asked
    (:data:`REGISTRARS`) and they are not registered yet; refuse in one line if the package is missing."""
    env_id = env_id.split(":", 1)[-1]
    namespace = env_id.split("/", 1)[0] if "/" in env_id else None
    if namespace not in REGISTRARS or env_id in gym.envs.registry:
        return
    module, function, extra = REGISTRARS[namespace]
    import importlib

    try:
        registrar = getattr(importlib.import_module(module), function)
    except ImportError:
        raise ConfigError(
            f"environment {env_id!r} needs the {extra} package, which is not installed: pip install 'qntrpo[{extra}]'"
        ) from None
    registrar()


def env_directory(env_id: str) -> str:
    """The directory name of an env id in a sweep (``DIR/<env>/<label>/seed-<s>``): a namespaced id's
    ``/`` becomes ``-`` (``MinAtar/Breakout-v1`` → ``MinAtar-Breakout-v1``), so a run is always three levels
    below the sweep; other ids are their own names."""
    return env_id.replace("/", "-")


def check_env_id(env_id: str) -> None:
    """Raise ConfigError for an id Gymnasium does not know, suggesting close names.

    An id ``module:EnvId`` (Gymnasium's form) imports ``module`` first, as :func:`gymnasium.make` does,
    so that it registers ``EnvId``; a malformed id, or a module that cannot be imported or fails while
    importing, is refused naming the id and what went wrong.
    """
    if not isinstance(env_id, str) or not env_id:
        raise ConfigError("env must be a Gymnasium environment id such as Hopper-v5")
    given = env_id
    if ":" in env_id:  # Gymnasium's "module:EnvId" form: importing the module registers the env
        module, env_id = env_id.split(":", 1)
        _import_env_module(given, module, env_id)
    register_namespace(env_id)
    if env_id in gym.envs.registry:
        return
    close = difflib.get_close_matches(env_id, list(gym.envs.registry), n=3, cutoff=0.6)
    hint = (
        f"; did you mean {', '.join(close)}?"
        if close
        else "; `python -c 'import gymnasium; gymnasium.pprint_registry()'` lists them"
    )
    raise ConfigError(f"unknown environment id {env_id!r}{hint}")


def _import_env_module(given: str, module: str, env_id: str) -> None:
    """Import ``module`` of the id ``given`` (``module:env_id``), which should register ``env_id``."""
    form = "give module:EnvId, e.g. my_package.envs:MyEnv-v0, or a registered id such as Hopper-v5"
    if not module and env_id:
        raise ConfigError(
            f"environment id {given!r} has no module before the ':': name the module that registers {env_id} "
            f"(module:{env_id}), or drop the ':' if it is registered already"
        )
    if not module:
        raise ConfigError(f"environment id {given!r} has no module before the ':': {form}")
    if not env_id:
        raise ConfigError(f"environment id {given!r} has no environment after the ':': {form}")
    if ":" in env_id:
        raise ConfigError(f"environment id {given!r} has more than one ':': {form}")
    if not MODULE_NAME.fullmatch(module):
        raise ConfigError(f"environment id {given!r} names {module!r}, which is not a module name: {form}")
    import importlib

    try:
        importlib.import_module(module)
    except ImportError as exc:
        raise ConfigError(f"cannot import module {module!r} for environment {env_id!r}: {_one_line(exc)}") from None
    except (Exception, SystemExit) as exc:  # the module's own code failed: a bug or a missing resource there
        raise ConfigError(
            f"importing module {module!r} for environment {given!r} raised {type(exc).__name__}: "
            f"{_one_line(exc)}; fix the module, or what it needs, and try again"
        ) from None


def _one_line(exc: BaseException | gym.Space) -> str:
    """An exception's message, or a space, on one line (a module's error may span several)."""
    return " ".join(str(exc).split()) or "(no message)"


def make_env(env_id: str, render_mode: str | None = None) -> gym.Env:
    """The registered env with its registered wrappers (TimeLimit among them), without the env checker.

    The checker (``PassiveEnvChecker``) inspects every step's output; :func:`inspect_env` checks the spaces
    once instead.
    """
    register_namespace(env_id)  # in a sampling worker too, which has not checked the id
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
    problem = unsupported_observation(obs_space)
    if problem is not None:
        raise ConfigError(
            f"environment {env_id!r} has observation space {_one_line(obs_space)}, and qntrpo cannot read "
            f"{problem}: it reads Box (vectors, and uint8 or bool images), Discrete, MultiDiscrete, MultiBinary "
            "and a Dict of those; wrap it, e.g. with gymnasium.wrappers.FlattenObservation"
        )
    layout = ObservationLayout(obs_space)

    def info(act_dim: int, kind: str, nvec: tuple[int, ...] = (), low: Any = None, high: Any = None) -> EnvInfo:
        return EnvInfo(env_id, layout.dim, kind != "box", act_dim, low, high, max_steps, kind, nvec, layout)

    if isinstance(act_space, gym.spaces.Discrete):
        return info(int(act_space.n), "discrete", (int(act_space.n),))
    if isinstance(act_space, gym.spaces.MultiDiscrete) and act_space.nvec.ndim == 1 and not act_space.start.any():
        nvec = tuple(int(n) for n in act_space.nvec)
        return info(len(nvec), "multidiscrete", nvec)
    if isinstance(act_space, gym.spaces.MultiBinary) and len(act_space.shape) == 1:
        return info(int(act_space.shape[0]), "multibinary")
    if isinstance(act_space, gym.spaces.Box) and len(act_space.shape) == 1:
        low, high = act_space.low.astype(np.float64), act_space.high.astype(np.float64)
        return info(int(act_space.shape[0]), "box", (), low, high)
    raise ConfigError(
        f"environment {env_id!r} has action space {_one_line(act_space)}; qntrpo acts in 1-D Box, Discrete, "
        "MultiDiscrete (one axis, starting at 0) and MultiBinary (one axis) spaces: wrap it in a "
        "gymnasium.ActionWrapper that maps one of those onto it"
    )
