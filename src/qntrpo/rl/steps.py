"""The two policy-step solvers. Everything else in training is shared; this is the paper's one difference.

* :func:`trpo_step` — Schulman et al. (2015): the natural-gradient direction x = (F + λI)⁻¹(−∇f) by CG,
  scaled so that ½xᵀ(F + λI)x = δ_KL, then a backtracking line search that accepts the first fraction with
  a positive improvement at least ``line_search_accept`` of the linear prediction and a KL within
  ``kl_tolerance · max_kl``; if none qualifies the parameters stay at θ_old.
* :func:`qntrpo_step` — K iterations of QNTRM (:func:`qntrpo.optim.minimize_qntrm`) on f from θ_old, with
  the metric F(θ_k) of the current inner iterate, and optionally a final check of the actual KL.

Two guards bound the whole step from θ_old while QNTRM runs, not only each inner step from the last
iterate: an inner step whose trial point has an actual D̄_KL(θ_old ‖ θ) above ``inner_kl_limit``, or a
sample whose importance ratio π_θ/π_old leaves [1/c, c] for c = ``ratio_limit``, is rejected and the
radius shrinks (:func:`qntrpo.optim.minimize_qntrm`'s ``guard``). The ratio guard answers the failure
``docs/design.md`` diagnosed at small batches directly: the inner steps' positive feedback (the gradient
of r·Â weights each sample by its ratio r) cannot make a few samples carry the step. With ``guard_stop``
the inner loop ends at the first trial point a guard refuses instead, that last step shortened by
bisection to the guards' boundary: QNTRM's steps grow toward the region's edge and stop there, as
TRPO's single step does, instead of going on with smaller steps inside it.

Both return a :class:`PolicyStep`: the new flat parameters and what the step did. A step whose
surrogate, gradient or KL is not finite is rejected: θ_old is kept and the reason recorded.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any, Protocol

import torch

from ..optim import DOGLEG, GD, QN, IterationRecord, QNTRMOptions, conjugate_gradient, minimize_qntrm
from ..validation import range_problem


class PolicyProblem(Protocol):
    """What the two steps need of a policy problem: :class:`~qntrpo.rl.objective.SurrogateProblem` is one,
    and so is the rollout problem of :class:`qntrpo.sb3.QNTRPO`."""

    theta_old: torch.Tensor
    n_fun: int
    n_fvp: int

    def loss(self, theta: torch.Tensor) -> float: ...
    def loss_and_grad(self, theta: torch.Tensor) -> tuple[float, torch.Tensor]: ...
    def kl(self, theta: torch.Tensor) -> float: ...
    def log_ratio(self, theta: torch.Tensor) -> torch.Tensor: ...
    def fisher_at(self, theta: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]: ...


@dataclass(frozen=True)
class TRPOStepOptions:
    """TRPO's step: KL bound ``max_kl`` (δ), damping λ of F + λI, ``cg_iterations`` CG iterations, and a line
    search of ``line_search_steps`` fractions shrinking by ``line_search_shrink``, accepting a fraction whose
    improvement is positive, at least ``line_search_accept`` × the linear prediction, with KL ≤
    ``kl_tolerance`` · δ. The names are those of :class:`~qntrpo.rl.config.TRPOConfig`."""

    max_kl: float = field(default=0.01, metadata={"positive": True})
    cg_damping: float = field(default=0.1, metadata={"nonneg": True})
    cg_iterations: int = field(default=10, metadata={"min": 1})
    line_search_steps: int = field(default=10, metadata={"min": 1})
    line_search_shrink: float = field(default=0.5, metadata={"open_unit": True})
    kl_tolerance: float = field(default=1.5, metadata={"positive": True})
    line_search_accept: float = field(default=0.1, metadata={"nonneg": True})

    def __post_init__(self) -> None:
        for f in fields(self):
            problem = range_problem(f.name, getattr(self, f.name), f.metadata)
            if problem is not None:
                raise ValueError(problem)


@dataclass(frozen=True)
class PolicyStep:
    """One policy step: the new parameters and what it took.

    Attributes:
        theta: the new flat parameters (θ_old if the step was rejected).
        surrogate_before, surrogate_after: the objective −f at θ_old and at ``theta``.
        kl: the actual mean KL(π_old ‖ π_θ) over the batch.
        accepted: whether the parameters moved.
        reason: empty, or why the step was rejected or shortened.
        cg_iterations: CG iterations, in all.
        details: the solver's own diagnostics (:class:`TRPODetails` or :class:`QNTRMDetails`).
    """

    theta: torch.Tensor
    surrogate_before: float
    surrogate_after: float
    kl: float
    accepted: bool
    reason: str
    cg_iterations: int
    details: TRPODetails | QNTRMDetails

    def columns(self) -> dict[str, Any]:
        """The step's ``progress.csv`` columns (see :mod:`qntrpo.rl.progress`)."""
        shared = {
            "surrogate_before": self.surrogate_before,
            "surrogate_after": self.surrogate_after,
            "kl": self.kl,
            "step_accepted": self.accepted,
            "step_reason": self.reason,
            "cg_iterations": self.cg_iterations,
        }
        return {**shared, **{f.name: getattr(self.details, f.name) for f in fields(self.details)}}


@dataclass(frozen=True)
class TRPODetails:
    """The line search: how many fractions were tried and the fraction taken (0 if none)."""

    line_search_steps: int
    step_fraction: float

    @classmethod
    def skipped(cls) -> TRPODetails:
        """The details of an iteration whose batch had nothing to step on: no line search."""
        return cls(0, 0.0)


