"""TRPO: Trust Region Policy Optimization (Schulman et al., 2015), on the engine every algorithm shares.

The policy step: the natural-gradient direction x = (F + λI)⁻¹(−∇f) by CG, scaled so that ½xᵀ(F + λI)x =
δ_KL, then a backtracking line search that accepts the first fraction with a positive improvement at least
``line_search_accept`` of the linear prediction and a KL within ``kl_tolerance · max_kl``; if none
qualifies the parameters stay at θ_old. Everything else (sampling, advantages, the critic, checkpoints) is
:class:`~qntrpo.engine.agent.PolicyOptimizer`'s.

This module is the whole algorithm: its settings (:class:`TRPOConfig`), its step (:func:`trpo_step`), its
optimizer (:class:`TRPO`) and its ``progress.csv`` columns (:data:`ALGORITHM`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import torch

from ..engine.agent import PolicyOptimizer
from ..engine.objective import SurrogateProblem
from ..engine.progress import Column
from ..engine.steps import PolicyProblem, PolicyStep, _finite
from ..optim import conjugate_gradient
from ..settings.config import CommonConfig, _solver_rules
from ..validation import range_problem
from .registry import Algorithm


@dataclass(frozen=True)
class TRPOStepOptions:
    """TRPO's step: KL bound ``max_kl`` (δ), damping λ of F + λI, ``cg_iterations`` CG iterations, and a line
    search of ``line_search_steps`` fractions shrinking by ``line_search_shrink``, accepting a fraction whose
    improvement is positive, at least ``line_search_accept`` × the linear prediction, with KL ≤
    ``kl_tolerance`` · δ. The names are those of :class:`~qntrpo.algos.trpo.TRPOConfig`."""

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
class TRPODetails:
    """The line search: how many fractions were tried and the fraction taken (0 if none)."""

    line_search_steps: int
    step_fraction: float

    @classmethod
    def skipped(cls) -> TRPODetails:
        """The details of an iteration whose batch had nothing to step on: no line search."""
        return cls(0, 0.0)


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


def _trpo_meta(help: str, name: str) -> dict[str, Any]:
    """Metadata of a field that configures TRPO's step, with the step options' range rule."""
    return {"help": help, **_solver_rules(TRPOStepOptions, name)}


@dataclass(frozen=True)
class TRPOConfig(CommonConfig):
    """TRPO's policy step: natural gradient scaled to max_kl, then a backtracking line search."""

    max_kl: float = field(default=0.01, metadata=_trpo_meta("KL bound δ of the TRPO step", "max_kl"))
    line_search_steps: int = field(
        default=10, metadata=_trpo_meta("backtracking steps before giving up", "line_search_steps")
    )
    line_search_shrink: float = field(
        default=0.8, metadata=_trpo_meta("step fraction factor per backtrack, (0, 1)", "line_search_shrink")
    )
    kl_tolerance: float = field(
        default=1.0, metadata=_trpo_meta("accept a line-search step with KL ≤ kl_tolerance × max_kl", "kl_tolerance")
    )
    line_search_accept: float = field(
        default=0.0, metadata=_trpo_meta("accept if improvement ≥ this × expected improvement", "line_search_accept")
    )

    @property
    def algo(self) -> str:
        return "trpo"

    def trpo_options(self) -> TRPOStepOptions:
        """The options of :func:`~qntrpo.algos.trpo.trpo_step` that this config sets."""
        names = {f.name for f in fields(TRPOStepOptions)}
        return TRPOStepOptions(**{name: getattr(self, name) for name in self.field_names() if name in names})


class TRPO(PolicyOptimizer):
    """Trust Region Policy Optimization (Schulman et al., 2015) on the shared training loop."""

    algo = "trpo"
    config_class = TRPOConfig
    details_class = TRPODetails
    config: TRPOConfig

    def policy_step(self, problem: SurrogateProblem) -> PolicyStep:
        return trpo_step(problem, self.config.trpo_options())


ALGORITHM = Algorithm(
    "trpo",
    "TRPO",
    TRPO,
    (
        Column("line_search_steps", "line-search fractions tried"),
        Column("step_fraction", "fraction of the full step taken (0 if none)"),
    ),
    "tab:blue",
)
