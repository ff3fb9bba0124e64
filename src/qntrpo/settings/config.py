"""The settings every algorithm shares (:class:`CommonConfig`; each algorithm's own config class, in its
module of :mod:`qntrpo.algos`, adds its step's), with validation that names the offending field and the fix.

The defaults are the best configuration measured at 1M steps on MuJoCo tasks (the fair test, docs/results/index.md):
the engine of sb3-contrib's tuned TRPO (2 envs × 1024 steps, λ 0.95, observations clipped to ±10, reward
normalisation, an Adam critic, CG 25, its line search, the KL per action dimension at 0.01) and, for
QNTRPO, the paper's QNTRM (K 10, ν̄ 0.75, ν_ 0.1, ω_ 0.3, ω̄ 2) with δ̄ 0.4, the inner KL guard and the
final KL check at 0.01, the ratio guard at 20 and the guard stop, and a BFGS model that learns: Powell's
damping, so that every pair enters, and B₀ = σI rescaled by the first pair. The paper's settings (batch
15000, λ 0.97, δ̄ 0.1, no check or guard, the curvature test sᵀy ≥ κ = 1e-3 with B₀ = I, and where the
paper is silent the authors' released code: observations clipped to ±5, a value function fitted by 25
L-BFGS iterations with L2 1e-3) are the ``paper`` preset (:mod:`qntrpo.settings.presets`).
Field names are the Python keyword arguments; the CLI flag is the name with dashes (``batch_size`` →
``--batch-size``).

The fields that configure a policy-step solver take their range rules from the solver's own options
(:class:`~qntrpo.algos.trpo.TRPOStepOptions`, :class:`~qntrpo.optim.QNTRMOptions`), so each rule is stated
once. TRPO's options carry the config's names; QNTRM, a general-purpose solver, has its own, and
:data:`qntrpo.algos.qntrpo.QNTRM_NAMES` is the one table between the two.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import re
from dataclasses import dataclass, field, fields
from typing import Any

from ..errors import ConfigError
from ..validation import range_problem
from .retired import RETIRED, retired_message, retired_settings

RAY_ADDRESS = re.compile(r"auto|[\w.\-]+:\d{1,5}")  # what ray_address takes: auto or host:port

# The largest seed: torch's generators take 64 bits (NumPy's take any size).
MAX_SEED = 2**64 - 1
# Sizes beyond which a run cannot allocate what it holds, refused before any work rather than failing
# mid-run. A batch is held whole: about 3.4 kB a step for CartPole-v1's 4 observations with the default
# networks (measured), more for larger observations, so 10⁷ steps already take some 34 GB.
MAX_BATCH_SIZE = 10**7
MAX_ENVS = 10**4
# Sampling workers: each a process of its own (a Ray actor, an envpool thread) stepping at least one env
# (n_workers ≤ n_envs, as SB3's SubprocVecEnv has one process per env), and past one a core they only take
# turns: 1024 is above the cores of the largest machines, and far below the processes a machine can start.
MAX_WORKERS = 1024
MAX_HIDDEN_UNITS = 10**4  # in all layers together: the weights between them grow with the square


def _sci(n: int) -> str:
    """A power of ten as the CLI takes it: 10**7 → ``1e7``."""
    return f"{n:.0e}".replace("e+0", "e").replace("e+", "e")


def _meta(help: str, **kw: Any) -> dict[str, Any]:
    return {"help": help, **kw}


def _solver_rules(options: type, name: str) -> dict[str, Any]:
    return dict(next(f for f in fields(options) if f.name == name).metadata)


@dataclass(frozen=True)
class CommonConfig:
    """Settings every algorithm shares (only the policy step differs between them)."""

    batch_size: int = field(
        default=2048,
        metadata=_meta(
            f"environment steps collected per iteration (N), at most {_sci(MAX_BATCH_SIZE)}",
            min=1,
            max=MAX_BATCH_SIZE,
            max_reason="a batch is held in memory whole, about 3.4 kB a step for CartPole-v1 and more "
            "for larger observations",
        ),
    )
    n_envs: int = field(
        default=2,
        metadata=_meta(
            f"environments stepped side by side; batch_size/n_envs steps each; at most {_sci(MAX_ENVS)}",
            min=1,
            max=MAX_ENVS,
            max_reason="every env is built and held in memory",
        ),
    )
    n_workers: int | None = field(
        default=None,
        metadata=_meta(
            "sampling processes, each stepping n_envs/n_workers envs for a whole segment (1 = in this process; "
            f"auto = one per core this process may use, at most n_envs); at most n_envs and {MAX_WORKERS}; "
            "the transitions do not depend on it",
            min=1,
            max=MAX_WORKERS,
            max_reason="each is a process of its own, and past one a core they only take turns; the largest "
            "machines have fewer cores",
            optional=True,
            auto=True,
            outcome=False,
        ),
    )
    env_backend: str = field(
        default="gymnasium",
        metadata=_meta(
            "what steps the environments: gymnasium (the reference) or envpool (C++ threads, n_workers of "
            "them; other seeding, no exact resume; the envpool extra)",
            choices=("gymnasium", "envpool"),
        ),
    )
    ray_address: str | None = field(
        default=None,
        metadata=_meta(
            "sample on the actors of the Ray cluster at this address ('auto' or host:port), n_workers of them "
            "(auto = one per CPU of the cluster, at most n_envs); none = local processes; the transitions do "
            "not depend on it",
            optional=True,
            text=RAY_ADDRESS,
            outcome=False,
        ),
    )
    critic_thread: bool = field(
        default=True,
        metadata=_meta(
            "where this process may use two or more cores, fit the critic in a second thread while the policy "
            "step runs (both start from the same batch and advantages; the numbers are the same, bit for bit); "
            "false = one after the other",
            outcome=False,
        ),
    )
    gamma: float = field(default=0.99, metadata=_meta("discount factor γ ∈ [0, 1]", unit=True))
    gae_lambda: float = field(default=0.95, metadata=_meta("GAE parameter λ ∈ [0, 1]", unit=True))
    hidden_sizes: tuple[int, ...] = field(
        default=(64, 64),
        metadata=_meta(
            f"hidden layer widths of policy and value MLPs, e.g. 64,64; at most {_sci(MAX_HIDDEN_UNITS)} units in all",
            max_units=MAX_HIDDEN_UNITS,
        ),
    )
    normalize_obs: bool = field(default=True, metadata=_meta("running mean/std observation normalisation"))
    obs_clip: float = field(default=10.0, metadata=_meta("clip normalised observations to ±obs_clip", positive=True))
    normalize_reward: bool = field(
        default=True,
        metadata=_meta(
            "divide rewards by the running std of the discounted return and clip them (VecNormalize's norm_reward)"
        ),
    )
    reward_clip: float = field(default=10.0, metadata=_meta("clip normalised rewards to ±reward_clip", positive=True))
    normalize_advantages: bool = field(default=True, metadata=_meta("standardise advantages per batch"))
    kl_per_action_dim: bool = field(
        default=True,
        metadata=_meta(
            "measure a Box policy's KL as the mean over its A action dimensions, not their sum, as sb3-contrib's "
            "TRPO does: max_kl then allows a joint KL of A·max_kl and the damping acts as A·cg_damping"
        ),
    )
    policy_head_gain: float | None = field(
        default=0.01,
        metadata=_meta(
            "orthogonal-init gain of the policy's output layer; none = 0.1 for a Gaussian mean (the authors' "
            "code), 0.01 for logits; SB3 uses 0.01 for both",
            positive=True,
            optional=True,
        ),
    )
    value_fit: str = field(
        default="adam",
        metadata=_meta(
            "how V is fitted each iteration: lbfgs (full batch, the paper) or adam (minibatch epochs, SB3)",
            choices=("lbfgs", "adam"),
        ),
    )
    value_iterations: int = field(default=25, metadata=_meta("L-BFGS iterations of the value fit per iteration", min=1))
    value_l2: float = field(
        default=1e-3, metadata=_meta("L2 penalty on the value network's weights (L-BFGS fit)", nonneg=True)
    )
    value_lr: float = field(default=1e-3, metadata=_meta("Adam learning rate of the value fit", positive=True))
    value_epochs: int = field(default=20, metadata=_meta("Adam epochs over the batch per iteration", min=1))
    value_minibatch: int = field(default=128, metadata=_meta("Adam minibatch size of the value fit", min=1))
    cg_iterations: int = field(default=25, metadata=_meta("conjugate-gradient iterations for F⁻¹g", min=1))
    cg_damping: float = field(default=0.1, metadata=_meta("damping λ in F + λI", nonneg=True))
    fisher_fraction: float = field(
        default=1.0,
        metadata=_meta("fraction of the batch used for Fisher-vector products, (0, 1] (1 = the paper)", fraction=True),
    )
    fisher_precision: str = field(
        default="float32",
        metadata=_meta(
            "arithmetic of Fisher-vector products: float32 (about twice as fast) or float64",
            choices=("float64", "float32"),
        ),
    )
    checkpoint_every: int = field(
        default=10, metadata=_meta("iterations between checkpoints in a run directory", min=1)
    )

    @property
    def algo(self) -> str:
        raise NotImplementedError

    def validate(self, relations: bool = True) -> None:
        """Raise :class:`ConfigError` for the first invalid field, then (``relations``) for the first
        combination of fields that cannot run together."""
        for f in fields(self):
            _check_field(f, getattr(self, f.name))
        if relations:
            self._check_relations()

    def _check_relations(self) -> None:
        if self.batch_size < self.n_envs:
            raise ConfigError(
                f"batch_size ({self.batch_size}) must be ≥ n_envs ({self.n_envs}): lower n_envs or raise batch_size",
                ("batch_size", "n_envs"),
            )
        if self.env_backend == "envpool" and self.ray_address is not None:
            raise ConfigError(
                "env_backend envpool steps every env in this process: it cannot sample on a Ray cluster; "
                "drop ray_address or use env_backend=gymnasium",
                ("env_backend", "ray_address"),
            )
        if self.n_workers is not None and self.n_workers > self.n_envs:
            raise ConfigError(
                f"n_workers ({self.n_workers}) must be ≤ n_envs ({self.n_envs}): each worker steps "
                f"at least one env; lower n_workers or raise n_envs",
                ("n_workers", "n_envs"),
            )

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["hidden_sizes"] = list(self.hidden_sizes)
        return out

    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    def sampling_workers(self) -> int:
        """``n_workers``, or for auto one sampling process per core this process may use, at most ``n_envs``
        (and :data:`MAX_WORKERS`)."""
        if self.n_workers is not None:
            return self.n_workers
        import os

        return max(1, min(self.n_envs, len(os.sched_getaffinity(0)), MAX_WORKERS))

    @classmethod
    def outcome_fields(cls) -> list[str]:
        """The fields that change what a run computes (all but those marked ``outcome=False``, such as
        ``n_workers``, whose sampler yields the same transitions for any value)."""
        return [f.name for f in fields(cls) if f.metadata.get("outcome", True)]

    @classmethod
    def placement_fields(cls) -> list[str]:
        """The fields that say where a run samples, not what it computes (``n_workers``, ``ray_address``)."""
        outcome = set(cls.outcome_fields())
        return [name for name in cls.field_names() if name not in outcome]

    @classmethod
    def from_dict(cls, values: dict[str, Any], retired: str = "refuse") -> CommonConfig:
        """Build and validate from plain values (a config file, CLI strings, keyword arguments).

        A retired setting (:data:`RETIRED`) at its ``off`` value is dropped; at another value it is refused
        (``retired="refuse"``: it would change what runs) or dropped too (``retired="ignore"``: to read a
        finished run's settings, which evaluating or reporting it does not need). Dropped at another value,
        it may have been what the other settings' relations relied on (the guard that ``guard_stop``
        stops at), so those are not checked then: such a config reads a run, it never trains one. A
        retired value of a setting that stays is read so too, the setting at its default."""
        in_use = retired_settings(values)
        if in_use and retired == "refuse":
            raise ConfigError(retired_message(in_use))
        known = {f.name: f for f in fields(cls)}
        kwargs = {}
        for key, raw in values.items():
            if key in RETIRED and (key not in known or key in in_use):
                continue
            if key not in known:
                raise ConfigError(_unknown_key_message(key, cls))
            kwargs[key] = coerce(known[key], raw)
        config = cls(**kwargs)
        config.validate(relations=not in_use)
        return config


CONFIGS: dict[str, type[CommonConfig]] = {}
"""Each algorithm's config class by its name, in the order of :data:`qntrpo.algos.REGISTRY`, which fills it:
the algorithms lie above the settings their classes extend. Read to say which algorithm a key belongs to
and which fields a preset sets for an algorithm (:mod:`qntrpo.settings.presets`)."""


def _unknown_key_message(key: str, cls: type[CommonConfig]) -> str:
    import difflib

    names = [f.name for f in fields(cls)]
    close = difflib.get_close_matches(key, names, n=1)
    owners = [algo for algo, c in CONFIGS.items() if c is not cls and key in c.field_names()]
    if owners:
        return (
            f"hyperparameter {key} applies to algo {' or '.join(owners)} only, not {cls().algo}: remove it or "
            "change the algorithm"
        )
    hint = f" (did you mean {close[0]}?)" if close else ""
    return f"unknown hyperparameter {key}{hint}: valid names are listed by `qntrpo train --help`"


def coerce(f: dataclasses.Field[Any], raw: Any) -> Any:
    """Convert ``raw`` (a string from the CLI or a value from a file) to the field's type, or raise ConfigError."""
    name, default = f.name, f.default
    meta = f.metadata
    none_words = ("none", "off", "", "auto") if meta.get("auto") else ("none", "off", "")
    if meta.get("optional") and (raw is None or (isinstance(raw, str) and raw.strip().lower() in none_words)):
        return None
    try:
        if isinstance(default, bool):
            if isinstance(raw, bool):
                return raw
            if isinstance(raw, str) and raw.strip().lower() in ("true", "1", "yes", "on", "false", "0", "no", "off"):
                return raw.strip().lower() in ("true", "1", "yes", "on")
            raise ValueError
        if isinstance(default, tuple):
            items = raw.split(",") if isinstance(raw, str) else list(raw)
            out = tuple(_to_int(x) for x in items)
            if not out or any(v < 1 for v in out):
                raise ValueError
            return out
        if meta.get("text"):
            if not isinstance(raw, str) or not raw.strip():
                raise ValueError
            return raw.strip()
        if isinstance(default, int) or (default is None and "min" in meta):
            return _to_int(raw)
        if isinstance(default, float) or meta.get("optional"):
            if isinstance(raw, bool):
                raise ValueError
            return float(raw)
        if isinstance(default, str):
            if not isinstance(raw, str):
                raise ValueError
            return raw
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"{name} must be {_kind(f)}, got {raw!r}: e.g. {name}={_example(f)}", (name,)) from None
    return raw


