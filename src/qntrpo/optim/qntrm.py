"""The Quasi-Newton Trust Region Method (QNTRM), the paper's Algorithm 2.

QNTRM minimises a smooth f over flat vectors x. At the iterate x_k it builds the quadratic model
q_k(Δ) = f_k + ∇f_kᵀΔ + ½ΔᵀB_kΔ with a BFGS matrix B_k (:mod:`qntrpo.optim.bfgs`), takes the dogleg step
Δ_k within the trust region ΔᵀF_kΔ ≤ r(δ_k) (:mod:`qntrpo.optim.dogleg`), where F_k = F(x_k) + λI is a
damped positive definite metric evaluated at the current accepted iterate, and compares the actual with
the predicted change,

    ν_k = (f(x_k + Δ_k) − f(x_k)) / (q_k(Δ_k) − q_k(0)).

* ν_k ≥ ν_ (``accept_ratio``): the step is accepted, x_{k+1} = x_k + Δ_k; if also ν_k ≥ ν̄ (``expand_ratio``)
  and the step lies on the boundary, δ_{k+1} = min(δ̄, ω̄·δ_k).
* ν_k < ν_: the step is rejected, x_{k+1} = x_k, δ_{k+1} = ω_·δ_k. A rejected step is never applied.
* With s_k = Δ_k and y_k = ∇f(x_k + Δ_k) − ∇f(x_k) — the trial gradient always from a fresh evaluation at
  the trial point — B is updated when s_kᵀy_k ≥ κ (accepted or not, as in the paper), else kept.

The loop runs while ‖∇f_k‖ > ε and k < K and returns the last accepted iterate. A trial point where f or
∇f is not finite counts as a rejection (ν = −∞) and is logged.

Choices the paper leaves open (``docs/design.md`` gives the reasons for the defaults):

* ``constraint`` — what the radius δ bounds: ``"norm"`` √(ΔᵀFΔ) ≤ δ (the authors' released code; the
  default), ``"quadratic"`` ΔᵀFΔ ≤ δ (the appendix read literally) or ``"kl"`` ½ΔᵀFΔ ≤ δ (δ is then the
  second-order KL of each inner step, TRPO's unit).
* ``initial_hessian`` — B₀: ``"metric"`` (F at x₀, damped; then β = 1, Δ_QN = Δ_GD and the first step is
  TRPO's natural-gradient step; the default here) or a positive float σ for B₀ = σI (the authors' code,
  σ = 1, and the default of :class:`qntrpo.QNTRPO`, where it is much cheaper).
* ``initial_radius`` δ₀ (default 0.01, the authors' code).
* ``curvature_test`` and ``scale_initial`` — when a pair enters B and at what scale B₀ is
  (:mod:`qntrpo.optim.bfgs`): the paper's sᵀy ≥ κ with B₀ as given by default.

``guard(x_trial)``, if given, is asked about every trial point the ratio test would accept; a non-empty
answer (the reason) rejects it as a failed ratio test does (ν = −∞, δ shrinks, B still takes the pair).
It keeps a constraint that the model does not know by rejection, e.g. a bound on the distance of every
iterate from x₀ rather than of each step from the last iterate.

``callback(x, record)``, if given, is called after every iteration with the current (last accepted)
iterate and the iteration's record; returning True stops the loop with status ``"callback"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Literal

import torch

from ..validation import range_problem
from .bfgs import CURVATURE_TESTS, CompactBFGS, OperatorHessian, ScaledIdentity
from .dogleg import DOGLEG, GD, QN, DoglegSubproblem, MatVec

FunAndGrad = Callable[[torch.Tensor], tuple[float, torch.Tensor]]
MetricAt = Callable[[torch.Tensor], MatVec]
Constraint = Literal["quadratic", "kl", "norm"]
CONSTRAINTS: tuple[str, ...] = ("quadratic", "kl", "norm")


class OptionError(ValueError):
    """An option of :class:`QNTRMOptions` breaks its rule; ``field`` names it, the message says how."""

    def __init__(self, field: str, message: str):
        super().__init__(message)
        self.field = field


@dataclass(frozen=True)
class QNTRMOptions:
    """Parameters of QNTRM; the paper's values are the defaults (its section 5).

    Attributes:
        max_iter: K, the limit on inner iterations (10).
        accept_ratio: ν_, accept a step if ν ≥ ν_ (0.1).
        expand_ratio: ν̄, enlarge δ if ν ≥ ν̄ and the step is on the boundary (0.75).
        shrink_factor: ω_ ∈ (0, 1), δ ← ω_·δ on rejection (0.3).
        expand_factor: ω̄ > 1, δ ← min(δ̄, ω̄·δ) on expansion (2.0).
        min_curvature: κ of the curvature test (1e-3).
        curvature_test: ``"absolute"`` sᵀy ≥ κ (the paper), ``"cosine"`` sᵀy ≥ κ‖s‖‖y‖, ``"model"``
            sᵀy ≥ κ·sᵀBs, or ``"powell"``: every pair, Powell-damped (:mod:`qntrpo.optim.bfgs`).
        scale_initial: rescale B₀ with the first pair that enters B (σ = yᵀy/sᵀy for σI; for the metric,
            σ·B₀ with σ = sᵀy/sᵀB₀s). False (the paper): B₀ as given.
        max_radius: δ̄ (0.1).
        initial_radius: δ₀ ∈ (0, δ̄] (0.01).
        gtol: ε, stop when ‖∇f‖ ≤ ε (1e-8).
        constraint: ``"norm"`` (√ΔᵀFΔ ≤ δ), ``"quadratic"`` (ΔᵀFΔ ≤ δ) or ``"kl"`` (½ΔᵀFΔ ≤ δ).
        initial_hessian: ``"metric"`` for B₀ = F(x₀) + λI, or σ > 0 for B₀ = σI.
        damping: λ ≥ 0 added to the metric, F + λI (0.1).
        cg_max_iter, cg_tol: CG for F⁻¹g (10, 1e-10).
        bfgs_cg_max_iter: CG iterations for B⁻¹g when B₀ is the metric (50).
        memory: BFGS pairs kept; ``None`` keeps all K (exact BFGS).
    """

    max_iter: int = field(default=10, metadata={"min": 1})
    accept_ratio: float = field(default=0.1, metadata={"open_unit": True})
    expand_ratio: float = field(default=0.75, metadata={"open_unit": True})
    shrink_factor: float = field(default=0.3, metadata={"open_unit": True})
    expand_factor: float = field(default=2.0, metadata={"above": 1})
    min_curvature: float = field(default=1e-3, metadata={"positive": True})
    curvature_test: str = "absolute"
    scale_initial: bool = False
    max_radius: float = field(default=0.1, metadata={"positive": True})
    initial_radius: float = field(default=0.01, metadata={"positive": True})
    gtol: float = field(default=1e-8, metadata={"nonneg": True})
    constraint: Constraint = "norm"
    initial_hessian: Literal["metric"] | float = "metric"
    damping: float = field(default=0.1, metadata={"nonneg": True})
    cg_max_iter: int = field(default=10, metadata={"min": 1})
    cg_tol: float = field(default=1e-10, metadata={"nonneg": True})
    bfgs_cg_max_iter: int = field(default=50, metadata={"min": 1})
    memory: int | None = None

    def __post_init__(self) -> None:
        for name, problem in self.problems():
            raise OptionError(name, problem)

    def problems(self) -> list[tuple[str, str]]:
        """Every violated rule, as (field, message naming the field and the value given)."""
        out = [
            (f.name, problem)
            for f in fields(self)
            if (problem := range_problem(f.name, getattr(self, f.name), f.metadata)) is not None
        ]
        bad = {name for name, _ in out}
        if not bad & {"accept_ratio", "expand_ratio"} and not self.accept_ratio < self.expand_ratio:
            out.append(
                (
                    "accept_ratio",
                    f"need accept_ratio < expand_ratio, got accept_ratio={self.accept_ratio} "
                    f"and expand_ratio={self.expand_ratio}: e.g. accept_ratio=0.1 expand_ratio=0.75",
                )
            )
        if not bad & {"initial_radius", "max_radius"} and self.initial_radius > self.max_radius:
            out.append(
                (
                    "initial_radius",
                    f"initial_radius must be ≤ max_radius ({self.max_radius}), got {self.initial_radius}: "
                    "lower initial_radius or raise max_radius",
                )
            )
        if self.curvature_test not in CURVATURE_TESTS:
            out.append(
                (
                    "curvature_test",
                    f"curvature_test must be one of {', '.join(CURVATURE_TESTS)}, got {self.curvature_test!r}",
                )
            )
        if not isinstance(self.scale_initial, bool):
            out.append(("scale_initial", f"scale_initial must be True or False, got {self.scale_initial!r}"))
        if self.constraint not in CONSTRAINTS:
            out.append(("constraint", f"constraint must be one of {', '.join(CONSTRAINTS)}, got {self.constraint!r}"))
        if self.initial_hessian != "metric":
            sigma = self.initial_hessian
            if (
                isinstance(sigma, bool)
                or not isinstance(sigma, (int, float))
                or not (math.isfinite(sigma) and sigma > 0)
            ):
                out.append(("initial_hessian", f"initial_hessian must be 'metric' or a positive number, got {sigma!r}"))
        if not (
            self.memory is None
            or (isinstance(self.memory, int) and not isinstance(self.memory, bool) and self.memory >= 1)
        ):
            out.append(("memory", f"memory must be None or an integer ≥ 1, got {self.memory!r}"))
        return out

    def bound(self, radius: float) -> float:
        """The bound r on ΔᵀFΔ that the radius δ stands for in the chosen ``constraint``."""
        return {"quadratic": radius, "kl": 2.0 * radius, "norm": radius * radius}[self.constraint]


@dataclass(frozen=True)
class IterationRecord:
    """One inner iteration of QNTRM.

    ``f`` and ``grad_norm`` are at x_k (before the step); ``radius`` is δ_k (the radius used);
    ``nu`` the ratio ν_k; ``kind`` the dogleg branch; ``curvature`` s_kᵀy_k (NaN where the trial gradient is
    not finite; negative where f curves down along the step); ``bfgs_updated`` whether (s_k, y_k) entered B;
    ``reason`` is empty or says why a step was rejected without a ratio (non-finite trial values, the guard).
    """

    k: int
    f: float
    grad_norm: float
    radius: float
    nu: float
    kind: str
    accepted: bool
    bfgs_updated: bool
    step_metric_norm_sq: float
    on_boundary: bool
    predicted_change: float
    actual_change: float
    reason: str = ""
    curvature: float = math.nan


@dataclass
class QNTRMResult:
    """Outcome of :func:`minimize_qntrm`.

    Attributes:
        x: the last accepted iterate (x₀ if no step was accepted).
        fun, grad: f and ∇f at ``x``.
        nit: inner iterations performed.
        status: ``"max_iter"``, ``"gtol"``, ``"callback"`` (the callback stopped it) or ``"nonfinite_start"``
            (f or ∇f at x₀ not finite; x = x₀).
        radius: the radius δ after the last iteration.
        history: one :class:`IterationRecord` per iteration.
        n_fun: evaluations of f and ∇f (including the one at x₀).
        n_metric_products: products with F (including B₀ products when B₀ is the metric).
        n_cg_iterations: CG iterations (F-solves and, for a metric B₀, B-solves).
        model: the final BFGS model (its secant pairs are inspectable).
    """

    x: torch.Tensor
    fun: float
    grad: torch.Tensor
    nit: int
    status: str
    radius: float
    history: list[IterationRecord] = field(default_factory=list)
    n_fun: int = 0
    n_metric_products: int = 0
    n_cg_iterations: int = 0
    model: CompactBFGS | None = None

    @property
    def n_accepted(self) -> int:
        return sum(r.accepted for r in self.history)

    @property
    def n_bfgs_updates(self) -> int:
        return sum(r.bfgs_updated for r in self.history)

    def kind_counts(self) -> dict[str, int]:
        counts = {QN: 0, GD: 0, DOGLEG: 0}
        for r in self.history:
            counts[r.kind] = counts.get(r.kind, 0) + 1
        return counts


class _CountingMetric:
    """M = F + λI with a product counter shared by everything that uses F."""

    def __init__(self, product: MatVec, damping: float, counter: list[int]):
        self.product, self.damping, self.counter = product, damping, counter

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        self.counter[0] += 1
        return self.product(v) + self.damping * v


def minimize_qntrm(
    fun_and_grad: FunAndGrad,
    x0: torch.Tensor,
    metric_at: MetricAt,
    options: QNTRMOptions | None = None,
    callback: Callable[[torch.Tensor, IterationRecord], bool] | None = None,
    guard: Callable[[torch.Tensor], str] | None = None,
) -> QNTRMResult:
    """Minimise f from ``x0`` with QNTRM.

    Args:
        fun_and_grad: x ↦ (f(x), ∇f(x)), evaluated afresh at each x it is given.
        x0: the starting point (1-D tensor; float64 recommended). It is not modified.
        metric_at: x ↦ (v ↦ F(x)·v), the undamped metric at x; damping is added here.
        options: :class:`QNTRMOptions`; the paper's values by default.
        callback: ``(x, record) ↦ stop``, called after every iteration with the current iterate.
        guard: ``x_trial ↦ reason``, a non-empty reason rejecting a trial point the ratio test accepts.
    """
    opts = options or QNTRMOptions()
    products = [0]
    dogleg = DoglegSubproblem(cg_max_iter=opts.cg_max_iter, cg_tol=opts.cg_tol)

    x = x0.detach().clone()
    f, g = fun_and_grad(x)
    n_fun = 1
    metric = _CountingMetric(metric_at(x), opts.damping, products)
    if opts.initial_hessian == "metric":
        initial: OperatorHessian | ScaledIdentity = OperatorHessian(metric)
    else:
        initial = ScaledIdentity(float(opts.initial_hessian))
    model = CompactBFGS(
        initial,
        max_pairs=opts.memory,
        curvature_test=opts.curvature_test,
        scale_initial=opts.scale_initial,
        cg_max_iter=opts.bfgs_cg_max_iter,
        cg_tol=opts.cg_tol,
    )

    result = QNTRMResult(x=x, fun=f, grad=g, nit=0, status="max_iter", radius=opts.initial_radius)
    if not (math.isfinite(f) and bool(torch.isfinite(g).all())):
        result.status = "nonfinite_start"
        result.n_fun = n_fun
        return result

    radius = opts.initial_radius
    warm_start = None
    known = None  # (M⁻¹g, M·M⁻¹g) while g and M stay the same (after a rejection)
    cg_iterations = 0
    for k in range(opts.max_iter):
        grad_norm = float(torch.linalg.vector_norm(g))
        if grad_norm <= opts.gtol:
            result.status = "gtol"
            break
        step, solved = dogleg.solve(g, model, metric, opts.bound(radius), warm_start=warm_start, known=known)
        cg_iterations += step.cg_iterations
        if solved is not None:
            warm_start, known = solved[0], solved
        x_trial = x + step.step
        f_trial, g_trial = fun_and_grad(x_trial)
        n_fun += 1

        reason = ""
        actual = f_trial - f
        if not (math.isfinite(f_trial) and bool(torch.isfinite(g_trial).all())):
            nu, reason = -math.inf, "non-finite f or gradient at the trial point"
        elif not step.predicted_change < 0.0:
            nu, reason = -math.inf, "model predicts no decrease"
        else:
            nu = actual / step.predicted_change
        if guard is not None and nu >= opts.accept_ratio:
            reason = guard(x_trial)
            if reason:
                nu = -math.inf

        accepted = nu >= opts.accept_ratio
        radius_used = radius
        if accepted:
            if nu >= opts.expand_ratio and step.on_boundary:
                radius = min(opts.max_radius, opts.expand_factor * radius)
        else:
            radius = opts.shrink_factor * radius

        updated, curvature = False, math.nan
        if bool(torch.isfinite(g_trial).all()):
            curvature = float(torch.dot(step.step, g_trial - g))
            updated = model.update(step.step, g_trial - g, opts.min_curvature)

        result.history.append(
            IterationRecord(
                k=k,
                f=f,
                grad_norm=grad_norm,
                radius=radius_used,
                nu=nu,
                kind=step.kind,
                accepted=accepted,
                bfgs_updated=updated,
                step_metric_norm_sq=step.metric_norm_sq,
                on_boundary=step.on_boundary,
                predicted_change=step.predicted_change,
                actual_change=actual,
                reason=reason,
                curvature=curvature,
            )
        )
        if accepted:
            x, f, g = x_trial, f_trial, g_trial
            metric = _CountingMetric(metric_at(x), opts.damping, products)
            known = None
        result.nit = k + 1
        if callback is not None and callback(x, result.history[-1]):
            result.status = "callback"
            break

    result.x, result.fun, result.grad, result.radius = x, f, g, radius
    result.n_fun = n_fun
    result.model = model
    result.n_metric_products = products[0]
    result.n_cg_iterations = cg_iterations + model.cg_iterations
    return result
