"""Action distributions as plain functions of their parameter tensors, and their sampling in NumPy.

A policy maps observations to *distribution parameters*: ``(mean [N, A], log_std [A])`` for the diagonal
Gaussian, ``(logits [N, A],)`` for the categorical. Keeping the distributions as functions of those tensors
lets the same code evaluate log-probabilities, KL divergences and entropies at any parameter vector θ,
and gives the Fisher information in closed form with respect to the distribution parameters — the
``fisher_weight`` below — which the analytic Fisher-vector product of :mod:`qntrpo.engine.objective` uses
(F = E_s[Jᵀ M J], J the Jacobian of the distribution parameters with respect to θ).

Each also acts in NumPy (``act``), as the behaviour policy that the samplers run does
(:class:`~qntrpo.policy.behaviour.BehaviourPolicy`): from the policy's output (the Gaussian's mean or the
logits, [N, ·]) and one generator per environment, so that env i's actions do not depend on how the
environments are split between processes.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch.nn import functional as F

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

    @staticmethod
    def act(
        out: np.ndarray, log_std: np.ndarray | None, rngs: list[np.random.Generator], deterministic: bool
    ) -> np.ndarray:
        """The mean, or a sample: one standard normal draw per env and dimension."""
        if deterministic:
            return out
        assert log_std is not None
        noise = np.stack([rng.standard_normal(out.shape[-1]) for rng in rngs])
        return out + np.exp(log_std) * noise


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

    @staticmethod
    def act(
        out: np.ndarray, log_std: np.ndarray | None, rngs: list[np.random.Generator], deterministic: bool
    ) -> np.ndarray:
        """The most likely action, or a sample: one uniform draw per env (inverse-CDF sampling)."""
        if deterministic:
            return out.argmax(-1)
        return _inverse_cdf(out, np.array([rng.random() for rng in rngs]))


class MultiCategorical:
    """Independent softmaxes over the consecutive groups of ``logits`` (one per MultiDiscrete component,
    ``nvec`` logits each): log-probabilities, KLs and entropies are the sums over the components."""

    def __init__(self, nvec: tuple[int, ...]):
        self.nvec = tuple(int(n) for n in nvec)

    def _groups(self, logits: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return torch.split(logits, list(self.nvec), -1)

    def log_prob(self, params: tuple[torch.Tensor, ...], actions: torch.Tensor) -> torch.Tensor:
        actions = actions.long().reshape(-1, len(self.nvec))
        return sum(
            (Categorical.log_prob((g,), actions[:, k]) for k, g in enumerate(self._groups(params[0]))),
            torch.zeros(()),
        )

    def kl(self, old: tuple[torch.Tensor, ...], new: tuple[torch.Tensor, ...]) -> torch.Tensor:
        pairs = zip(self._groups(old[0]), self._groups(new[0]))
        return sum((Categorical.kl((a,), (b,)) for a, b in pairs), torch.zeros(()))

    def entropy(self, params: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return sum((Categorical.entropy((g,)) for g in self._groups(params[0])), torch.zeros(()))

    def fisher_weight(
        self, params: tuple[torch.Tensor, ...], tangent: tuple[torch.Tensor, ...], n: int
    ) -> tuple[torch.Tensor, ...]:
        """M·(J v), block diagonal: each group's softmax Fisher (:meth:`Categorical.fisher_weight`)."""
        pairs = zip(self._groups(params[0]), self._groups(tangent[0]))
        return (torch.cat([Categorical.fisher_weight((p,), (d,), n)[0] for p, d in pairs], -1),)

    def act(
        self, out: np.ndarray, log_std: np.ndarray | None, rngs: list[np.random.Generator], deterministic: bool
    ) -> np.ndarray:
        """Each component's most likely value, or a sample: one uniform draw per env and component."""
        groups = np.split(out, np.cumsum(self.nvec)[:-1], axis=-1)
        if deterministic:
            return np.stack([g.argmax(-1) for g in groups], -1)
        u = np.array([rng.random(len(self.nvec)) for rng in rngs])
        return np.stack([_inverse_cdf(g, u[:, k]) for k, g in enumerate(groups)], -1)


class Bernoulli:
    """Independent Bernoulli bits, P(1) = sigmoid(logit), one logit per MultiBinary component."""

    @staticmethod
    def log_prob(params: tuple[torch.Tensor, ...], actions: torch.Tensor) -> torch.Tensor:
        (logits,) = params
        actions = actions.to(logits.dtype).reshape(logits.shape)
        return (actions * F.logsigmoid(logits) + (1.0 - actions) * F.logsigmoid(-logits)).sum(-1)

    @staticmethod
    def kl(old: tuple[torch.Tensor, ...], new: tuple[torch.Tensor, ...]) -> torch.Tensor:
        (l0,), (l1,) = old, new
        p0 = torch.sigmoid(l0)
        on = F.logsigmoid(l0) - F.logsigmoid(l1)
        off = F.logsigmoid(-l0) - F.logsigmoid(-l1)
        return (p0 * on + (1.0 - p0) * off).sum(-1)

    @staticmethod
    def entropy(params: tuple[torch.Tensor, ...]) -> torch.Tensor:
        (logits,) = params
        p = torch.sigmoid(logits)
        return -(p * F.logsigmoid(logits) + (1.0 - p) * F.logsigmoid(-logits)).sum(-1)

    @staticmethod
    def fisher_weight(
        params: tuple[torch.Tensor, ...], tangent: tuple[torch.Tensor, ...], n: int
    ) -> tuple[torch.Tensor, ...]:
        """M·(J v) with M = diag(p(1 − p)), the Fisher of a Bernoulli with respect to its logit."""
        p = torch.sigmoid(params[0])
        return (p * (1.0 - p) * tangent[0] / n,)

    @staticmethod
    def act(
        out: np.ndarray, log_std: np.ndarray | None, rngs: list[np.random.Generator], deterministic: bool
    ) -> np.ndarray:
        """The more likely bits, or a sample: one uniform draw per env and bit."""
        if deterministic:
            return (out > 0).astype(np.int8)
        u = np.array([rng.random(out.shape[-1]) for rng in rngs])
        return (u < 1.0 / (1.0 + np.exp(-out))).astype(np.int8)


# What a policy's ``distribution`` attribute holds: a class of static methods, or an instance
# (MultiCategorical, which knows its components' sizes).
Distribution = type[DiagGaussian] | type[Categorical] | type[Bernoulli] | MultiCategorical


def _inverse_cdf(logits: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Softmax samples by inverse-CDF sampling, one uniform ``u`` per row."""
    z = logits - logits.max(-1, keepdims=True)
    cdf = np.cumsum(np.exp(z), -1)
    return np.minimum((cdf < (u * cdf[:, -1])[:, None]).sum(-1), logits.shape[-1] - 1)
