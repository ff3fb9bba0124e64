"""One trust-region loop in a metric, with the quadratic model and the subproblem as objects.

The loop minimises a smooth f over flat vectors x. At the iterate x_k a :class:`Model` gives the quadratic

    q_k(Δ) = f_k + ∇f_kᵀΔ + ½ΔᵀB_kΔ,

a :class:`Subproblem` finds a step Δ_k that (approximately) minimises it within the trust region
√(ΔᵀM_kΔ) ≤ δ_k, where M_k = F(x_k) + λI is a damped positive definite metric evaluated at the current
accepted iterate, and the loop compares the actual with the predicted change,

    ν_k = (f(x_k + Δ_k) − f(x_k)) / (q_k(Δ_k) − q_k(0)).

* ν_k ≥ ν_ (``accept_ratio``): the step is accepted, x_{k+1} = x_k + Δ_k; if also ν_k ≥ ν̄ (``expand_ratio``)
  and the step lies on the boundary, δ_{k+1} = min(δ̄, ω̄·δ_k).
* ν_k < ν_: the step is rejected, x_{k+1} = x_k, δ_{k+1} = ω_·δ_k. A rejected step is never applied.
* With s_k = Δ_k and y_k = ∇f(x_k + Δ_k) − ∇f(x_k) — the trial gradient always from a fresh evaluation at
  the trial point — the model is offered the pair (accepted or not), and decides whether it takes it.

The loop runs while ‖∇f_k‖ > ε and k < K and returns the last accepted iterate. A trial point where f or
∇f is not finite counts as a rejection (ν = −∞) and is logged.

The radius δ bounds the step's norm in the metric, √(ΔᵀMΔ) ≤ δ (the authors' released code);
:meth:`TrustRegionOptions.bound` turns δ into the bound r = δ² on ΔᵀMΔ that the subproblem receives.

``guard(x_trial)``, if given, is asked about every trial point the ratio test would accept; a non-empty
answer (the reason) rejects it as a failed ratio test does (ν = −∞, δ shrinks, the model is still offered
the pair). It keeps a constraint that the model does not know by rejection, e.g. a bound on the distance of
every iterate from x₀ rather than of each step from the last iterate.

``callback(x, record)``, if given, is called after every iteration with the current (last accepted)
iterate and the iteration's record; returning True stops the loop with status ``"callback"``.

A new model (SR1, a structured λF + S) or subproblem (Steihaug–Toint CG) is one class satisfying
:class:`Model` or :class:`Subproblem`; the BFGS model (:class:`qntrpo.optim.CompactBFGS`) and the dogleg
(:class:`qntrpo.optim.DoglegSubproblem`) are the ones QNTRM (:func:`qntrpo.optim.minimize_qntrm`) uses.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Protocol

import torch

from ..validation import range_problem
from .cg import MatVec

FunAndGrad = Callable[[torch.Tensor], tuple[float, torch.Tensor]]
MetricAt = Callable[[torch.Tensor], MatVec]


class OptionError(ValueError):
    """An option breaks its rule; ``field`` names it, the message says how."""

    def __init__(self, field: str, message: str):
        super().__init__(message)
        self.field = field


class Model(Protocol):
    """The quadratic model's matrix B_k, kept across the iterations of one minimisation.

    ``start`` is called once with the damped metric at x₀ before the first step, ``moved`` with the metric
    at each newly accepted iterate, and ``update`` with every trial's pair (s, y), returning whether the
    model took it. ``cg_iterations`` counts the conjugate-gradient iterations of its own solves.
    """

    cg_iterations: int

    def start(self, metric: MatVec) -> None: ...

    def moved(self, metric: MatVec) -> None: ...

    def matvec(self, v: torch.Tensor) -> torch.Tensor: ...

    def solve(self, v: torch.Tensor) -> torch.Tensor: ...

    def update(self, s: torch.Tensor, y: torch.Tensor) -> bool: ...


class Step(Protocol):
    """A subproblem's answer: the step Δ, its branch (``kind``), ΔᵀMΔ, whether it lies on the boundary, the
    model's change q(Δ) − q(0) and the CG iterations it took."""

    @property
    def step(self) -> torch.Tensor: ...

    @property
    def kind(self) -> str: ...

    @property
    def metric_norm_sq(self) -> float: ...

    @property
    def on_boundary(self) -> bool: ...

    @property
    def predicted_change(self) -> float: ...

    @property
    def cg_iterations(self) -> int: ...


class Subproblem(Protocol):
    """min_Δ gᵀΔ + ½ΔᵀBΔ subject to ΔᵀMΔ ≤ bound, for one minimisation: ``step`` solves it at the current
    iterate (it may reuse what depends on g and M alone while the iterate stays), and ``moved`` says that
    the iterate, and so g and M, changed."""

    def step(self, grad: torch.Tensor, model: Model, metric: MatVec, bound: float) -> Step: ...

    def moved(self) -> None: ...


