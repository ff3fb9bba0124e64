"""BFGS quadratic models in compact (limited-memory) form.

The BFGS update of the paper, eq. (BFGS_update),

    B_{k+1} = B_k − (B_k s_k s_kᵀ B_k) / (s_kᵀ B_k s_k) + (y_k y_kᵀ) / (y_kᵀ s_k),

applied to an initial matrix B₀ with the pairs (s_0, y_0), …, (s_{m−1}, y_{m−1}), equals the *compact
representation* of Byrd, Nocedal & Schnabel (1994), Nocedal & Wright eq. (7.24):

    B_m = B₀ − [B₀S  Y] ⎡SᵀB₀S   L ⎤⁻¹ ⎡SᵀB₀⎤
                        ⎣ Lᵀ    −D ⎦   ⎣ Yᵀ ⎦

with S = [s_0 … s_{m−1}], Y = [y_0 … y_{m−1}], D = diag(s_iᵀ y_i) and L the strictly lower triangle of SᵀY
(L_ij = s_iᵀ y_j for i > j). B is never formed: storing S, Y and B₀S costs O(n·m) memory and a product
B·v costs O(n·m) plus one product with B₀. For a scaled identity B₀ = σI the inverse has the closed
form (Nocedal & Wright eq. (7.16))

    H_m = H₀ + [S  H₀Y] ⎡R⁻ᵀ(D + YᵀH₀Y)R⁻¹   −R⁻ᵀ⎤ ⎡ Sᵀ  ⎤,   H₀ = σ⁻¹ I,
                        ⎣      −R⁻¹           0  ⎦ ⎣YᵀH₀ ⎦

with R the upper triangle of SᵀY (R_ij = s_iᵀ y_j for i ≤ j); for any other B₀, B⁻¹v is found by
conjugate gradients on B.

With at most ``max_pairs`` pairs kept (the oldest dropped first) this is L-BFGS; with ``max_pairs`` at
least the number of updates (QNTRM's K) it is exactly the paper's dense BFGS.

:class:`CompactBFGS` is a model of the trust-region loop (:class:`qntrpo.optim.trust_region.Model`): built
without B₀, it takes the damped metric at x₀ as B₀ when the loop starts it; the metrics of later iterates
do not change it.

Two choices decide how much the model learns (:meth:`CompactBFGS.update`):

* the **curvature test** a pair must pass. The paper's ``"absolute"`` sᵀy ≥ κ depends on the length of
  the step: for steps of a trust region's size on a surrogate of small curvature it rarely passes, and it
  skips a pair with sᵀy ≤ 0, which no positive definite B can satisfy. ``"powell"`` never skips: Powell's
  damping (Nocedal & Wright Procedure 18.2) replaces y by y_θ = θy + (1 − θ)Bs with the largest θ ∈ [0, 1]
  such that sᵀy_θ ≥ 0.2·sᵀBs, so that B stays positive definite and learns every direction, shrinking
  where f curves down;
* the **scale of B₀** (``scale_initial``). With the first accepted pair, B₀ = σI is rescaled to
  σ = yᵀy / sᵀy (Nocedal & Wright eq. (6.20)), an estimate of the Hessian's size along the step, and an
  operator B₀ to σ·B₀ with σ = sᵀy / sᵀB₀s, so that the rescaled B₀ has the measured curvature along s.
  The pairs then enter the rescaled B₀, as in L-BFGS's usual scaling; before the first pair B₀ is as given.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from .cg import MatVec, conjugate_gradient


@dataclass
class ScaledIdentity:
    """B₀ = σ I (σ > 0): products and solves in closed form."""

    sigma: float = 1.0

    def matvec(self, v: torch.Tensor) -> torch.Tensor:
        return self.sigma * v

    def solve(self, v: torch.Tensor) -> torch.Tensor:
        return v / self.sigma


@dataclass
class OperatorHessian:
    """B₀ = ``scale`` · M, M a symmetric positive definite matrix-vector product (e.g. the damped Fisher)."""

    product: MatVec
    scale: float = 1.0

    def matvec(self, v: torch.Tensor) -> torch.Tensor:
        return self.scale * self.product(v)


CURVATURE_TESTS = ("absolute", "powell")
POWELL_BOUND = 0.2  # Nocedal & Wright's choice: sᵀy_θ ≥ 0.2·sᵀBs


@dataclass
class CompactBFGS:
    """BFGS approximation B of a Hessian, stored as B₀ plus the secant pairs.

    Args:
        initial: B₀, a :class:`ScaledIdentity` or an :class:`OperatorHessian`; ``None`` for the damped metric
            at x₀, given by :meth:`start`.
        max_pairs: how many (s, y) pairs to keep; ``None`` keeps all (exact BFGS).
        curvature_test: ``"absolute"`` (sᵀy ≥ κ, the paper) or ``"powell"`` (every pair, Powell-damped).
        min_curvature: κ of the curvature test (1e-3), unless :meth:`update` is given one.
        scale_initial: rescale B₀ with the first pair that enters (see the module docstring).
        cg_max_iter, cg_tol: conjugate-gradient settings for B⁻¹v when B₀ is an operator.

    Counters ``initial_products`` and ``cg_iterations`` record the work done with B₀.
    """

    initial: ScaledIdentity | OperatorHessian | None = None
    max_pairs: int | None = None
    curvature_test: str = "absolute"
    min_curvature: float = 1e-3
    scale_initial: bool = False
    cg_max_iter: int = 50
    cg_tol: float = 1e-10
    s: list[torch.Tensor] = field(default_factory=list)
    y: list[torch.Tensor] = field(default_factory=list)
    b0s: list[torch.Tensor] = field(default_factory=list)
    initial_products: int = 0
    cg_iterations: int = 0

    @property
    def num_pairs(self) -> int:
        return len(self.s)

    def start(self, metric: MatVec) -> None:
        """Take the damped metric at x₀ as B₀ if none was given."""
        if self.initial is None:
            self.initial = OperatorHessian(metric)

    def moved(self, metric: MatVec) -> None:
        """A new iterate: B keeps B₀ and its pairs."""

    def _b0(self, v: torch.Tensor) -> torch.Tensor:
        if self.initial is None:
            raise RuntimeError("CompactBFGS has no B₀: give initial, or start() it with the metric")
        self.initial_products += isinstance(self.initial, OperatorHessian)
        return self.initial.matvec(v)

    def update(self, s: torch.Tensor, y: torch.Tensor, min_curvature: float | None = None) -> bool:
        """Add the pair (s, y) if it passes the curvature test with κ = ``min_curvature`` (the model's own
        when not given); sᵀy > 0 is always required, which keeps B positive definite.

        Returns whether the update was made; a skipped update leaves B unchanged (B_{k+1} = B_k).
        """
        if min_curvature is None:
            min_curvature = self.min_curvature
        curvature = float(torch.dot(s, y))
        if self.curvature_test == "powell":
            bs = self.matvec(s)
            sbs = float(torch.dot(s, bs))
            if not sbs > 0.0:
                return False
            if curvature < POWELL_BOUND * sbs:
                theta = (1.0 - POWELL_BOUND) * sbs / (sbs - curvature)
                y = theta * y + (1.0 - theta) * bs
                curvature = float(torch.dot(s, y))
        if not curvature > 0.0:
            return False
        # Powell's pair is damped to sᵀy = 0.2·sᵀBs > 0 at least: every pair enters.
        threshold = 0.0 if self.curvature_test == "powell" else min_curvature
        if not curvature >= threshold:
            return False
        if self.scale_initial and not self.s:
            self._rescale(s, y, curvature)
        self.s.append(s.clone())
        self.y.append(y.clone())
        self.b0s.append(self._b0(s))
        if self.max_pairs is not None and len(self.s) > self.max_pairs:
            del self.s[0], self.y[0], self.b0s[0]
        return True

    def _rescale(self, s: torch.Tensor, y: torch.Tensor, curvature: float) -> None:
        if isinstance(self.initial, ScaledIdentity):
            self.initial.sigma = float(torch.dot(y, y)) / curvature
        elif self.initial is not None:
            self.initial.scale *= curvature / float(torch.dot(s, self._b0(s)))

    def _stacked(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return torch.stack(self.s, 1), torch.stack(self.y, 1), torch.stack(self.b0s, 1)

    def matvec(self, v: torch.Tensor) -> torch.Tensor:
        """B·v via the compact representation."""
        b0v = self._b0(v)
        if not self.s:
            return b0v
        S, Y, B0S = self._stacked()
        sty = S.T @ Y
        lower = torch.tril(sty, diagonal=-1)
        middle = torch.cat(
            [torch.cat([S.T @ B0S, lower], 1), torch.cat([lower.T, -torch.diag(torch.diagonal(sty))], 1)], 0
        )
        w_v = torch.cat([B0S.T @ v, Y.T @ v])
        coef = torch.linalg.solve(middle, w_v)
        m = S.shape[1]
        return b0v - B0S @ coef[:m] - Y @ coef[m:]

    def solve(self, v: torch.Tensor) -> torch.Tensor:
        """B⁻¹·v: closed form for a scaled-identity B₀, conjugate gradients on B otherwise."""
        if isinstance(self.initial, ScaledIdentity):
            return self._inverse_matvec(v)
        result = conjugate_gradient(self.matvec, v, max_iter=self.cg_max_iter, tol=self.cg_tol)
        self.cg_iterations += result.iterations
        return result.x

    def _inverse_matvec(self, v: torch.Tensor) -> torch.Tensor:
        assert isinstance(self.initial, ScaledIdentity)
        h0v = self.initial.solve(v)
        if not self.s:
            return h0v
        S, Y, _ = self._stacked()
        sty = S.T @ Y
        upper = torch.triu(sty)
        d = torch.diag(torch.diagonal(sty))
        h0y = Y / self.initial.sigma
        t = torch.linalg.solve_triangular(upper, (S.T @ v).unsqueeze(1), upper=True).squeeze(1)
        inner = (d + Y.T @ h0y) @ t - Y.T @ h0v
        u = torch.linalg.solve_triangular(upper.T, inner.unsqueeze(1), upper=False).squeeze(1)
        return h0v + S @ u - h0y @ t

    def dense(self, n: int, dtype: torch.dtype = torch.float64) -> torch.Tensor:
        """The n×n matrix B (for tests and small problems only)."""
        eye = torch.eye(n, dtype=dtype)
        return torch.stack([self.matvec(eye[:, j]) for j in range(n)], 1)
