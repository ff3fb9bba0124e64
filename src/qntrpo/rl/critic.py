"""Fitting the value function V to the value targets of a batch (Â + V_old, see :mod:`qntrpo.rl.advantages`).

:class:`LBFGSFit` is the paper's (the authors' code): full-batch L-BFGS with a strong-Wolfe line search
on the mean squared error plus an L2 penalty on the weights, a fixed number of iterations per batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn


@dataclass(frozen=True)
class ValueFit:
    """Mean squared error of V on the batch's targets before and after the fit."""

    loss_before: float
    loss_after: float


def _mse(value: nn.Module, obs: torch.Tensor, targets: torch.Tensor) -> float:
    with torch.no_grad():
        return float((value(obs) - targets).pow(2).mean())


class LBFGSFit:
    """``iterations`` L-BFGS iterations on mean((V(s) − target)²) + ``l2``·Σ‖W‖² (weights, not biases)."""

    def __init__(self, value: nn.Module, iterations: int, l2: float):
        self.value, self.iterations, self.l2 = value, iterations, l2

    def fit(self, obs: torch.Tensor, targets: torch.Tensor) -> ValueFit:
        weights = [p for name, p in self.value.named_parameters() if name.endswith("weight")]
        optimizer = torch.optim.LBFGS(
            self.value.parameters(), lr=1.0, max_iter=self.iterations, line_search_fn="strong_wolfe"
        )

        def closure() -> torch.Tensor:
            optimizer.zero_grad()
            loss = (self.value(obs) - targets).pow(2).mean() + self.l2 * sum(w.pow(2).sum() for w in weights)
            loss.backward()
            return loss

        before = _mse(self.value, obs, targets)
        optimizer.step(closure)
        return ValueFit(before, _mse(self.value, obs, targets))

    def state_dict(self) -> dict[str, Any]:
        return {}  # a fresh L-BFGS every batch: nothing carries over

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass
