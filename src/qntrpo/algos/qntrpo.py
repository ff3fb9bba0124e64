"""QNTRPO: Quasi-Newton Trust Region Policy Optimization (Jha, Raghunathan & Romeres, CoRL 2019).

The policy step: K iterations of QNTRM (:func:`qntrpo.optim.minimize_qntrm`) on f = −L from θ_old, with
the metric F(θ_k) of the current inner iterate, and optionally a final check of the actual KL that scales
back a step whose KL exceeds ``final_kl_limit``. Everything else (sampling, advantages, the critic,
checkpoints) is :class:`~qntrpo.engine.agent.PolicyOptimizer`'s, as for TRPO.

Two guards bound the whole step from θ_old while QNTRM runs, not only each inner step from the last
iterate: an inner step whose trial point has an actual D̄_KL(θ_old ‖ θ) above ``inner_kl_limit``, or a
sample whose importance ratio π_θ/π_old leaves [1/c, c] for c = ``ratio_limit``, is rejected and the
radius shrinks (:func:`qntrpo.optim.minimize_qntrm`'s ``guard``). The ratio guard answers the failure
``docs/design.md`` diagnosed at small batches directly: the inner steps' positive feedback (the gradient
of r·Â weights each sample by its ratio r) cannot make a few samples carry the step. With ``guard_stop``
the inner loop ends at the first trial point a guard refuses instead, that last step shortened by
bisection to the guards' boundary: QNTRM's steps grow toward the region's edge and stop there, as
TRPO's single step does, instead of going on with smaller steps inside it.

This module is the whole algorithm: its settings (:class:`QNTRPOConfig`, whose solver fields take their
range rules from :class:`~qntrpo.optim.QNTRMOptions` through :data:`QNTRM_NAMES`), its step
(:func:`qntrpo_step`), its optimizer (:class:`QNTRPO`) and its ``progress.csv`` columns (:data:`ALGORITHM`).
"""

from __future__ import annotations

import dataclasses
import math
import statistics
from dataclasses import dataclass, field
from typing import Any

import torch

from ..engine.agent import PolicyOptimizer
from ..engine.objective import SurrogateProblem
from ..engine.progress import Column
from ..engine.steps import PolicyProblem, PolicyStep, _finite
from ..errors import ConfigError
from ..optim import DOGLEG, GD, QN, IterationRecord, OptionError, QNTRMOptions, minimize_qntrm
from ..optim.bfgs import CURVATURE_TESTS
from ..settings.config import CommonConfig, _meta, _solver_rules
from .registry import Algorithm
from .trpo import TRPOConfig, TRPOStepOptions, trpo_step

QNTRM_NAMES: dict[str, str] = {  # QNTRPOConfig field → QNTRMOptions field
    "inner_iterations": "max_iter",
    "accept_ratio": "accept_ratio",
    "expand_ratio": "expand_ratio",
    "shrink_factor": "shrink_factor",
    "expand_factor": "expand_factor",
    "min_curvature": "min_curvature",
    "curvature_test": "curvature_test",
    "scale_initial_hessian": "scale_initial",
    "max_radius": "max_radius",
    "initial_radius": "initial_radius",
    "cg_damping": "damping",
    "cg_iterations": "cg_max_iter",
}


# The settings of QNTRPO's policy step besides the metric's damping and CG iterations (TRPO's own
# ``cg_damping`` and ``cg_iterations``): what ``qntrpo.integrations.sb3.QNTRPO`` takes as keyword arguments.
QNTRPO_STEP_GUARDS = (
    "final_kl_limit",
    "inner_kl_limit",
    "ratio_limit",
    "guard_stop",
    "trpo_candidate",
)
TRPO_CANDIDATES = ("none", "compare", "start")
QNTRPO_STEP_SETTINGS = (
    *[name for name in QNTRM_NAMES if name not in ("cg_damping", "cg_iterations")],
    *QNTRPO_STEP_GUARDS,
)


def _qntrm_meta(help: str, name: str, **kw: Any) -> dict[str, Any]:
    """Metadata of a field that configures QNTRM, with the solver's range rule."""
    return {"help": help, **_solver_rules(QNTRMOptions, QNTRM_NAMES[name]), **kw}


