"""Policy and value networks: 64-64 tanh MLPs, as in the paper and the authors' code."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import torch
from torch import nn

from .distributions import Categorical, DiagGaussian

DTYPE = torch.float64  # as the authors' code; the trust-region ratios need the precision


def mlp(sizes: Sequence[int], out_gain: float) -> nn.Sequential:
    """tanh MLP in float64 with orthogonal init; the last layer's weights are scaled by ``out_gain``, biases zero.

    Built in float64 directly, so the initial weights do not depend on torch's global default dtype.
    """
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        linear = nn.Linear(a, b, dtype=DTYPE)
        last = i == len(sizes) - 2
        nn.init.orthogonal_(linear.weight, gain=out_gain if last else 2**0.5)
        nn.init.zeros_(linear.bias)
        layers.append(linear)
        if not last:
            layers.append(nn.Tanh())
    return nn.Sequential(*layers)


class GaussianPolicy(nn.Module):
    """Diagonal Gaussian with an MLP mean (head scaled by ``head_gain``, 0.1) and a state-independent log-std
    (init 0)."""

    distribution = DiagGaussian
    discrete = False

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int] = (64, 64), head_gain: float = 0.1):
        super().__init__()
        self.mean = mlp([obs_dim, *hidden, act_dim], out_gain=head_gain)
        self.log_std = nn.Parameter(torch.zeros(act_dim, dtype=DTYPE))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.mean(obs), self.log_std


class CategoricalPolicy(nn.Module):
    """Softmax over MLP logits (head scaled by ``head_gain``, 0.01, so the initial policy is near uniform)."""

    distribution = Categorical
    discrete = True

    def __init__(self, obs_dim: int, n_actions: int, hidden: Sequence[int] = (64, 64), head_gain: float = 0.01):
        super().__init__()
        self.logits = mlp([obs_dim, *hidden, n_actions], out_gain=head_gain)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor]:
        return (self.logits(obs),)


class ValueFunction(nn.Module):
    """State-value MLP V(s)."""

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (64, 64)):
        super().__init__()
        self.net = mlp([obs_dim, *hidden, 1], out_gain=1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """V(s) in ``obs``'s dtype, computed in the network's own (float32 if its parameters are)."""
        dtype = next(self.net.parameters()).dtype
        return self.net(obs.to(dtype)).squeeze(-1).to(obs.dtype)
