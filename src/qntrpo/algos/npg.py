"""NPG: the truncated natural policy gradient (Kakade, 2001; Rajeswaran et al., 2017), as Tianshou's NPG.

TRPO's step without its line search: the natural-gradient direction x = (F + λI)⁻¹(−∇f) by CG, scaled so
that the quadratic model of the KL, ½xᵀ(F + λI)x, is ``max_kl``, and taken whole. Nothing checks the
actual KL or the surrogate afterwards, so a step may overshoot where the model is poor; that is the
difference TRPO's line search makes, and what ``qntrpo sweep`` can measure on the same engine. A step
whose surrogate, gradient, curvature or KL is not finite is rejected (θ_old kept).

This module is the whole algorithm: its settings (:class:`NPGConfig`), its step (:func:`npg_step`), its
optimizer (:class:`NPG`) and its ``progress.csv`` column (:data:`ALGORITHM`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from ..engine.agent import PolicyOptimizer
from ..engine.objective import SurrogateProblem
from ..engine.progress import Column
from ..engine.steps import PolicyProblem, PolicyStep, _finite
from ..optim import conjugate_gradient
from ..settings.config import CommonConfig, _meta
from .registry import Algorithm


@dataclass(frozen=True)
class NPGConfig(CommonConfig):
    """NPG's policy step: the natural gradient scaled to ``max_kl`` in the KL's quadratic model, no line search."""

    max_kl: float = field(
        default=0.01,
        metadata=_meta("δ: the natural-gradient step's quadratic KL model ½xᵀ(F + λI)x equals it", positive=True),
    )

    @property
    def algo(self) -> str:
        return "npg"


@dataclass(frozen=True)
class NPGDetails:
    """The step's improvement of the surrogate as its linear model predicted it, −∇fᵀΔ (0 if none taken)."""

    predicted_improvement: float

    @classmethod
    def skipped(cls) -> NPGDetails:
        """The details of an iteration whose batch had nothing to step on."""
        return cls(0.0)


def npg_step(problem: PolicyProblem, max_kl: float, cg_damping: float, cg_iterations: int) -> PolicyStep:
    """NPG's policy step on ``problem`` from θ_old (the module docstring)."""
    theta0 = problem.theta_old
    f0, grad = problem.loss_and_grad(theta0)

    def rejected(reason: str, cg_used: int = 0) -> PolicyStep:
        return PolicyStep(theta0, -f0, -f0, 0.0, False, reason, cg_used, NPGDetails(0.0))

    if not (_finite(f0) and bool(grad.isfinite().all())):
        return rejected("non-finite surrogate or gradient")
    fisher = problem.fisher_at(theta0)

    def metric(v: torch.Tensor) -> torch.Tensor:
        return fisher(v) + cg_damping * v

    cg = conjugate_gradient(metric, -grad, max_iter=cg_iterations)
    quad = float(cg.x @ metric(cg.x))
    if not (quad > 0 and _finite(quad)):
        return rejected("non-positive or non-finite curvature", cg.iterations)
    step = math.sqrt(2.0 * max_kl / quad) * cg.x
    theta = theta0 + step
    f, kl = problem.loss(theta), problem.kl(theta)
    if not _finite(f, kl):
        return rejected("non-finite surrogate or KL after the step", cg.iterations)
    return PolicyStep(theta, -f0, -f, kl, True, "", cg.iterations, NPGDetails(-float(grad @ step)))


class NPG(PolicyOptimizer):
    """The truncated natural policy gradient on the shared training loop (the module docstring)."""

    algo = "npg"
    config_class = NPGConfig
    details_class = NPGDetails
    config: NPGConfig

    def policy_step(self, problem: SurrogateProblem) -> PolicyStep:
        cfg = self.config
        return npg_step(problem, cfg.max_kl, cfg.cg_damping, cfg.cg_iterations)


ALGORITHM = Algorithm(
    "npg",
    "NPG",
    NPG,
    (Column("predicted_improvement", "the surrogate's improvement as its linear model predicted it"),),
    "tab:purple",
)
