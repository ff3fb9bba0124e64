"""What every policy step shares: the problem it solves (:class:`PolicyProblem`) and what it returns
(:class:`PolicyStep`). Each algorithm's own step lives with the algorithm (:mod:`qntrpo.algos`).

A step whose surrogate, gradient or KL is not finite is rejected: θ_old is kept and the reason recorded.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, Protocol

import torch


class PolicyProblem(Protocol):
    """What a policy step needs of a policy problem: :class:`~qntrpo.engine.objective.SurrogateProblem` is one,
    and so is the rollout problem of :class:`qntrpo.integrations.sb3.QNTRPO`."""

    theta_old: torch.Tensor
    n_fun: int
    n_fvp: int

    def loss(self, theta: torch.Tensor) -> float: ...
    def loss_and_grad(self, theta: torch.Tensor) -> tuple[float, torch.Tensor]: ...
    def kl(self, theta: torch.Tensor) -> float: ...
    def log_ratio(self, theta: torch.Tensor) -> torch.Tensor: ...
    def fisher_at(self, theta: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]: ...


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
        details: the solver's own diagnostics, a dataclass whose fields are the algorithm's own
            ``progress.csv`` columns (``TRPODetails``, ``QNTRMDetails``, ...).
    """

    theta: torch.Tensor
    surrogate_before: float
    surrogate_after: float
    kl: float
    accepted: bool
    reason: str
    cg_iterations: int
    details: Any

    def columns(self) -> dict[str, Any]:
        """The step's ``progress.csv`` columns (see :mod:`qntrpo.engine.progress`)."""
        shared = {
            "surrogate_before": self.surrogate_before,
            "surrogate_after": self.surrogate_after,
            "kl": self.kl,
            "step_accepted": self.accepted,
            "step_reason": self.reason,
            "cg_iterations": self.cg_iterations,
        }
        return {**shared, **{f.name: getattr(self.details, f.name) for f in fields(self.details)}}


def _finite(*values: float) -> bool:
    """Whether every value is a finite number (the check every step makes of f, its gradient and the KL)."""
    return all(math.isfinite(v) for v in values)
