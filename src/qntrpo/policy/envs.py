"""Environment checks: a known id and supported spaces, refused with a clear message before any work."""

from __future__ import annotations

import contextlib
import difflib
import itertools
import math
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from ..errors import ConfigError
from ..settings.config import CommonConfig
from .spaces import ObservationLayout, channels_last, is_image, unsupported_observation


@dataclass(frozen=True)
class EnvInfo:
    """What the engine needs to know of an environment's spaces.

    ``obs_dim`` is the length of the flat observation (:class:`~qntrpo.policy.spaces.ObservationLayout`);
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


def check_env_id(env_id: str, *, read_from: str | None = None) -> None:
    """Raise ConfigError for an id Gymnasium does not know, suggesting close names.

    An id ``module:EnvId`` (Gymnasium's form) imports ``module`` first, as :func:`gymnasium.make` does,
    so that it registers ``EnvId``; a malformed id, or a module that cannot be imported or fails while
    importing, is refused naming the id and what went wrong.

    ``read_from`` is the file the id was read from (a checkpoint, a run's ``config.json``) when the user
    did not name the environment: importing a module runs its code, so a module a file names is never
    imported, and the id is refused naming the module and how to allow it (the user names the
    environment: ``env=`` of ``load``, ``--env`` of the command line). A module this process has imported
    already is no import (it runs no code), so such an id is used. Ids without a module (registered ids,
    and the namespaces of :data:`REGISTRARS`, whose packages are fixed) are checked as any other.
    This is the one place that decides whether an env id's module may be imported.
    """
    if not isinstance(env_id, str) or not env_id:
        raise ConfigError("env must be a Gymnasium environment id such as Hopper-v5")
    given = env_id
    if ":" in env_id:  # Gymnasium's "module:EnvId" form: importing the module registers the env
        module, env_id = env_id.split(":", 1)
        _import_env_module(given, module, env_id, read_from)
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


def _import_env_module(given: str, module: str, env_id: str, read_from: str | None = None) -> None:
    """Import ``module`` of the id ``given`` (``module:env_id``), which should register ``env_id``; refuse
    if the id was read from the file ``read_from`` and the module is not imported yet (:func:`check_env_id`)."""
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
    if read_from is not None and module not in sys.modules:  # a file's say-so never runs code
        raise ConfigError(
            f"{read_from} names environment {given!r}, and using it would import module {module!r}, which runs "
            f"that module's code; qntrpo imports no module a file names: if you trust {module}, name the "
            f"environment yourself with env={given}",
            ("env",),
        )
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


def inspect_env(env_id: str, config: CommonConfig | None = None, *, read_from: str | None = None) -> EnvInfo:
    """Build one env, check its spaces and describe them (:func:`describe_spaces`, for a run of ``config``);
    raise ConfigError if unsupported. ``read_from``: as for :func:`check_env_id`."""
    check_env_id(env_id, read_from=read_from)
    try:
        env = make_env(env_id)
    except (Exception, SystemExit) as exc:  # SystemExit: the env's constructor called exit()
        backend = os.environ.get("MUJOCO_GL")
        hint = f" (MUJOCO_GL={backend} is set: unset it, or choose a GL backend this machine has)" if backend else ""
        raise ConfigError(f"environment {env_id!r} could not be created: {type(exc).__name__}: {exc}{hint}") from None
    try:
        return describe_spaces(
            env_id, env.observation_space, env.action_space, env.spec.max_episode_steps if env.spec else None, config
        )
    finally:
        env.close()


def describe_spaces(
    env_id: str,
    obs_space: gym.Space,
    act_space: gym.Space,
    max_steps: int | None,
    config: CommonConfig | None = None,
) -> EnvInfo:
    """Describe an env's spaces, or refuse them in one line (ConfigError) before anything of their size is
    allocated: spaces qntrpo cannot read, an empty observation or action space, an image smaller than the
    convolutional encoder's filters, and spaces whose networks and batch would not fit in this machine's
    memory at ``config``'s ``hidden_sizes`` and ``batch_size`` (the defaults where it is None; see
    :func:`check_fits`)."""
    problem = unsupported_observation(obs_space)
    if problem is not None:
        raise ConfigError(
            f"environment {env_id!r} has observation space {_one_line(obs_space)}, and qntrpo cannot read "
            f"{problem}: it reads Box (vectors, and uint8 or bool images), Discrete, MultiDiscrete, MultiBinary "
            "and a Dict of those; wrap it, e.g. with gymnasium.wrappers.FlattenObservation"
        )
    if int(gym.spaces.flatdim(obs_space)) == 0:
        raise ConfigError(
            f"environment {env_id!r} has an empty observation space {_one_line(obs_space)}: the networks need at "
            "least one entry to read; give the env an observation (a constant one will do, e.g. Box(0, 1, (1,)))"
        )
    _check_images(env_id, obs_space)
    kind, act_dim, nvec = _action(env_id, act_space)
    if act_dim == 0:
        raise ConfigError(
            f"environment {env_id!r} has an empty action space {_one_line(act_space)}: a policy needs at least "
            "one action to choose; give the env an action space of one dimension or more"
        )
    logits = sum(nvec) if kind in ("discrete", "multidiscrete") else act_dim
    check_fits(
        env_id,
        obs_space,
        logits,
        1 if kind == "discrete" else act_dim,
        act_dim if kind == "box" else 0,
        config if config is not None else CommonConfig(),
    )
    layout = ObservationLayout(obs_space)
    low = high = None
    if isinstance(act_space, gym.spaces.Box):
        low, high = act_space.low.astype(np.float64), act_space.high.astype(np.float64)
    return EnvInfo(env_id, layout.dim, kind != "box", act_dim, low, high, max_steps, kind, nvec, layout)


def _action(env_id: str, space: gym.Space) -> tuple[str, int, tuple[int, ...]]:
    """The kind of an action space, its ``act_dim`` and ``nvec`` (:class:`EnvInfo`), or ConfigError."""
    if isinstance(space, gym.spaces.Discrete):
        return "discrete", int(space.n), (int(space.n),)
    if isinstance(space, gym.spaces.MultiDiscrete) and space.nvec.ndim == 1 and not space.start.any():
        nvec = tuple(int(n) for n in space.nvec)
        return "multidiscrete", len(nvec), nvec
    if isinstance(space, gym.spaces.MultiBinary) and len(space.shape) == 1:
        return "multibinary", int(space.shape[0]), ()
    if isinstance(space, gym.spaces.Box) and len(space.shape) == 1:
        return "box", int(space.shape[0]), ()
    raise ConfigError(
        f"environment {env_id!r} has action space {_one_line(space)}; qntrpo acts in 1-D Box, Discrete, "
        "MultiDiscrete (one axis, starting at 0) and MultiBinary (one axis) spaces: wrap it in a "
        "gymnasium.ActionWrapper that maps one of those onto it"
    )


# The layers of :func:`qntrpo.policy.policies.cnn`, as (filters, kernel, stride): the Nature-DQN network for
# images of NATURE_SIDE pixels a side or more (then NATURE_UNITS ReLU units), one layer of 3×3 filters for
# smaller ones, so that no image may be smaller than SMALLEST_SIDE. tests/test_hostile_envs.py checks that
# :func:`cnn_sizes` counts what ``cnn`` builds.
NATURE_LAYERS = ((32, 8, 4), (64, 4, 2), (64, 3, 1))
SMALL_LAYERS = ((16, 3, 1),)
NATURE_SIDE, NATURE_UNITS, SMALLEST_SIDE = 36, 512, 3


def image_chw(shape: tuple[int, ...]) -> tuple[int, int, int]:
    """Channels, height and width of an image stored as ``shape`` (HWC or CHW, as the layout reads it)."""
    a, b, c = (int(n) for n in shape)
    return (c, a, b) if channels_last((a, b, c)) else (a, b, c)


def cnn_sizes(chw: tuple[int, int, int]) -> tuple[int, int, int]:
    """The parameters, output features and activations per observation of the encoder ``cnn`` builds for
    an image of ``chw``, counted from its layers without building it."""
    channels, height, width = chw
    nature = min(height, width) >= NATURE_SIDE
    params = activations = 0
    for filters, kernel, stride in NATURE_LAYERS if nature else SMALL_LAYERS:
        params += filters * channels * kernel * kernel + filters
        channels, height, width = filters, (height - kernel) // stride + 1, (width - kernel) // stride + 1
        activations += channels * height * width
    features = channels * height * width
    if nature:
        params += features * NATURE_UNITS + NATURE_UNITS
        activations += NATURE_UNITS
        features = NATURE_UNITS
    return params, features, activations


def _check_images(env_id: str, space: gym.Space) -> None:
    """Refuse an image smaller than the encoder's 3×3 filters (it cannot be convolved)."""
    parts = space.spaces.items() if isinstance(space, gym.spaces.Dict) else [(None, space)]
    for key, part in parts:
        if not is_image(part):
            continue
        _, height, width = image_chw(part.shape or ())
        if min(height, width) < SMALLEST_SIDE:
            at = "" if key is None else f" at key {key!r}"
            raise ConfigError(
                f"environment {env_id!r} has an image observation{at} of {height}×{width} pixels "
                f"({_one_line(part)}), smaller than the {SMALLEST_SIDE}×{SMALLEST_SIDE} filters of the "
                f"convolutional encoder that reads images: enlarge it (e.g. gymnasium.wrappers.ResizeObservation "
                f"to {NATURE_SIDE}×{NATURE_SIDE} or more) or give it as a float32 Box, which the MLP reads whole"
            )


@dataclass(frozen=True)
class Footprint:
    """Bytes a run would hold, estimated from the layers its networks would have: ``parameters`` of the
    policy and value networks (their gradients take as much again), ``batch`` the observation and action
    buffers of one batch (raw, normalised and final observations, and the tensor the update reads), and
    ``activations`` one forward pass of the policy over the batch, kept for its gradient."""

    parameters: int
    batch: int
    activations: int

    @property
    def networks(self) -> int:
        return 2 * self.parameters

    @property
    def total(self) -> int:
        return self.networks + self.batch + self.activations


def _mlp_parameters(sizes: list[int]) -> int:
    return sum(a * b + b for a, b in itertools.pairwise(sizes))


def footprint(
    obs_space: gym.Space,
    logits: int,
    action_entries: int,
    log_std: int,
    hidden: tuple[int, ...],
    steps: int,
) -> Footprint:
    """The :class:`Footprint` of networks of ``hidden`` widths on ``obs_space`` with ``logits`` outputs (and
    ``log_std`` standard deviations), a batch of ``steps`` steps of ``action_entries`` action entries each,
    both networks in float64. Plain integers: a space of 2**40 entries gives its size, not an overflow."""
    parts = list(obs_space.spaces.values()) if isinstance(obs_space, gym.spaces.Dict) else [obs_space]
    obs_dim = int(gym.spaces.flatdim(obs_space))
    encoder = features = activations = 0
    rest = obs_dim
    for part in parts:
        if is_image(part):
            c, h, w = image_chw(part.shape or ())
            p, f, a = cnn_sizes((c, h, w))
            encoder, features, activations = encoder + p, features + f, activations + a
            rest -= c * h * w
    features += rest
    policy = encoder + _mlp_parameters([features, *hidden, logits]) + log_std
    value = encoder + _mlp_parameters([features, *hidden, 1])
    return Footprint(
        parameters=8 * (policy + value),
        batch=steps * 8 * (4 * obs_dim + 2 * action_entries),
        activations=steps * 8 * (activations + sum(hidden) + logits),
    )


def memory_limit() -> int | None:
    """The bytes of memory this process may use: the machine's physical memory, or its cgroup's limit where
    that is lower; None where neither can be read. The machine's whole memory rather than what is free at
    the moment, so that the same run is refused or not whatever else runs beside it."""
    limits = []
    with contextlib.suppress(ValueError, OSError, AttributeError):
        limits.append(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        with contextlib.suppress(OSError, ValueError):  # "max": no limit
            limits.append(int(Path(path).read_text().strip()))
    return min(limits) if limits else None


def _size(n: float) -> str:
    """Bytes in binary units: ``8.0 TiB``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024:
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.1f} EiB"


def check_fits(
    env_id: str, obs_space: gym.Space, logits: int, action_entries: int, log_std: int, config: CommonConfig
) -> None:
    """Refuse (ConfigError) spaces whose networks and batch (:func:`footprint`, at ``config``'s
    ``hidden_sizes`` and ``batch_size``) would need more than :func:`memory_limit`, with the estimate and
    what to lower."""
    limit = memory_limit()
    steps = -(-config.batch_size // config.n_envs) * config.n_envs  # batch_size/n_envs steps of every env
    need = footprint(obs_space, logits, action_entries, log_std, config.hidden_sizes, steps)
    if limit is None or need.total <= limit:
        return
    data = need.batch + need.activations
    obs_dim = int(gym.spaces.flatdim(obs_space))
    images = isinstance(obs_space, gym.spaces.Dict) and any(map(is_image, obs_space.spaces.values()))
    if logits > obs_dim:
        smaller = "give it fewer actions (the policy has an output for each choice or dimension)"
    elif images or is_image(obs_space):
        smaller = "give it smaller images (e.g. with gymnasium.wrappers.ResizeObservation)"
    else:
        smaller = "give it a smaller observation (a gymnasium.ObservationWrapper that keeps fewer entries)"
    if need.networks >= limit:  # the networks alone do not fit: no batch size helps
        fix = f"{smaller}, or lower hidden_sizes"
    else:
        fitting = (limit - need.networks) // 2 * steps // data  # steps that fit in half of what is left
        batch = 2 ** int(math.log2(fitting)) if fitting >= config.n_envs else 0
        example = f" (e.g. batch_size={batch})" if batch >= config.n_envs else ""
        fix = f"lower batch_size{example}, or {smaller}"
    hidden = ",".join(str(n) for n in config.hidden_sizes)
    raise ConfigError(
        f"environment {env_id!r} would need about {_size(need.total)} of memory, more than the {_size(limit)} "
        f"this machine has: {_size(need.networks)} for its parameters and their gradients (policy and value "
        f"networks of hidden_sizes={hidden} between {obs_dim} observation entries and {logits} action outputs) "
        f"and {_size(data)} for a batch of batch_size={config.batch_size} steps; {fix}",
        ("hidden_sizes", "batch_size"),
    )
