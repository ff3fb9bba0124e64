"""Hyperparameters of TRPO and QNTRPO, with validation that names the offending field and the fix.

The defaults are the paper's (batch 15000, γ 0.99, λ 0.97, K 10, ν̄ 0.75, ν_ 0.1, ω_ 0.3, ω̄ 2, κ 1e-3, δ̄ 0.1)
and, where the paper is silent, the authors' released code (64-64 tanh networks, observations normalised
and clipped to ±5, advantages normalised, value function fitted by 25 L-BFGS iterations with L2 1e-3).
Field names are the Python keyword arguments; the CLI flag is the name with dashes (``batch_size`` →
``--batch-size``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any


class ConfigError(ValueError):
    """A hyperparameter, environment or path the user gave cannot be used; the message says why and how to fix it."""


def _meta(help: str, **kw: Any) -> dict:
    return {"help": help, **kw}


@dataclass(frozen=True)
class CommonConfig:
    """Settings shared by TRPO and QNTRPO (only the policy step differs)."""

    batch_size: int = field(default=15000, metadata=_meta("environment steps collected per iteration (N)", min=1))
    n_envs: int = field(default=8, metadata=_meta("environments stepped side by side; batch_size/n_envs steps each", min=1))
    n_workers: int = field(default=1, metadata=_meta("sampling processes, each stepping n_envs/n_workers envs for a whole segment (1 = in this process)", min=1))
    gamma: float = field(default=0.99, metadata=_meta("discount factor γ ∈ [0, 1]", unit=True))
    gae_lambda: float = field(default=0.97, metadata=_meta("GAE parameter λ ∈ [0, 1]", unit=True))
    hidden_sizes: tuple[int, ...] = field(default=(64, 64), metadata=_meta("hidden layer widths of policy and value MLPs, e.g. 64,64"))
    normalize_obs: bool = field(default=True, metadata=_meta("running mean/std observation normalisation"))
    obs_clip: float = field(default=5.0, metadata=_meta("clip normalised observations to ±obs_clip", positive=True))
    normalize_advantages: bool = field(default=True, metadata=_meta("standardise advantages per batch"))
    value_iterations: int = field(default=25, metadata=_meta("L-BFGS iterations of the value fit per iteration", min=1))
    value_l2: float = field(default=1e-3, metadata=_meta("L2 penalty on the value network's weights", nonneg=True))
    cg_iterations: int = field(default=10, metadata=_meta("conjugate-gradient iterations for F⁻¹g", min=1))
    cg_damping: float = field(default=0.1, metadata=_meta("damping λ in F + λI", nonneg=True))
    fisher_fraction: float = field(default=1.0, metadata=_meta("fraction of the batch used for Fisher-vector products, (0, 1]", fraction=True))
    fisher_precision: str = field(default="float32", metadata=_meta("arithmetic of Fisher-vector products: float32 (about twice as fast) or float64",
                                                                      choices=("float64", "float32")))
    surrogate_clip: float | None = field(default=None, metadata=_meta(
        "if set, ε of a pessimistic clipped surrogate mean(min(rÂ, clip(r, 1±ε)Â)) in place of mean(rÂ); "
        "none = off (the paper)", positive=True, optional=True))
    entropy_coef: float = field(default=0.0, metadata=_meta(
        "c ≥ 0 of an entropy bonus: the policy step maximises L + c·H̄(π_θ), H̄ the batch-mean policy entropy; "
        "0 = off (the paper)", nonneg=True))
    checkpoint_every: int = field(default=10, metadata=_meta("iterations between checkpoints in a run directory", min=1))

    @property
    def algo(self) -> str:
        raise NotImplementedError

    def validate(self) -> None:
        """Raise :class:`ConfigError` for the first invalid field."""
        for f in fields(self):
            _check_field(f, getattr(self, f.name))
        self._check_relations()

    def _check_relations(self) -> None:
        if self.batch_size < self.n_envs:
            raise ConfigError(f"batch_size ({self.batch_size}) must be ≥ n_envs ({self.n_envs}): "
                              f"lower --n-envs or raise --batch-size")
        if self.n_workers > self.n_envs:
            raise ConfigError(f"n_workers ({self.n_workers}) must be ≤ n_envs ({self.n_envs}): each worker steps "
                              f"at least one env; lower --n-workers or raise --n-envs")

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["hidden_sizes"] = list(self.hidden_sizes)
        return out

    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "CommonConfig":
        """Build and validate from plain values (a config file, CLI strings, keyword arguments)."""
        known = {f.name: f for f in fields(cls)}
        kwargs = {}
        for key, raw in values.items():
            if key not in known:
                raise ConfigError(_unknown_key_message(key, cls))
            kwargs[key] = coerce(known[key], raw)
        config = cls(**kwargs)
        config.validate()
        return config


@dataclass(frozen=True)
class TRPOConfig(CommonConfig):
    """TRPO's policy step: natural gradient scaled to max_kl, then a backtracking line search."""

    max_kl: float = field(default=0.01, metadata=_meta("KL bound δ of the TRPO step", positive=True))
    line_search_steps: int = field(default=10, metadata=_meta("backtracking steps before giving up", min=1))
    line_search_shrink: float = field(default=0.5, metadata=_meta("step fraction factor per backtrack, (0, 1)", open_unit=True))
    line_search_accept: float = field(default=0.1, metadata=_meta("accept if improvement ≥ this × expected improvement", nonneg=True))

    @property
    def algo(self) -> str:
        return "trpo"


