"""Fitting the value function V to the value targets of a batch (Â + V_old, see :mod:`qntrpo.engine.advantages`).

* :class:`LBFGSFit` is the paper's (the authors' code): full-batch L-BFGS with a strong-Wolfe line
  search on the mean squared error plus an L2 penalty on the weights, a fixed number of iterations per
  batch;
* :class:`AdamFit` is Stable-Baselines3's (sb3-contrib's TRPO): epochs of shuffled minibatches of the
  mean squared error with one Adam optimiser that persists across iterations (its moments and step
  count are part of the training state, checkpointed like the networks).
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


class AdamFit:
    """``epochs`` passes over the batch in shuffled minibatches of ``minibatch`` samples (the last one
    smaller if the batch does not divide), one Adam step on mean((V(s) − target)²) each, with learning rate
    ``lr`` and SB3's ε = 1e-5. The shuffling draws from a generator seeded by ``seed``.

    ``fused`` takes PyTorch's fused Adam kernel: SB3's update to a unit or two in the last place, faster
    because at minibatches of 128 the per-tensor dispatch of the update is much of a fit's cost
    (``bench/results/critic.md``). A checkpoint's optimiser state carries the kernel it was made with, so a
    run resumes with the kernel it started with."""

    def __init__(self, value: nn.Module, lr: float, epochs: int, minibatch: int, seed: int, fused: bool = True):
        self.value, self.epochs, self.minibatch = value, epochs, minibatch
        self.optimizer = torch.optim.Adam(value.parameters(), lr=lr, eps=1e-5, fused=fused)
        self.generator = torch.Generator().manual_seed(seed)

    def fit(self, obs: torch.Tensor, targets: torch.Tensor) -> ValueFit:
        before = _mse(self.value, obs, targets)
        n = obs.shape[0]
        for _ in range(self.epochs):
            order = torch.randperm(n, generator=self.generator)
            for start in range(0, n, self.minibatch):
                rows = order[start : start + self.minibatch]
                loss = (self.value(obs[rows]) - targets[rows]).pow(2).mean()
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
        return ValueFit(before, _mse(self.value, obs, targets))

    def state_dict(self) -> dict[str, Any]:
        return {"optimizer": self.optimizer.state_dict(), "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state:
            self.optimizer.load_state_dict(state["optimizer"])
            self.generator.set_state(state["generator"])