@dataclass(frozen=True)
class QNTRPOConfig(CommonConfig):
    """QNTRPO's policy step: K iterations of QNTRM (dogleg + BFGS + adaptive radius)."""

    inner_iterations: int = field(
        default=10, metadata=_qntrm_meta("K, QNTRM iterations per policy step", "inner_iterations")
    )
    max_radius: float = field(default=0.4, metadata=_qntrm_meta("δ̄, the largest trust-region radius", "max_radius"))
    initial_radius: float = field(
        default=0.01, metadata=_qntrm_meta("δ₀ ∈ (0, δ̄], the radius of the first inner step", "initial_radius")
    )
    accept_ratio: float = field(
        default=0.1, metadata=_qntrm_meta("ν_, accept a step if actual/predicted reduction ≥ ν_", "accept_ratio")
    )
    expand_ratio: float = field(
        default=0.75, metadata=_qntrm_meta("ν̄, enlarge the radius if the ratio ≥ ν̄ on the boundary", "expand_ratio")
    )
    shrink_factor: float = field(
        default=0.3, metadata=_qntrm_meta("ω_ ∈ (0, 1), radius factor on rejection", "shrink_factor")
    )
    expand_factor: float = field(
        default=2.0, metadata=_qntrm_meta("ω̄ > 1, radius factor on expansion", "expand_factor")
    )
    min_curvature: float = field(
        default=1e-3,
        metadata=_qntrm_meta("κ of the absolute curvature test (powell takes every pair)", "min_curvature"),
    )
    curvature_test: str = field(
        default="powell",
        metadata=_qntrm_meta(
            "when a BFGS pair enters: absolute (sᵀy ≥ κ, the paper) or powell (every pair, Powell-damped to "
            "sᵀy ≥ 0.2·sᵀBs)",
            "curvature_test",
            choices=CURVATURE_TESTS,
        ),
    )
    scale_initial_hessian: bool = field(
        default=True,
        metadata=_qntrm_meta(
            "rescale B₀ = I with the first BFGS pair (to σI with σ = yᵀy/sᵀy); false = the paper",
            "scale_initial_hessian",
        ),
    )
    final_kl_limit: float | None = field(
        default=0.01,
        metadata=_meta(
            "if set, scale back a policy step whose actual KL(π_old‖π_new) exceeds it; none = off (the paper)",
            positive=True,
            optional=True,
        ),
    )
    inner_kl_limit: float | None = field(
        default=0.01,
        metadata=_meta(
            "if set, reject an inner step whose trial point's actual KL(π_old‖π) exceeds it, so that the whole "
            "step stays within it while QNTRM runs; none = off (the paper)",
            positive=True,
            optional=True,
        ),
    )
    ratio_limit: float | None = field(
        default=20.0,
        metadata=_meta(
            "if set (c > 1), reject an inner step that moves any sample's ratio π/π_old out of [1/c, c]; "
            "none = off (the paper)",
            above=1,
            optional=True,
        ),
    )
    guard_stop: bool = field(
        default=True,
        metadata=_meta(
            "end QNTRM's inner loop at the first trial point the inner KL or ratio guard refuses, that step "
            "shortened to the guard's boundary; false = shrink the radius and go on"
        ),
    )

    trpo_candidate: str = field(
        default="none",
        metadata=_meta(
            "TRPO's step from θ_old (the natural gradient scaled to final_kl_limit, TRPO's line search) beside "
            "QNTRM's: none; compare (keep whichever gains more surrogate, so the step never gains less than "
            "TRPO's, the trust region's Cauchy decrease); start (QNTRM starts from it)",
            choices=TRPO_CANDIDATES,
        ),
    )

    @property
    def algo(self) -> str:
        return "qntrpo"

    def step_guards(self) -> dict[str, Any]:
        """The keyword arguments of :func:`~qntrpo.algos.qntrpo.qntrpo_step` besides QNTRM's options."""
        guards: dict[str, Any] = {name: getattr(self, name) for name in QNTRPO_STEP_GUARDS}
        guards["trpo_candidate"] = self.trpo_candidate_options()
        return guards

    def trpo_candidate_options(self) -> tuple[str, TRPOStepOptions] | None:
        """``trpo_candidate`` and TRPO's step options for it (TRPO's line search, this config's metric and
        KL bound), or None."""
        if self.trpo_candidate == "none":
            return None
        max_kl = self.final_kl_limit if self.final_kl_limit is not None else self.inner_kl_limit
        assert max_kl is not None  # _check_relations
        trpo = TRPOConfig(max_kl=max_kl, cg_damping=self.cg_damping, cg_iterations=self.cg_iterations)
        return self.trpo_candidate, trpo.trpo_options()

    def _check_relations(self) -> None:
        super()._check_relations()
        if self.guard_stop and self.inner_kl_limit is None and self.ratio_limit is None:
            raise ConfigError(
                "guard_stop ends the inner loop at a guard's boundary, and no guard is set: "
                "set inner_kl_limit (e.g. 0.01) or ratio_limit, or set guard_stop=False",
                ("guard_stop", "inner_kl_limit", "ratio_limit"),
            )
        if self.trpo_candidate != "none" and self.final_kl_limit is None and self.inner_kl_limit is None:
            raise ConfigError(
                f"trpo_candidate={self.trpo_candidate} takes TRPO's step to a KL bound, and none is set: set "
                "final_kl_limit (e.g. 0.01) or set trpo_candidate=none",
                ("trpo_candidate", "final_kl_limit"),
            )
        self.qntrm_options()

    def qntrm_options(self) -> QNTRMOptions:
        """The :class:`~qntrpo.optim.QNTRMOptions` that this config sets (through :data:`QNTRM_NAMES`),
        with B₀ = I (the authors' code; ``scale_initial_hessian`` rescales it); the solver's rules are
        checked there and reported with this config's names."""
        values: dict[str, Any] = {solver: getattr(self, name) for name, solver in QNTRM_NAMES.items()}
        values["initial_hessian"] = 1.0
        try:
            return QNTRMOptions(**values)
        except OptionError as exc:
            config_names = {solver: name for name, solver in QNTRM_NAMES.items()}
            raise ConfigError(_rename(str(exc), config_names), tuple(QNTRM_NAMES)) from None