@dataclass(frozen=True)
class QNTRPOConfig(CommonConfig):
    """QNTRPO's policy step: K iterations of QNTRM (dogleg + BFGS + adaptive radius)."""

    inner_iterations: int = field(default=10, metadata=_meta("K, QNTRM iterations per policy step", min=1))
    max_radius: float = field(default=0.1, metadata=_meta("δ̄, the largest trust-region radius", positive=True))
    initial_radius: float = field(default=0.01, metadata=_meta("δ₀ ∈ (0, δ̄], the radius of the first inner step", positive=True))
    accept_ratio: float = field(default=0.1, metadata=_meta("ν_, accept a step if actual/predicted reduction ≥ ν_"))
    expand_ratio: float = field(default=0.75, metadata=_meta("ν̄, enlarge the radius if the ratio ≥ ν̄ on the boundary"))
    shrink_factor: float = field(default=0.3, metadata=_meta("ω_ ∈ (0, 1), radius factor on rejection", open_unit=True))
    expand_factor: float = field(default=2.0, metadata=_meta("ω̄ > 1, radius factor on expansion"))
    min_curvature: float = field(default=1e-3, metadata=_meta("κ, update BFGS only if sᵀy ≥ κ", positive=True))
    trust_region: str = field(default="norm", metadata=_meta("what δ bounds: kl (½ΔᵀFΔ ≤ δ), quadratic (ΔᵀFΔ ≤ δ) or norm (√ΔᵀFΔ ≤ δ)",
                                                           choices=("kl", "quadratic", "norm")))
    initial_hessian: str = field(default="identity", metadata=_meta("B₀: identity (the authors' code) or fisher (damped Fisher at θ_old; first step = TRPO's)",
                                                                  choices=("fisher", "identity")))
    bfgs_cg_iterations: int = field(default=50, metadata=_meta("CG iterations for B⁻¹g when B₀ is the Fisher", min=1))
    final_kl_limit: float | None = field(default=None, metadata=_meta("if set, scale back a policy step whose actual KL(π_old‖π_new) exceeds it; none = off (the paper)",
                                                                      positive=True, optional=True))

    @property
    def algo(self) -> str:
        return "qntrpo"

    def _check_relations(self) -> None:
        super()._check_relations()
        if not 0 < self.accept_ratio < self.expand_ratio < 1:
            raise ConfigError(f"need 0 < accept_ratio < expand_ratio < 1, got accept_ratio={self.accept_ratio} and "
                              f"expand_ratio={self.expand_ratio}: e.g. --accept-ratio 0.1 --expand-ratio 0.75")
        if self.expand_factor <= 1:
            raise ConfigError(f"expand_factor must be > 1, got {self.expand_factor}: e.g. --expand-factor 2")
        if self.initial_radius > self.max_radius:
            raise ConfigError(f"initial_radius ({self.initial_radius}) must be ≤ max_radius ({self.max_radius}): "
                              f"lower --initial-radius or raise --max-radius")

    def qntrm_options(self):
        from ..optim import QNTRMOptions

        return QNTRMOptions(
            max_iter=self.inner_iterations, accept_ratio=self.accept_ratio, expand_ratio=self.expand_ratio,
            shrink_factor=self.shrink_factor, expand_factor=self.expand_factor, min_curvature=self.min_curvature,
            max_radius=self.max_radius, initial_radius=self.initial_radius, constraint=self.trust_region,
            initial_hessian="metric" if self.initial_hessian == "fisher" else 1.0, damping=self.cg_damping,
            cg_max_iter=self.cg_iterations, bfgs_cg_max_iter=self.bfgs_cg_iterations,
        )


