"""Conjugate gradients for symmetric positive definite systems given by a matrix-vector product."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

MatVec = Callable[[torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class CGResult:
    """Outcome of :func:`conjugate_gradient`.

    Attributes:
        x: the approximate solution of ``A x = b``.
        iterations: number of CG iterations (one ``A``-product each).
        residual_norm: ``‖b − A x‖`` as tracked by the recursion.
        converged: whether ``residual_norm ≤ tol · ‖b‖`` was reached within ``max_iter``.
    """

    x: torch.Tensor
    iterations: int
    residual_norm: float
    converged: bool


def conjugate_gradient(
    matvec: MatVec,
    b: torch.Tensor,
    max_iter: int = 10,
    tol: float = 1e-10,
    x0: torch.Tensor | None = None,
) -> CGResult:
    """Solve ``A x = b`` for a symmetric positive definite ``A`` known only through ``matvec``.

    Standard CG (Nocedal & Wright, Algorithm 5.2). ``tol`` is relative to ``‖b‖``. A warm start ``x0``
    costs one extra product. If a search direction has non-positive curvature (``A`` not positive definite
    in floating point), the iteration stops and returns the current iterate with ``converged=False``.
    """
    b_norm = float(torch.linalg.vector_norm(b))
    if x0 is None:
        x = torch.zeros_like(b)
        r = b.clone()
    else:
        x = x0.clone()
        r = b - matvec(x)
    p = r.clone()
    rr = torch.dot(r, r)
    threshold = (tol * b_norm) ** 2
    iterations = 0
    while iterations < max_iter and float(rr) > threshold:
        Ap = matvec(p)
        curvature = torch.dot(p, Ap)
        iterations += 1
        if not float(curvature) > 0.0:
            break
        alpha = rr / curvature
        x = x + alpha * p
        r = r - alpha * Ap
        rr_new = torch.dot(r, r)
        p = r + (rr_new / rr) * p
        rr = rr_new
    residual = float(torch.sqrt(rr))
    return CGResult(x=x, iterations=iterations, residual_norm=residual, converged=residual**2 <= threshold)