def _rename(message: str, names: dict[str, str]) -> str:
    """``message`` with every solver name in ``names`` replaced by its config name."""
    import re

    for solver, name in sorted(names.items(), key=lambda kv: -len(kv[0])):
        if solver != name:
            message = re.sub(rf"(?<![\w]){re.escape(solver)}(?![\w])", name, message)
    return message


@dataclass(frozen=True)
class QNTRMDetails:
    """QNTRM's inner loop: iterations, accepted and rejected steps (of those, rejected by a guard), pairs the
    model took, inner steps along which f curved up (sᵀy > 0, the only ones an undamped BFGS can use), the
    dogleg's branches (the quasi-Newton step, the scaled gradient step, a step on the segment between),
    whether the step is TRPO's or starts from it (``trpo_candidate``), the median ratio ν of actual to
    predicted change, the radius after the last iteration and the solver's status."""

    inner_iterations: int
    inner_accepted: int
    inner_rejected: int
    inner_guarded: int
    bfgs_updates: int
    curvature_positive: int
    steps_qn: int
    steps_gd: int
    steps_dogleg: int
    trpo_step_taken: int
    model_ratio: float
    final_radius: float
    solver_status: str

    @classmethod
    def skipped(cls) -> QNTRMDetails:
        """The details of an iteration whose batch had nothing to step on: no inner iteration."""
        return cls(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, math.nan, math.nan, "skipped")