@dataclass(frozen=True)
class QNTRMDetails:
    """QNTRM's inner loop: iterations, accepted and rejected steps (of those, rejected by a guard), BFGS pairs
    taken, inner steps along which f curved up (sᵀy > 0, the only ones an undamped BFGS can use), the dogleg
    branches (quasi-Newton, scaled gradient, dogleg), the radius after the last iteration and the solver's
    status."""

    inner_iterations: int
    inner_accepted: int
    inner_rejected: int
    inner_guarded: int
    bfgs_updates: int
    curvature_positive: int
    steps_qn: int
    steps_gd: int
    steps_dogleg: int
    final_radius: float
    solver_status: str

    @classmethod
    def skipped(cls) -> QNTRMDetails:
        """The details of an iteration whose batch had nothing to step on: no inner iteration."""
        return cls(0, 0, 0, 0, 0, 0, 0, 0, 0, math.nan, "skipped")


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def trpo_step(problem: PolicyProblem, opts: TRPOStepOptions) -> PolicyStep:
    """TRPO's policy step on ``problem`` from θ_old: the natural gradient scaled to ``opts.max_kl``, then
    the backtracking line search (the module docstring)."""
    theta0 = problem.theta_old
    f0, grad = problem.loss_and_grad(theta0)

    def rejected(reason: str, cg_iterations: int = 0, tried: int = 0) -> PolicyStep:
        return PolicyStep(theta0, -f0, -f0, 0.0, False, reason, cg_iterations, TRPODetails(tried, 0.0))

    if not (_finite(f0) and bool(torch.isfinite(grad).all())):
        return rejected("non-finite surrogate or gradient")
    fisher = problem.fisher_at(theta0)

    def metric(v: torch.Tensor) -> torch.Tensor:
        return fisher(v) + opts.cg_damping * v

    cg = conjugate_gradient(metric, -grad, max_iter=opts.cg_iterations)
    direction = cg.x
    quad = float(direction @ metric(direction))
    if not (quad > 0 and _finite(quad)):
        return rejected("non-positive or non-finite curvature", cg.iterations)
    full_step = math.sqrt(2.0 * opts.max_kl / quad) * direction
    expected = -float(grad @ full_step)  # predicted improvement of L for the full step
    fraction = 1.0
    for n in range(1, opts.line_search_steps + 1):
        theta = theta0 + fraction * full_step
        f, kl = problem.loss(theta), problem.kl(theta)
        improvement = f0 - f
        if (
            _finite(f, kl)
            and kl <= opts.kl_tolerance * opts.max_kl
            and improvement > 0
            and improvement >= opts.line_search_accept * expected * fraction
        ):
            return PolicyStep(theta, -f0, -f, kl, True, "", cg.iterations, TRPODetails(n, fraction))
        fraction *= opts.line_search_shrink
    return rejected("line search found no acceptable step", cg.iterations, opts.line_search_steps)


def qntrpo_step(
    problem: PolicyProblem,
    opts: QNTRMOptions,
    final_kl_limit: float | None = None,
    *,
    inner_kl_limit: float | None = None,
    ratio_limit: float | None = None,
    guard_stop: bool = False,
) -> PolicyStep:
    """QNTRPO's policy step: QNTRM with ``opts`` on ``problem`` from θ_old (the module docstring).

    Args:
        problem: the batch's surrogate, KL, log-ratios and Fisher products.
        opts: QNTRM's options (:meth:`qntrpo.rl.config.QNTRPOConfig.qntrm_options`).
        final_kl_limit: if set, a step whose actual KL exceeds it is scaled back until it does not.
        inner_kl_limit: if set, the inner KL guard: no trial point further than this KL from θ_old.
        ratio_limit: if set (c > 1), the ratio guard: every sample's π_θ/π_old within [1/c, c].
        guard_stop: end the inner loop at the first trial point a guard refuses, landing on the boundary.
    """
    theta0 = problem.theta_old
    landing = ""
    guard = _guard(problem, inner_kl_limit, ratio_limit)
    stop = _stop_at_guard if guard_stop else None
    result = minimize_qntrm(problem.loss_and_grad, theta0, problem.fisher_at, opts, stop, guard)
    theta, f = result.x, result.fun
    f0 = result.history[0].f if result.history else result.fun
    if guard is not None and guard.refused is not None and result.status == "callback":
        theta, f, landing = _land(problem, theta, f, guard)
    kinds = result.kind_counts()
    details = QNTRMDetails(
        inner_iterations=result.nit,
        inner_accepted=result.n_accepted,
        inner_rejected=result.nit - result.n_accepted,
        inner_guarded=sum(r.reason in (KL_GUARD, RATIO_GUARD) for r in result.history),
        bfgs_updates=result.n_bfgs_updates,
        curvature_positive=sum(r.curvature > 0 for r in result.history),
        steps_qn=kinds[QN],
        steps_gd=kinds[GD],
        steps_dogleg=kinds[DOGLEG],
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
    accepted = not torch.equal(theta, theta0)  # "whether the parameters moved": a landing alone counts
    return PolicyStep(theta, -f0, -f, kl, accepted, "; ".join(reasons), result.n_cg_iterations, details)


KL_GUARD, RATIO_GUARD = "inner KL guard", "inner ratio guard"


class _Guard:
    """QNTRM's guard for the two bounds on the distance of a trial point θ from θ_old (module docstring);
    it keeps the last point it refused."""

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
    return record.reason in (KL_GUARD, RATIO_GUARD)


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
