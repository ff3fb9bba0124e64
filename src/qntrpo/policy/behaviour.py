"""The behaviour policy: the policy's forward pass for acting, in NumPy, as the samplers run it in this
process, in worker processes and on Ray actors (:class:`BehaviourPolicy`)."""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from .distributions import Bernoulli, DiagGaussian, MultiCategorical
from .policies import CategoricalPolicy, GaussianPolicy


class BehaviourPolicy:
    """The policy's forward pass for acting: no autograd, cheap to ship to workers.

    A tanh-MLP policy (:class:`~qntrpo.policy.policies.GaussianPolicy`,
    :class:`~qntrpo.policy.policies.CategoricalPolicy`) acts in NumPy, without torch threads; a policy with a
    convolutional encoder acts through a copy of its module under ``torch.no_grad``. Action noise comes from
    one generator per environment, so the actions of env i do not depend on how the environments are split
    between processes. ``kind`` is the action distribution's: ``"gaussian"``, ``"categorical"``,
    ``"multicategorical"`` (``nvec`` logits per component) or ``"bernoulli"``.
    """

    def __init__(
        self,
        layers: list[tuple[np.ndarray, np.ndarray]],
        log_std: np.ndarray | None,
        kind: str | None = None,
        nvec: tuple[int, ...] = (),
        module: nn.Module | None = None,
    ):
        self.layers, self.log_std, self.module = layers, log_std, module
        self.kind = kind or ("categorical" if log_std is None else "gaussian")
        self.nvec = nvec

    @classmethod
    def from_module(cls, policy: GaussianPolicy | CategoricalPolicy) -> BehaviourPolicy:
        dist = policy.distribution
        nvec: tuple[int, ...] = ()
        if isinstance(dist, MultiCategorical):
            kind, nvec = "multicategorical", dist.nvec
        else:
            kind = "gaussian" if dist is DiagGaussian else "bernoulli" if dist is Bernoulli else "categorical"
        log_std = policy.log_std.detach().numpy().copy() if isinstance(policy, GaussianPolicy) else None
        if policy.encoder is not None:
            module = copy.deepcopy(policy).requires_grad_(False)
            return cls([], log_std, kind, nvec, module)
        net = policy.mean if isinstance(policy, GaussianPolicy) else policy.logits
        linears = [m for m in net if isinstance(m, nn.Linear)]
        layers = [(m.weight.detach().numpy().copy(), m.bias.detach().numpy().copy()) for m in linears]
        return cls(layers, log_std, kind, nvec)

    def forward(self, obs: np.ndarray) -> np.ndarray:
        """The Gaussian's mean or the logits, [N, ·]."""
        if self.module is not None:
            with torch.no_grad():
                return self.module(torch.as_tensor(obs))[0].numpy()
        h = obs
        for i, (w, b) in enumerate(self.layers):
            h = h @ w.T + b
            if i < len(self.layers) - 1:
                h = np.tanh(h)
        return h

    def act(self, obs: np.ndarray, rngs: list[np.random.Generator], deterministic: bool = False) -> np.ndarray:
        out = self.forward(obs)
        if self.kind == "categorical":
            return _categorical(out, rngs, deterministic)
        if self.kind == "multicategorical":
            groups = np.split(out, np.cumsum(self.nvec)[:-1], axis=-1)
            if deterministic:
                return np.stack([g.argmax(-1) for g in groups], -1)
            u = np.array([rng.random(len(self.nvec)) for rng in rngs])  # one draw per env and component
            return np.stack([_inverse_cdf(g, u[:, k]) for k, g in enumerate(groups)], -1)
        if self.kind == "bernoulli":
            if deterministic:
                return (out > 0).astype(np.int8)
            u = np.array([rng.random(out.shape[-1]) for rng in rngs])
            return (u < 1.0 / (1.0 + np.exp(-out))).astype(np.int8)
        if deterministic:
            return out
        assert self.log_std is not None
        noise = np.stack([rng.standard_normal(out.shape[-1]) for rng in rngs])
        return out + np.exp(self.log_std) * noise


def _inverse_cdf(logits: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Softmax samples by inverse-CDF sampling, one uniform ``u`` per row."""
    z = logits - logits.max(-1, keepdims=True)
    cdf = np.cumsum(np.exp(z), -1)
    return np.minimum((cdf < (u * cdf[:, -1])[:, None]).sum(-1), logits.shape[-1] - 1)


def _categorical(logits: np.ndarray, rngs: list[np.random.Generator], deterministic: bool) -> np.ndarray:
    if deterministic:
        return logits.argmax(-1)
    return _inverse_cdf(logits, np.array([rng.random() for rng in rngs]))  # one uniform draw per env
