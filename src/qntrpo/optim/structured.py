"""A structured model B = λM + S and the Steihaug–Toint conjugate-gradient subproblem in the metric M.

**The model.** The quadratic model's matrix is the damped metric at the current iterate, scaled, plus a
limited-memory symmetric rank-one (SR1) correction,

    B_k = λ·M_k + S_k,     S_k = Σ_i u_i u_iᵀ / c_i.

M_k is exact (every product is one with the metric, as the subproblem computes anyway). S learns what M
misses from the pairs (s, y): SR1 asks the secant condition B_{k+1}s = y of the whole model, so with the
residual r = y − λM_k s − S_k s the correction gains u = r, c = rᵀs (Nocedal & Wright eq. (6.24)), skipped
when |rᵀs| < ``skip_tol``·‖s‖‖r‖ (their eq. (6.26)). Unlike BFGS, S may be indefinite: where f curves
down along a step, B learns it. With λ = √(gᵀM⁻¹g / 2δ), TRPO's closed form, the model's minimiser
−B⁻¹g = −M⁻¹g/λ lies on the boundary ½ΔᵀMΔ = δ: the model with S = 0 takes TRPO's natural-gradient
step (:func:`trpo_scale`).

**The subproblem.** :class:`SteihaugCG` minimises gᵀΔ + ½ΔᵀBΔ within ΔᵀMΔ ≤ r by conjugate gradients on B
from Δ = 0 (Steihaug 1983, Toint 1981; Nocedal & Wright Algorithm 7.2), the region measured in M:

* a direction d with dᵀBd ≤ 0 (negative curvature) is followed to the boundary (``"NEGATIVE"``);
* an iterate that would leave the region is cut back to the boundary along its direction (``"BOUNDARY"``,
  or ``"GRADIENT"`` when that happens on the first direction, −g);
* a residual ‖BΔ + g‖ ≤ ``tol``·‖g‖, or the iteration limit, ends inside (``"INTERIOR"``: the model's own
  step).

The products with M that the norms need are those B needs already: a model that says how to form B·v from
M·v (:class:`MetricModel`, as :class:`StructuredModel` does) costs one metric product per CG iteration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import torch

from .cg import MatVec, conjugate_gradient
from .trust_region import Model

INTERIOR, BOUNDARY, GRADIENT, NEGATIVE = "INTERIOR", "BOUNDARY", "GRADIENT", "NEGATIVE"
BOUNDARY_RTOL = 1e-6  # an iterate within this fraction of the bound counts as reaching it


def trpo_scale(grad: torch.Tensor, metric: MatVec, max_kl: float, cg_max_iter: int = 10) -> tuple[float, int]:
    """λ = √(gᵀx / 2δ) with x ≈ M⁻¹g from ``cg_max_iter`` CG iterations (TRPO's solve), and those iterations.

    Then −x/λ, TRPO's full step, lies on ½ΔᵀMΔ = δ: CG's iterates from zero satisfy xᵀMx = gᵀx. A
    non-positive or non-finite gᵀx (no usable natural gradient) gives λ = NaN."""
    cg = conjugate_gradient(metric, grad, max_iter=cg_max_iter, tol=0.0)
    g_x = float(grad @ cg.x)
    scale = math.sqrt(g_x / (2.0 * max_kl)) if g_x > 0 and math.isfinite(g_x) else math.nan
    return scale, cg.iterations


@runtime_checkable
class MetricModel(Protocol):
    """A model whose product B·v is formed from M·v, so a subproblem that needs M·v anyway pays once."""

    def matvec_given_metric(self, v: torch.Tensor, metric_v: torch.Tensor) -> torch.Tensor: ...


@dataclass
class StructuredModel:
    """B = λM + S: λ times the damped metric at the current iterate plus an SR1 correction (module docstring).

    Args:
        scale: λ > 0 (e.g. :func:`trpo_scale`).
        memory: SR1 terms kept, the oldest dropped first; ``None`` keeps all.
        skip_tol: skip a pair whose |rᵀs| < skip_tol·‖s‖‖r‖ (1e-8).
        cg_max_iter, cg_tol: CG for B⁻¹v (B may be indefinite: :meth:`solve` is then only CG's answer).
    """

    scale: float
    memory: int | None = None
    skip_tol: float = 1e-8
    cg_max_iter: int = 50
    cg_tol: float = 1e-10
    u: list[torch.Tensor] = field(default_factory=list)
    c: list[float] = field(default_factory=list)
    cg_iterations: int = 0
    negative_terms: int = 0  # SR1 terms with c < 0: directions along which f curved below λM
    _metric: MatVec | None = field(default=None, repr=False)

    def start(self, metric: MatVec) -> None:
        self._metric = metric

    def moved(self, metric: MatVec) -> None:
        """The metric of the new iterate; S is kept."""
        self._metric = metric

    @property
    def num_pairs(self) -> int:
        return len(self.u)

    def correction(self, v: torch.Tensor) -> torch.Tensor:
        """S·v."""
        out = torch.zeros_like(v)
        for u, c in zip(self.u, self.c):
            out = out + (float(u @ v) / c) * u
        return out

    def matvec_given_metric(self, v: torch.Tensor, metric_v: torch.Tensor) -> torch.Tensor:
        return self.scale * metric_v + self.correction(v)

    def matvec(self, v: torch.Tensor) -> torch.Tensor:
        if self._metric is None:
            raise RuntimeError("StructuredModel has no metric yet: start() it with the metric")
        return self.matvec_given_metric(v, self._metric(v))

    def solve(self, v: torch.Tensor) -> torch.Tensor:
        """B⁻¹v by conjugate gradients (exact for a positive definite B, CG's answer otherwise)."""
        result = conjugate_gradient(self.matvec, v, max_iter=self.cg_max_iter, tol=self.cg_tol)
        self.cg_iterations += result.iterations
        return result.x

    def update(self, s: torch.Tensor, y: torch.Tensor) -> bool:
        """The SR1 update of S with the pair (s, y), unless it is skipped (module docstring)."""
        r = y - self.matvec(s)
        c = float(r @ s)
        if not (math.isfinite(c) and abs(c) >= self.skip_tol * float(s.norm() * r.norm())) or c == 0.0:
            return False
        self.u.append(r.clone())
        self.c.append(c)
        self.negative_terms += c < 0
        if self.memory is not None and len(self.u) > self.memory:
            del self.u[0], self.c[0]
        return True


@dataclass(frozen=True)
class SteihaugStep:
    """A step of :class:`SteihaugCG`: Δ, how CG ended (``kind``), ΔᵀMΔ, whether on the boundary, the model's
    change q(Δ) − q(0) = gᵀΔ + ½ΔᵀBΔ and the CG iterations."""

    step: torch.Tensor
    kind: str
    metric_norm_sq: float
    on_boundary: bool
    predicted_change: float
    cg_iterations: int


@dataclass
class SteihaugCG:
    """Steihaug–Toint CG within ΔᵀMΔ ≤ r (module docstring).

    Args:
        max_iter: CG iterations (10, as TRPO's natural-gradient solve).
        tol: stop inside once ‖BΔ + g‖ ≤ tol·‖g‖ (1e-10: the iteration limit decides, as in TRPO).
    """

    max_iter: int = 10
    tol: float = 1e-10

    def moved(self) -> None:
        """Nothing is kept between iterates."""

    def step(self, grad: torch.Tensor, model: Model, metric: MatVec, bound: float) -> SteihaugStep:
        joint = isinstance(model, MetricModel)
        p = torch.zeros_like(grad)
        b_p = torch.zeros_like(grad)
        p_m_p = 0.0
        r = grad.clone()  # B p + g
        d = -r
        r_r = float(r @ r)
        g_norm = math.sqrt(r_r)
        iterations = 0
        for j in range(self.max_iter):
            iterations = j + 1
            m_d = metric(d)
            b_d = model.matvec_given_metric(d, m_d) if joint else model.matvec(d)  # type: ignore[attr-defined]
            d_b_d, d_m_d, p_m_d = float(d @ b_d), float(d @ m_d), float(p @ m_d)
            if not math.isfinite(d_b_d + d_m_d + p_m_d) or not d_m_d > 0.0:
                break  # the metric is not positive along d in floating point: keep what was found
            alpha = r_r / d_b_d if d_b_d > 0.0 else math.inf
            next_norm = p_m_p + 2.0 * alpha * p_m_d + alpha * alpha * d_m_d if alpha < math.inf else math.inf
            if d_b_d <= 0.0 or next_norm >= (1.0 - BOUNDARY_RTOL) * bound:
                tau = _to_boundary(p_m_p, p_m_d, d_m_d, bound)
                kind = NEGATIVE if d_b_d <= 0.0 else GRADIENT if j == 0 else BOUNDARY
                return self._finish(grad, p + tau * d, b_p + tau * b_d, bound, kind, j + 1, exact_norm=True)
            p = p + alpha * d
            b_p = b_p + alpha * b_d
            p_m_p = next_norm
            r = r + alpha * b_d
            r_r_next = float(r @ r)
            if math.sqrt(r_r_next) <= self.tol * g_norm:
                return self._finish(grad, p, b_p, bound, INTERIOR, j + 1, p_m_p)
            d = -r + (r_r_next / r_r) * d
            r_r = r_r_next
        return self._finish(grad, p, b_p, bound, INTERIOR, iterations, p_m_p)

    def _finish(
        self,
        grad: torch.Tensor,
        p: torch.Tensor,
        b_p: torch.Tensor,
        bound: float,
        kind: str,
        iterations: int,
        metric_norm_sq: float = 0.0,
        exact_norm: bool = False,
    ) -> SteihaugStep:
        norm = bound if exact_norm else metric_norm_sq
        predicted = float(grad @ p) + 0.5 * float(p @ b_p)
        return SteihaugStep(p, kind, norm, exact_norm, predicted, iterations)


def _to_boundary(p_m_p: float, p_m_d: float, d_m_d: float, bound: float) -> float:
    """τ ≥ 0 with (p + τd)ᵀM(p + τd) = bound, for p inside: the positive root of aτ² + bτ + c = 0 with
    a = dᵀMd, b = 2pᵀMd, c = pᵀMp − bound ≤ 0 (in the form that avoids cancellation)."""
    a, b, c = d_m_d, 2.0 * p_m_d, min(p_m_p - bound, 0.0)
    disc = math.sqrt(max(b * b - 4.0 * a * c, 0.0))
    return (-2.0 * c) / (b + disc) if b > 0 else (-b + disc) / (2.0 * a)