def qntrpo_step(
    problem: PolicyProblem,
    opts: QNTRMOptions,
    final_kl_limit: float | None = None,
    *,
    inner_kl_limit: float | None = None,
    ratio_limit: float | None = None,
    guard_stop: bool = False,
    trpo_candidate: tuple[str, TRPOStepOptions] | None = None,
) -> PolicyStep:
    """QNTRPO's policy step: QNTRM with ``opts`` on ``problem`` from θ_old (the module docstring).

    Args:
        problem: the batch's surrogate, KL, log-ratios and Fisher products.
        opts: QNTRM's options (:meth:`qntrpo.algos.qntrpo.QNTRPOConfig.qntrm_options`).
        final_kl_limit: if set, a step whose actual KL exceeds it is scaled back until it does not.
        inner_kl_limit: if set, the inner KL guard: no trial point further than this KL from θ_old.
        ratio_limit: if set (c > 1), the ratio guard: every sample's π_θ/π_old within [1/c, c].
        guard_stop: end the inner loop at the first trial point a guard refuses, landing on the boundary.
        trpo_candidate: if set, ``(mode, options)``: TRPO's step with ``options`` from θ_old, and either
            ``"compare"``, keep it where it gains more surrogate than QNTRM's step, or ``"start"``, start
            QNTRM from it (the guards and the final check still measure from θ_old).
    """
    theta0 = problem.theta_old
    landing = ""
    mode, trpo = "none", None
    start = theta0
    if trpo_candidate is not None:
        mode, trpo_opts = trpo_candidate
        trpo = trpo_step(problem, trpo_opts)
        if mode == "start" and trpo.accepted:
            start = trpo.theta
    guard = _guard(problem, inner_kl_limit, ratio_limit)
    stop = _stop_at_guard if guard_stop else None
    result = minimize_qntrm(problem.loss_and_grad, start, problem.fisher_at, opts, stop, guard)
    theta, f = result.x, result.fun
    if trpo is not None and start is not theta0:
        f0 = -trpo.surrogate_before
    else:
        f0 = result.history[0].f if result.history else result.fun
    if guard is not None and guard.refused is not None and result.status == "callback":
        theta, f, landing = _land(problem, theta, f, guard)
    kinds = result.kind_counts()
    ratios = [r.nu for r in result.history if math.isfinite(r.nu)]  # the steps the ratio test saw
    details = QNTRMDetails(
        inner_iterations=result.nit,
        inner_accepted=result.n_accepted,
        inner_rejected=result.nit - result.n_accepted,
        inner_guarded=sum(r.reason in GUARDS for r in result.history),
        bfgs_updates=result.n_bfgs_updates,
        curvature_positive=sum(r.curvature > 0 for r in result.history),
        steps_qn=kinds.get(QN, 0),
        steps_gd=kinds.get(GD, 0),
        steps_dogleg=kinds.get(DOGLEG, 0),
        trpo_step_taken=int(start is not theta0),
        model_ratio=statistics.median(ratios) if ratios else math.nan,
        final_radius=result.radius,
        solver_status=result.status,
    )
    reasons = sorted({r.reason for r in result.history if r.reason})
    if result.status == "nonfinite_start":
        reasons.append("non-finite surrogate or gradient at θ_old")
    if landing:
        reasons.append(landing)
    kl = problem.kl(theta) if not torch.equal(theta, theta0) else 0.0
    if not _finite(kl):
        reasons.append("non-finite KL")
        theta, f, kl = theta0, f0, 0.0
    elif final_kl_limit is not None and kl > final_kl_limit:
        theta, f, kl, fraction = _backtrack_to_kl(problem, theta0, theta - theta0, f0, final_kl_limit, kl)
        reasons.append(f"final KL check: step scaled by {fraction:.3g}")
    cg_iterations = result.n_cg_iterations
    if trpo is not None:
        cg_iterations += trpo.cg_iterations
        if mode == "compare" and trpo.accepted and trpo.surrogate_after > -f:
            theta, f, kl = trpo.theta, -trpo.surrogate_after, trpo.kl
            details = dataclasses.replace(details, trpo_step_taken=1)
            reasons.append("TRPO's step gained more")
    accepted = not torch.equal(theta, theta0)  # "whether the parameters moved": a landing alone counts
    return PolicyStep(theta, -f0, -f, kl, accepted, "; ".join(reasons), cg_iterations, details)


KL_GUARD, RATIO_GUARD = "inner KL guard", "inner ratio guard"
GUARDS = (KL_GUARD, RATIO_GUARD)


class _Guard:
    """QNTRM's guard for the bounds on the distance of a trial point θ from θ_old (module docstring); it
    keeps the last point it refused."""

    def __init__(self, problem: PolicyProblem, inner_kl_limit: float | None, ratio_limit: float | None):
        self.problem, self.inner_kl_limit = problem, inner_kl_limit
        self.log_limit = math.inf if ratio_limit is None else math.log(ratio_limit)
        self.refused: torch.Tensor | None = None

    def reason(self, theta: torch.Tensor) -> str:
        if self.log_limit < math.inf and not float(self.problem.log_ratio(theta).abs().max()) <= self.log_limit:
            return RATIO_GUARD
        if self.inner_kl_limit is not None and not self.problem.kl(theta) <= self.inner_kl_limit:
            return KL_GUARD
        return ""

    def __call__(self, theta: torch.Tensor) -> str:
        reason = self.reason(theta)
        if reason:
            self.refused = theta
        return reason