CONFIGS: dict[str, type[CommonConfig]] = {"trpo": TRPOConfig, "qntrpo": QNTRPOConfig}


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _unknown_key_message(key: str, cls: type[CommonConfig]) -> str:
    import difflib

    names = [f.name for f in fields(cls)]
    close = difflib.get_close_matches(key, names, n=1)
    others = [c for algo, c in CONFIGS.items() if c is not cls and key in c.field_names()]
    if others:
        owner = next(a for a, c in CONFIGS.items() if c is others[0])
        return f"hyperparameter {key} applies to algo {owner} only, not {cls().algo}: remove it or change the algorithm"
    hint = f" (did you mean {close[0]}?)" if close else ""
    return f"unknown hyperparameter {key}{hint}: valid names are listed by `qntrpo train --help`"


def coerce(f: dataclasses.Field, raw: Any) -> Any:
    """Convert ``raw`` (a string from the CLI or a value from a file) to the field's type, or raise ConfigError."""
    name, default = f.name, f.default
    meta = f.metadata
    if meta.get("optional") and (raw is None or (isinstance(raw, str) and raw.strip().lower() in ("none", "off", ""))):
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
        if isinstance(default, int):
            return _to_int(raw)
        if isinstance(default, float) or meta.get("optional"):
            if isinstance(raw, bool):
                raise ValueError
            return float(raw)
        if isinstance(default, str):
            if not isinstance(raw, str):
                raise ValueError
            return raw
    except (TypeError, ValueError):
        kind = _kind(f)
        raise ConfigError(f"{name} must be {kind}, got {raw!r}: e.g. {flag(name)} {_example(f)}") from None
    return raw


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
    value = float(text)
    if not value.is_integer() or not math.isfinite(value):
        raise ValueError
    return int(value)


def _kind(f: dataclasses.Field) -> str:
    d = f.default
    if isinstance(d, bool):
        return "true or false"
    if isinstance(d, tuple):
        return "a comma-separated list of positive integers"
    if isinstance(d, int):
        return "an integer"
    if isinstance(d, str):
        return "one of " + ", ".join(f.metadata["choices"])
    return "a number" + (" or none" if f.metadata.get("optional") else "")


def _example(f: dataclasses.Field) -> str:
    d = f.default
    if isinstance(d, tuple):
        return ",".join(map(str, d))
    if d is None:
        return "0.02"
    return str(d).lower() if isinstance(d, bool) else str(d)


def _check_field(f: dataclasses.Field, value: Any) -> None:
    name, meta = f.name, f.metadata
    fix = f"e.g. {flag(name)} {_example(f)}"
    if value is None and meta.get("optional"):
        return
    if "choices" in meta:
        if value not in meta["choices"]:
            raise ConfigError(f"{name} must be one of {', '.join(meta['choices'])}, got {value!r}: {fix}")
        return
    if isinstance(f.default, (bool, tuple)):
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name} must be {_kind(f)}, got {value!r}: {fix}")
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}: {fix}")
    if "min" in meta and value < meta["min"]:
        raise ConfigError(f"{name} must be ≥ {meta['min']}, got {value}: {fix}")
    if meta.get("unit") and not 0 <= value <= 1:
        raise ConfigError(f"{name} must lie in [0, 1], got {value}: {fix}")
    if meta.get("open_unit") and not 0 < value < 1:
        raise ConfigError(f"{name} must lie in (0, 1), got {value}: {fix}")
    if meta.get("fraction") and not 0 < value <= 1:
        raise ConfigError(f"{name} must lie in (0, 1], got {value}: {fix}")
    if meta.get("positive") and not value > 0:
        raise ConfigError(f"{name} must be > 0, got {value}: {fix}")
    if meta.get("nonneg") and not value >= 0:
        raise ConfigError(f"{name} must be ≥ 0, got {value}: {fix}")