def parse_int(name: str, raw: Any, minimum: int, maximum: int | None = None, why: str = "") -> int:
    """``raw`` (an int, or a string such as ``"1e6"`` or ``"100_000"``) as an integer ≥ ``minimum`` (and
    ≤ ``maximum``, ``why`` saying why), or ConfigError naming ``name``: the one integer rule of the package
    (hyperparameters, seeds, step counts)."""
    try:
        value = _to_int(raw)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"{name} must be an integer, got {raw!r}", (name,)) from None
    if value < minimum:
        raise ConfigError(f"{name} must be ≥ {minimum}, got {value}", (name,))
    if maximum is not None and value > maximum:
        raise ConfigError(f"{name} must be ≤ {maximum}{f' ({why})' if why else ''}, got {value}", (name,))
    return value


def check_total_steps(total_steps: Any) -> int:
    """A positive number of environment steps to train for, or ConfigError."""
    if isinstance(total_steps, bool) or not isinstance(total_steps, int) or total_steps < 1:
        raise ConfigError(
            f"total_steps must be a positive integer, got {total_steps!r}: e.g. total_steps=100000", ("total_steps",)
        )
    return total_steps


def check_seed(seed: Any) -> int:
    """A non-negative integer seed that torch takes (at most :data:`MAX_SEED`, 64 bits), or ConfigError."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}: e.g. seed=0", ("seed",))
    if seed > MAX_SEED:
        raise ConfigError(
            f"seed must be ≤ {MAX_SEED} (2**64 - 1: torch takes 64-bit seeds), got {seed}: e.g. seed=0",
            ("seed",),
        )
    return seed


def _to_int(raw: Any) -> int:
    if isinstance(raw, bool):
        raise ValueError
    if isinstance(raw, int):
        return raw
    if isinstance(raw, float):
        if raw.is_integer():
            return int(raw)
        raise ValueError
    text = str(raw).strip().replace("_", "")
    with contextlib.suppress(ValueError):  # digits exactly, however many: a seed of 20 digits is no float
        return int(text)
    value = float(text)
    if not value.is_integer() or not math.isfinite(value):
        raise ValueError
    return int(value)


def _kind(f: dataclasses.Field[Any]) -> str:
    d = f.default
    if f.metadata.get("text"):
        return "auto, host:port or none"
    if isinstance(d, bool):
        return "true or false"
    if isinstance(d, tuple):
        return "a comma-separated list of positive integers"
    if isinstance(d, int):
        return "an integer"
    if d is None and "min" in f.metadata:
        return "an integer or " + ("auto" if f.metadata.get("auto") else "none")
    if isinstance(d, str):
        return "one of " + ", ".join(f.metadata["choices"])
    return "a number" + (" or none" if f.metadata.get("optional") else "")


def _example(f: dataclasses.Field[Any]) -> str:
    d = f.default
    if isinstance(d, tuple):
        return ",".join(map(str, d))
    if f.metadata.get("text"):
        return "auto"
    if d is None:
        return "2" if "min" in f.metadata else "0.02"
    return str(d).lower() if isinstance(d, bool) else str(d)


def _check_field(f: dataclasses.Field[Any], value: Any) -> None:
    name, meta = f.name, f.metadata
    if value is None and meta.get("optional"):
        return
    fix = f"e.g. {name}={_example(f)}"
    if meta.get("text"):
        if not isinstance(value, str) or not meta["text"].fullmatch(value):
            raise ConfigError(f"{name} must be {_kind(f)}, got {value!r}: {fix}", (name,))
        return
    if "choices" in meta:
        if value not in meta["choices"]:
            raise ConfigError(f"{name} must be one of {', '.join(meta['choices'])}, got {value!r}: {fix}", (name,))
        return
    if "max_units" in meta and isinstance(value, tuple) and sum(value) > meta["max_units"]:
        raise ConfigError(
            f"{name} must have at most {meta['max_units']} units in all (the networks' weights grow with "
            f"the square of their widths), got {','.join(map(str, value))}: {fix}",
            (name,),
        )
    if isinstance(f.default, (bool, tuple)):
        return
    problem = range_problem(name, value, meta)
    if problem is None and (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)):
        problem = f"{name} must be {_kind(f)}, got {value!r}"
    if problem is not None:
        raise ConfigError(f"{problem}: {fix}", (name,))
