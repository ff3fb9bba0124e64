"""The dogleg step of QNTRM (the paper's Algorithm 1 and appendix A) in a metric given by a product.

Given the gradient g = ∇f_k, a positive definite model Hessian B = B_k and a positive definite metric
M = F_k (the damped Fisher in QNTRPO), the step approximately solves

    min_Δ  gᵀΔ + ½ ΔᵀBΔ    subject to   ΔᵀMΔ ≤ r.

Writing M = LLᵀ turns this into a standard Euclidean trust region in Δ̂ = LᵀΔ (appendix A); mapped back:

* quasi-Newton step   Δ_QN = −B⁻¹g;  returned if Δ_QNᵀ M Δ_QN ≤ r;
* scaled gradient     Δ_GD = −β M⁻¹g,  β = gᵀM⁻¹g / ((M⁻¹g)ᵀ B (M⁻¹g))   (eq. defbetak, the minimiser of
  the model along −M⁻¹g); if Δ_GDᵀ M Δ_GD ≥ r it is scaled back onto the boundary, √(r / Δ_GDᵀMΔ_GD)·Δ_GD;
* otherwise the dogleg  Δ(τ) = Δ_GD + τ(Δ_QN − Δ_GD) with the largest τ ∈ [0, 1] such that
  Δ(τ)ᵀ M Δ(τ) = r, the positive root of  aτ² + bτ + c = 0  with
  a = dᵀMd,  b = 2 Δ_GDᵀ M d,  c = Δ_GDᵀ M Δ_GD − r,  d = Δ_QN − Δ_GD.
  Because c < 0 < a the roots have opposite signs, and because Δ(1) = Δ_QN lies outside, τ < 1.

M⁻¹g is computed by conjugate gradients. If the quasi-Newton direction is unusable (not finite or not a
descent direction, e.g. an unconverged B-solve) the scaled gradient step is taken, cut to the boundary. The
dogleg is made for a positive definite B; given an indefinite one (an SR1 model) that curves down along
−M⁻¹g, the gradient step is the boundary point along it, the minimiser of that model there.

As a subproblem of the trust-region loop (:class:`qntrpo.optim.trust_region.Subproblem`),
:meth:`DoglegSubproblem.step` keeps M⁻¹g while the iterate stays (a rejected step changes neither g nor M)
and starts the next CG from it after a move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from .cg import MatVec, conjugate_gradient
from .trust_region import Model

QN, GD, DOGLEG = "QN", "GD", "DOGLEG"


@dataclass(frozen=True)
class DoglegStep:
    """A step of :class:`DoglegSubproblem` and what it took.

    Attributes:
        step: Δ.
        kind: ``"QN"`` (full quasi-Newton step), ``"GD"`` (scaled gradient step, possibly cut back to the
            boundary) or ``"DOGLEG"`` (on the segment between them).
        metric_norm_sq: ΔᵀMΔ.
        on_boundary: whether ΔᵀMΔ = r (to ``boundary_rtol``).
        predicted_change: the model's change q(Δ) − q(0) = gᵀΔ + ½ΔᵀBΔ (negative for a decrease).
        beta: the optimal gradient step size β (None if the QN step was accepted before computing it).
        tau: the dogleg parameter τ (None unless ``kind == "DOGLEG"``).
        cg_iterations: CG iterations spent on M⁻¹g.
    """

    step: torch.Tensor
    kind: str
    metric_norm_sq: float
    on_boundary: bool
    predicted_change: float
    beta: float | None
    tau: float | None
    cg_iterations: int


@dataclass
class DoglegSubproblem:
    """Algorithm 1 (Dogleg Method) of the paper.

    Args:
        cg_max_iter: CG iterations for M⁻¹g (default 10, as TRPO's natural-gradient solve).
        cg_tol: CG tolerance relative to ‖g‖ (default 1e-10).
        boundary_rtol: relative tolerance of the boundary test ΔᵀMΔ = r (default 1e-6).
    """

    cg_max_iter: int = 10
    cg_tol: float = 1e-10
    boundary_rtol: float = 1e-6
    # The loop's memory of the current iterate: where the last CG for M⁻¹g ended, and (M⁻¹g, M·M⁻¹g) while
    # g and M stay the same.
    _warm_start: torch.Tensor | None = field(default=None, init=False, repr=False, compare=False)
    _known: tuple[torch.Tensor, torch.Tensor] | None = field(default=None, init=False, repr=False, compare=False)

    def step(self, grad: torch.Tensor, model: Model, metric: MatVec, bound: float) -> DoglegStep:
        """The dogleg step at the loop's current iterate (:meth:`solve`, reusing M⁻¹g while the iterate stays)."""
        step, solved = self.solve(grad, model, metric, bound, warm_start=self._warm_start, known=self._known)
        if solved is not None:
            self._warm_start, self._known = solved[0], solved
        return step

    def moved(self) -> None:
        """The iterate moved: g and M changed, so M⁻¹g is solved afresh, from the last one."""
        self._known = None

    def solve(
        self,
        grad: torch.Tensor,
        model: Model,
        metric: MatVec,
        bound: float,
        warm_start: torch.Tensor | None = None,
        known: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> tuple[DoglegStep, tuple[torch.Tensor, torch.Tensor] | None]:
        """Return the dogleg step for ΔᵀMΔ ≤ ``bound`` and (M⁻¹g, M·M⁻¹g) if computed.

        ``warm_start`` starts CG for M⁻¹g there; ``known`` = (M⁻¹g, M·M⁻¹g) for this very g and M (after a
        rejected step neither changes) skips the solve.
        """
        cg_iterations = 0
        p_qn = -model.solve(grad)
        qn_usable = bool(torch.isfinite(p_qn).all()) and float(torch.dot(grad, p_qn)) < 0.0
        if qn_usable:
            m_qn = metric(p_qn)
            c_qn = float(torch.dot(p_qn, m_qn))
            if c_qn <= bound:
                return self._finish(p_qn, QN, c_qn, grad, model, bound, None, None, cg_iterations), None

        if known is not None:
            u, m_u = known
        else:
            cg = conjugate_gradient(metric, grad, max_iter=self.cg_max_iter, tol=self.cg_tol, x0=warm_start)
            u = cg.x
            cg_iterations += cg.iterations
            m_u = metric(u)
        g_u = float(torch.dot(grad, u))
        u_b_u = float(torch.dot(u, model.matvec(u)))
        u_m_u = float(torch.dot(u, m_u))
        if not (g_u > 0 and u_m_u > 0 and math.isfinite(g_u + u_b_u + u_m_u)):
            # The metric is not positive definite along M⁻¹g in floating point: no usable gradient step. A
            # zero step predicts no decrease, so QNTRM rejects it and shrinks the radius.
            zero = torch.zeros_like(grad)
            return DoglegStep(zero, GD, 0.0, False, 0.0, None, None, cg_iterations), None
        if not u_b_u > 0:
            # An indefinite model that curves down (or is flat) along −M⁻¹g decreases without bound along it:
            # its minimiser there is the boundary point, the Cauchy point of such a model.
            step = -math.sqrt(bound / u_m_u) * u
            return self._finish(step, GD, bound, grad, model, bound, None, None, cg_iterations), (u, m_u)
        beta = g_u / u_b_u
        p_gd = -beta * u
        c_gd = beta * beta * u_m_u

        if c_gd >= bound or not qn_usable:
            scale = math.sqrt(bound / c_gd) if c_gd >= bound else 1.0
            step = scale * p_gd
            return self._finish(step, GD, scale * scale * c_gd, grad, model, bound, beta, None, cg_iterations), (u, m_u)

        d = p_qn - p_gd
        m_d = m_qn + beta * m_u  # M d = M Δ_QN − M Δ_GD, with M Δ_GD = −β M u
        a = float(torch.dot(d, m_d))
        b = 2.0 * float(torch.dot(p_gd, m_d))
        c = c_gd - bound
        disc = math.sqrt(max(b * b - 4.0 * a * c, 0.0))
        # The positive root, in the form that avoids cancellation.
        tau = (-2.0 * c) / (b + disc) if b > 0 else (-b + disc) / (2.0 * a)
        tau = min(max(tau, 0.0), 1.0)
        step = p_gd + tau * d
        c_step = c_gd + tau * b + tau * tau * a  # = bound by construction, from the products already made
        return self._finish(step, DOGLEG, c_step, grad, model, bound, beta, tau, cg_iterations), (u, m_u)

    def _finish(
        self,
        step: torch.Tensor,
        kind: str,
        metric_norm_sq: float,
        grad: torch.Tensor,
        model: Model,
        bound: float,
        beta: float | None,
        tau: float | None,
        cg_iterations: int,
    ) -> DoglegStep:
        predicted = float(torch.dot(grad, step)) + 0.5 * float(torch.dot(step, model.matvec(step)))
        on_boundary = abs(metric_norm_sq - bound) <= self.boundary_rtol * bound
        return DoglegStep(step, kind, metric_norm_sq, on_boundary, predicted, beta, tau, cg_iterations)