def _guard(problem: PolicyProblem, inner_kl_limit: float | None, ratio_limit: float | None) -> _Guard | None:
    if inner_kl_limit is None and ratio_limit is None:
        return None
    return _Guard(problem, inner_kl_limit, ratio_limit)


def _stop_at_guard(x: torch.Tensor, record: IterationRecord) -> bool:
    return record.reason in GUARDS


def _land(
    problem: PolicyProblem, theta: torch.Tensor, f: float, guard: _Guard, bisections: int = 8
) -> tuple[torch.Tensor, float, str]:
    """The furthest point of the refused step θ → θ_refused that the guards allow (by bisection on its
    fraction) if f is lower there than at θ, else θ; f there and what was done. The refused trial passed
    QNTRM's ratio test, so the step improves f along most of its length."""
    assert guard.refused is not None
    step = guard.refused - theta
    inside, outside = 0.0, 1.0
    for _ in range(bisections):
        middle = 0.5 * (inside + outside)
        if guard.reason(theta + middle * step):
            outside = middle
        else:
            inside = middle
    landed = theta + inside * step
    f_landed = problem.loss(landed) if inside > 0.0 else math.inf
    if not (_finite(f_landed) and f_landed < f):
        return theta, f, "guard stop: no gain on the refused step"
    return landed, f_landed, f"guard stop: the refused step landed at {inside:.3g} of its length"


def _backtrack_to_kl(
    problem: PolicyProblem,
    theta0: torch.Tensor,
    step: torch.Tensor,
    f0: float,
    limit: float,
    kl: float,
    steps: int = 10,
) -> tuple[torch.Tensor, float, float, float]:
    """Shorten the step until the actual KL is within ``limit`` and f still decreases; else keep θ_old.

    The KL grows about quadratically along the step, so the first trial is 0.95·√(limit / KL); later
    trials halve it.
    """
    fraction = 0.95 * math.sqrt(limit / kl)
    for _ in range(steps):
        theta = theta0 + fraction * step
        f, new_kl = problem.loss(theta), problem.kl(theta)
        if _finite(f, new_kl) and new_kl <= limit and f < f0:
            return theta, f, new_kl, fraction
        fraction *= 0.5
    return theta0, f0, 0.0, 0.0


class QNTRPO(PolicyOptimizer):
    """Quasi-Newton Trust Region Policy Optimization (Jha, Raghunathan & Romeres, CoRL 2019)."""

    algo = "qntrpo"
    config_class = QNTRPOConfig
    details_class = QNTRMDetails
    config: QNTRPOConfig

    def policy_step(self, problem: SurrogateProblem) -> PolicyStep:
        cfg = self.config
        return qntrpo_step(problem, cfg.qntrm_options(), **cfg.step_guards())


ALGORITHM = Algorithm(
    "qntrpo",
    "QNTRPO",
    QNTRPO,
    (
        Column("inner_iterations", "QNTRM iterations"),
        Column("inner_accepted", "accepted inner steps"),
        Column("inner_rejected", "rejected inner steps"),
        Column("inner_guarded", "of which rejected by inner_kl_limit or ratio_limit"),
        Column("bfgs_updates", "inner iterations whose (s, y) pair entered the BFGS model"),
        Column("curvature_positive", "inner steps along which the surrogate curved up, sᵀy > 0"),
        Column("steps_qn", "inner steps that were the full quasi-Newton step"),
        Column("steps_gd", "inner steps that were the scaled gradient step"),
        Column("steps_dogleg", "inner steps on the dogleg segment"),
        Column(
            "trpo_step_taken", "1 where the step is TRPO's (trpo_candidate=compare) or QNTRM started from it (start)"
        ),
        Column("model_ratio", "median ratio ν of actual to predicted change over the inner steps the ratio test saw"),
        Column("final_radius", "trust-region radius δ after the last inner iteration"),
        Column("solver_status", "why QNTRM stopped: max_iter, gtol or nonfinite_start"),
    ),
    "tab:red",
)