@dataclass(frozen=True)
class TrustRegionOptions:
    """Parameters of the trust-region loop; the values of the paper's section 5 are the defaults.

    Attributes:
        max_iter: K, the limit on inner iterations (10).
        accept_ratio: ν_, accept a step if ν ≥ ν_ (0.1).
        expand_ratio: ν̄, enlarge δ if ν ≥ ν̄ and the step is on the boundary (0.75).
        shrink_factor: ω_ ∈ (0, 1), δ ← ω_·δ on rejection (0.3).
        expand_factor: ω̄ > 1, δ ← min(δ̄, ω̄·δ) on expansion (2.0).
        max_radius: δ̄ (0.1).
        initial_radius: δ₀ ∈ (0, δ̄] (0.01).
        gtol: ε, stop when ‖∇f‖ ≤ ε (1e-8).
        damping: λ ≥ 0 added to the metric, M = F + λI (0.1).
    """

    max_iter: int = field(default=10, metadata={"min": 1})
    accept_ratio: float = field(default=0.1, metadata={"open_unit": True})
    expand_ratio: float = field(default=0.75, metadata={"open_unit": True})
    shrink_factor: float = field(default=0.3, metadata={"open_unit": True})
    expand_factor: float = field(default=2.0, metadata={"above": 1})
    max_radius: float = field(default=0.1, metadata={"positive": True})
    initial_radius: float = field(default=0.01, metadata={"positive": True})
    gtol: float = field(default=1e-8, metadata={"nonneg": True})
    damping: float = field(default=0.1, metadata={"nonneg": True})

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
        return out

    def bound(self, radius: float) -> float:
        """The bound r = δ² on ΔᵀMΔ that the radius δ stands for (√(ΔᵀMΔ) ≤ δ)."""
        return radius * radius


@dataclass(frozen=True)
class IterationRecord:
    """One inner iteration.

    ``f`` and ``grad_norm`` are at x_k (before the step); ``radius`` is δ_k (the radius used);
    ``nu`` the ratio ν_k; ``kind`` the subproblem's branch; ``curvature`` s_kᵀy_k (NaN where the trial
    gradient is not finite; negative where f curves down along the step); ``bfgs_updated`` whether the model
    took (s_k, y_k); ``reason`` is empty or says why a step was rejected without a ratio (non-finite trial
    values, the guard).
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
class TrustRegionResult:
    """Outcome of :func:`minimize_trust_region`.

    Attributes:
        x: the last accepted iterate (x₀ if no step was accepted).
        fun, grad: f and ∇f at ``x``.
        nit: inner iterations performed.
        status: ``"max_iter"``, ``"gtol"``, ``"callback"`` (the callback stopped it) or ``"nonfinite_start"``
            (f or ∇f at x₀ not finite; x = x₀).
        radius: the radius δ after the last iteration.
        history: one :class:`IterationRecord` per iteration.
        n_fun: evaluations of f and ∇f (including the one at x₀).
        n_metric_products: products with M (including the model's products with it).
        n_cg_iterations: CG iterations (the subproblem's and the model's).
        model: the final model (a BFGS model's secant pairs are inspectable).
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
    model: Model | None = None

    @property
    def n_accepted(self) -> int:
        return sum(r.accepted for r in self.history)

    @property
    def n_bfgs_updates(self) -> int:
        return sum(r.bfgs_updated for r in self.history)

    def kind_counts(self) -> dict[str, int]:
        """Iterations per subproblem branch."""
        return dict(Counter(r.kind for r in self.history))


class _CountingMetric:
    """M = F + λI with a product counter shared by everything that uses F."""

    def __init__(self, product: MatVec, damping: float, counter: list[int]):
        self.product, self.damping, self.counter = product, damping, counter

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        self.counter[0] += 1
        return self.product(v) + self.damping * v


def minimize_trust_region(
    fun_and_grad: FunAndGrad,
    x0: torch.Tensor,
    metric_at: MetricAt,
    model: Model,
    subproblem: Subproblem,
    options: TrustRegionOptions,
    callback: Callable[[torch.Tensor, IterationRecord], bool] | None = None,
    guard: Callable[[torch.Tensor], str] | None = None,
) -> TrustRegionResult:
    """Minimise f from ``x0`` with the trust-region loop of the module docstring.

    Args:
        fun_and_grad: x ↦ (f(x), ∇f(x)), evaluated afresh at each x it is given.
        x0: the starting point (1-D tensor; float64 recommended). It is not modified.
        metric_at: x ↦ (v ↦ F(x)·v), the undamped metric at x; damping is added here.
        model: the quadratic model, fresh (:class:`Model`); it is started with the metric at x₀.
        subproblem: the step within the region (:class:`Subproblem`), fresh for this minimisation.
        options: the loop's parameters (:class:`TrustRegionOptions`).
        callback: ``(x, record) ↦ stop``, called after every iteration with the current iterate.
        guard: ``x_trial ↦ reason``, a non-empty reason rejecting a trial point the ratio test accepts.
    """
    opts = options
    products = [0]
    x = x0.detach().clone()
    f, g = fun_and_grad(x)
    n_fun = 1
    metric = _CountingMetric(metric_at(x), opts.damping, products)
    model.start(metric)

    result = TrustRegionResult(x=x, fun=f, grad=g, nit=0, status="max_iter", radius=opts.initial_radius)
    if not (math.isfinite(f) and bool(torch.isfinite(g).all())):
        result.status = "nonfinite_start"
        result.n_fun = n_fun
        return result

    radius = opts.initial_radius
    cg_iterations = 0
    for k in range(opts.max_iter):
        grad_norm = float(torch.linalg.vector_norm(g))
        if grad_norm <= opts.gtol:
            result.status = "gtol"
            break
        step = subproblem.step(g, model, metric, opts.bound(radius))
        cg_iterations += step.cg_iterations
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
            updated = model.update(step.step, g_trial - g)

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
            model.moved(metric)
            subproblem.moved()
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
