"""Action distributions as plain functions of their parameter tensors.

A policy maps observations to *distribution parameters*: ``(mean [N, A], log_std [A])`` for the diagonal
Gaussian, ``(logits [N, A],)`` for the categorical. Keeping the distributions as functions of those tensors
lets the same code evaluate log-probabilities, KL divergences and entropies at any parameter vector θ,
and gives the Fisher information in closed form with respect to the distribution parameters — the
``fisher_weight`` below — which the analytic Fisher-vector product of :mod:`qntrpo.rl.objective` uses
(F = E_s[Jᵀ M J], J the Jacobian of the distribution parameters with respect to θ).
"""

from __future__ import annotations

import math

import torch

LOG_2PI = math.log(2.0 * math.pi)


class DiagGaussian:
    """N(mean, diag(exp(log_std)²)) with a state-independent ``log_std``."""

    @staticmethod
    def log_prob(params: tuple[torch.Tensor, ...], actions: torch.Tensor) -> torch.Tensor:
        mean, log_std = params
        z = (actions - mean) * torch.exp(-log_std)
        return (-0.5 * z.pow(2) - log_std - 0.5 * LOG_2PI).sum(-1)

    @staticmethod
    def kl(old: tuple[torch.Tensor, ...], new: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """KL(old ‖ new) per sample."""
        (m0, s0), (m1, s1) = old, new
        var0, var1 = torch.exp(2 * s0), torch.exp(2 * s1)
        return (s1 - s0 + (var0 + (m0 - m1).pow(2)) / (2 * var1) - 0.5).sum(-1)

    @staticmethod
    def entropy(params: tuple[torch.Tensor, ...]) -> torch.Tensor:
        mean, log_std = params
        per_dim = log_std + 0.5 * (1.0 + LOG_2PI)
        return per_dim.sum(-1).expand(mean.shape[0])

    @staticmethod
    def fisher_weight(
        params: tuple[torch.Tensor, ...], tangent: tuple[torch.Tensor, ...], n: int
    ) -> tuple[torch.Tensor, ...]:
        """M·(J v) for the batch mean: 1/σ² on the mean, 2 on each log-std (shared by all N samples)."""
        _mean, log_std = params
        d_mean, d_log_std = tangent
        return d_mean * torch.exp(-2 * log_std) / n, 2.0 * d_log_std

    @staticmethod
    def sample(params: tuple[torch.Tensor, ...], noise: torch.Tensor) -> torch.Tensor:
        mean, log_std = params
        return mean + torch.exp(log_std) * noise


class Categorical:
    """Softmax over ``logits``."""

    @staticmethod
    def log_prob(params: tuple[torch.Tensor, ...], actions: torch.Tensor) -> torch.Tensor:
        (logits,) = params
        return torch.log_softmax(logits, -1).gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)

    @staticmethod
    def kl(old: tuple[torch.Tensor, ...], new: tuple[torch.Tensor, ...]) -> torch.Tensor:
        lp0, lp1 = torch.log_softmax(old[0], -1), torch.log_softmax(new[0], -1)
        return (torch.exp(lp0) * (lp0 - lp1)).sum(-1)

    @staticmethod
    def entropy(params: tuple[torch.Tensor, ...]) -> torch.Tensor:
        lp = torch.log_softmax(params[0], -1)
        return -(torch.exp(lp) * lp).sum(-1)

    @staticmethod
    def fisher_weight(
        params: tuple[torch.Tensor, ...], tangent: tuple[torch.Tensor, ...], n: int
    ) -> tuple[torch.Tensor, ...]:
        """M·(J v) with M = diag(p) − ppᵀ, the Fisher of a softmax with respect to its logits."""
        p = torch.softmax(params[0], -1)
        (d_logits,) = tangent
        pd = p * d_logits
        return ((pd - p * pd.sum(-1, keepdim=True)) / n,)


Distribution = type[DiagGaussian] | type[Categorical]  # what a policy's ``distribution`` attribute holds
