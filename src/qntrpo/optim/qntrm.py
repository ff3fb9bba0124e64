"""The Quasi-Newton Trust Region Method (QNTRM), the paper's Algorithm 2.

QNTRM is the trust-region loop of :mod:`qntrpo.optim.trust_region` with a BFGS model B_k
(:class:`~qntrpo.optim.bfgs.CompactBFGS`) and the dogleg subproblem (:class:`~qntrpo.optim.dogleg.DoglegSubproblem`):
it minimises a smooth f over flat vectors x, at the iterate x_k taking the dogleg step Δ_k of the model
q_k(Δ) = f_k + ∇f_kᵀΔ + ½ΔᵀB_kΔ within the trust region √(ΔᵀF_kΔ) ≤ δ_k, F_k = F(x_k) + λI the damped
metric at the current accepted iterate. Accepted or not, the pair s_k = Δ_k, y_k = ∇f(x_k + Δ_k) − ∇f(x_k)
updates B when s_kᵀy_k ≥ κ (as in the paper), else B is kept.

Choices the paper leaves open (``docs/design.md`` gives the reasons for the defaults):

* what the radius δ bounds: the norm √(ΔᵀFΔ) ≤ δ, as in the authors' released code (the appendix's
  ΔᵀFΔ ≤ δ read literally allows ten times the KL per inner step at the paper's δ̄).
* ``initial_hessian`` — B₀: ``"metric"`` (F at x₀, damped; then β = 1, Δ_QN = Δ_GD and the first step is
  TRPO's natural-gradient step; the default here) or a positive float σ for B₀ = σI (the authors' code,
  σ = 1, and the one :class:`qntrpo.QNTRPO` uses, where it is much cheaper).
* ``initial_radius`` δ₀ (default 0.01, the authors' code).
* ``curvature_test`` and ``scale_initial`` — when a pair enters B and at what scale B₀ is
  (:mod:`qntrpo.optim.bfgs`): the paper's sᵀy ≥ κ with B₀ as given by default.

``guard`` and ``callback`` are the loop's (:func:`~qntrpo.optim.trust_region.minimize_trust_region`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import torch

from .bfgs import CURVATURE_TESTS, CompactBFGS, ScaledIdentity
from .dogleg import DoglegSubproblem
from .trust_region import (
    FunAndGrad,
    IterationRecord,
    MetricAt,
    TrustRegionOptions,
    TrustRegionResult,
    minimize_trust_region,
)


@dataclass(frozen=True)
class QNTRMOptions(TrustRegionOptions):
    """Parameters of QNTRM: the loop's (:class:`~qntrpo.optim.trust_region.TrustRegionOptions`), the BFGS
    model's and the dogleg's; the paper's values are the defaults (its section 5).

    Attributes:
        min_curvature: κ of the curvature test (1e-3).
        curvature_test: ``"absolute"`` sᵀy ≥ κ (the paper) or ``"powell"``: every pair, Powell-damped
            (:mod:`qntrpo.optim.bfgs`).
        scale_initial: rescale B₀ with the first pair that enters B (σ = yᵀy/sᵀy for σI; for the metric,
            σ·B₀ with σ = sᵀy/sᵀB₀s). False (the paper): B₀ as given.
        initial_hessian: ``"metric"`` for B₀ = F(x₀) + λI, or σ > 0 for B₀ = σI.
        cg_max_iter, cg_tol: CG for F⁻¹g (10, 1e-10).
        bfgs_cg_max_iter: CG iterations for B⁻¹g when B₀ is the metric (50).

    The model keeps every pair of the K iterations: exact BFGS, as in the paper.
    """

    min_curvature: float = field(default=1e-3, metadata={"positive": True})
    curvature_test: str = "absolute"
    scale_initial: bool = False
    initial_hessian: Literal["metric"] | float = "metric"
    cg_max_iter: int = field(default=10, metadata={"min": 1})
    cg_tol: float = field(default=1e-10, metadata={"nonneg": True})
    bfgs_cg_max_iter: int = field(default=50, metadata={"min": 1})

    def problems(self) -> list[tuple[str, str]]:
        """Every violated rule, as (field, message naming the field and the value given)."""
        out = super().problems()
        if self.curvature_test not in CURVATURE_TESTS:
            out.append(
                (
                    "curvature_test",
                    f"curvature_test must be one of {', '.join(CURVATURE_TESTS)}, got {self.curvature_test!r}",
                )
            )
        if not isinstance(self.scale_initial, bool):
            out.append(("scale_initial", f"scale_initial must be True or False, got {self.scale_initial!r}"))
        if self.initial_hessian != "metric":
            sigma = self.initial_hessian
            if (
                isinstance(sigma, bool)
                or not isinstance(sigma, (int, float))
                or not (math.isfinite(sigma) and sigma > 0)
            ):
                out.append(("initial_hessian", f"initial_hessian must be 'metric' or a positive number, got {sigma!r}"))
        return out

    def model(self) -> CompactBFGS:
        """A fresh BFGS model with these options (B₀ the damped metric at x₀, or σI)."""
        initial = None if self.initial_hessian == "metric" else ScaledIdentity(float(self.initial_hessian))
        return CompactBFGS(
            initial,
            curvature_test=self.curvature_test,
            min_curvature=self.min_curvature,
            scale_initial=self.scale_initial,
            cg_max_iter=self.bfgs_cg_max_iter,
            cg_tol=self.cg_tol,
        )

    def subproblem(self) -> DoglegSubproblem:
        """A fresh dogleg subproblem with these options."""
        return DoglegSubproblem(cg_max_iter=self.cg_max_iter, cg_tol=self.cg_tol)


QNTRMResult = TrustRegionResult  # what minimize_qntrm returns, with the BFGS model as ``model``


def minimize_qntrm(
    fun_and_grad: FunAndGrad,
    x0: torch.Tensor,
    metric_at: MetricAt,
    options: QNTRMOptions | None = None,
    callback: Callable[[torch.Tensor, IterationRecord], bool] | None = None,
    guard: Callable[[torch.Tensor], str] | None = None,
) -> QNTRMResult:
    """Minimise f from ``x0`` with QNTRM: :func:`~qntrpo.optim.trust_region.minimize_trust_region` (whose
    arguments these are) with the BFGS model and the dogleg that ``options`` (the paper's by default) build.
    """
    opts = options or QNTRMOptions()
    return minimize_trust_region(fun_and_grad, x0, metric_at, opts.model(), opts.subproblem(), opts, callback, guard)
