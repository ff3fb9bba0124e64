"""The settings this qntrpo no longer has (:data:`RETIRED`), and what a saved run or spec that names one
is read as (:func:`retired_settings`, :func:`retired_message`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Retired:
    """A setting this qntrpo no longer has: the value at which it changed nothing, the study whose result
    retired it (its report stays as the record), and the last commit that has it (and reruns that study).

    With ``values``, the setting stays and only those of its values are retired (``off`` is then unused):
    a saved run with one of them is read at the setting's default, where it cannot change what runs."""

    off: Any
    study: str
    commit: str
    values: tuple[Any, ...] = ()


# The options of experiments the project's own results rejected. A saved run or spec that sets one at its
# ``off`` value loads as if it did not; any other value is refused where it would change what runs (resume,
# a sweep), and ignored where it cannot (evaluating or reporting a finished run); so is a retired value of
# a setting that stays (``values``). See :meth:`qntrpo.settings.config.CommonConfig.from_dict`.
RETIRED: dict[str, Retired] = {
    "surrogate_clip": Retired(None, "docs/results/ablation-clip-1m (the clipped surrogate: no gain)", "2b650ba"),
    "trust_region": Retired("norm", "docs/design.md (the appendix's ΔᵀFΔ ≤ δ and ½ΔᵀFΔ ≤ δ, never better)", "2b650ba"),
    "holdout_fraction": Retired(0.0, "docs/results/fair-screen (the held-out stop lost to the guard stop)", "2b650ba"),
    "log_std_step": Retired("qntrm", "docs/results/log-std-trpo-1m (TRPO's log-std step: no gain)", "2b650ba"),
    "entropy_drop_limit": Retired(None, "docs/results/entropy-bound-1m (the entropy bound: no gain)", "2b650ba"),
    "ratio_quantile": Retired(
        1.0, "docs/results/step-confirm-1m (the ratio guard on the 99th percentile: rejected)", "6f196ce"
    ),
    "state_kl_limit": Retired(None, "docs/results/step-screen (the per-state KL guard: no gain)", "6f196ce"),
    "carry_radius": Retired(False, "docs/results/step-screen (the radius carried between steps: no gain)", "6f196ce"),
    "quadratic_model": Retired(
        "bfgs", "docs/results/curvature-screen (the structured model with Steihaug CG: behind TRPO)", "fcf9f36"
    ),
    "entropy_coef": Retired(0.0, "docs/results/ablation-entropy-1m (the entropy bonus: no gain)", "2d34c5c"),
    "value_precision": Retired(
        "float64", "docs/results/value-precision-1m (the float32 critic: no consistent effect)", "2d34c5c"
    ),
    "cg_tol": Retired(1e-10, "docs/results/cg-tol-1m (the inner CG's residual stop: behind the defaults)", "2d34c5c"),
    "initial_hessian": Retired("identity", "docs/results/bfgs-1m (B₀ = the Fisher: behind on Walker2d)", "2d34c5c"),
    "bfgs_cg_iterations": Retired(50, "docs/results/bfgs-1m (the CG of B₀ = the Fisher, retired with it)", "2d34c5c"),
    "curvature_test": Retired(
        None,
        "docs/results/fair-screen (the scale-free curvature tests: cosine behind TRPO, and behind Powell's "
        "damping in docs/results/bfgs-1m; model never screened)",
        "2d34c5c",
        values=("cosine", "model"),
    ),
}


def retired_settings(values: dict[str, Any]) -> dict[str, Any]:
    """The retired settings (:data:`RETIRED`) of ``values`` that are not at their ``off`` value, and those at
    a retired value of a setting that stays (:attr:`Retired.values`)."""
    out = {}
    for key, retired in RETIRED.items():
        if key in values:
            value = values[key]
            if retired.values:  # the setting stays: only these of its values are retired
                if isinstance(value, str) and value in retired.values:
                    out[key] = value
                continue
            off = value == retired.off or (
                retired.off is None and isinstance(value, str) and value.strip().lower() in ("none", "off", "")
            )
            if not off:
                out[key] = value
    return out


def retired_message(settings: dict[str, Any]) -> str:
    """One line naming each retired setting in use, the study that retired it, and what still works."""
    named = "; ".join(
        f"{key}={value!r} (retired: {RETIRED[key].study}; qntrpo at commit {RETIRED[key].commit} has it)"
        for key, value in settings.items()
    )
    kind = "value" if all(RETIRED[key].values for key in settings) else "option"  # a value of a setting that stays
    options, them = (f"that {kind}", "it") if len(settings) == 1 else (f"those {kind}s", "them")
    return (
        f"{named}: this qntrpo no longer has {options}, so it cannot train with {them}; such a run still "
        f"evaluates and reports, and qntrpo at the commit named beside each setting trains with {them}"
    )
