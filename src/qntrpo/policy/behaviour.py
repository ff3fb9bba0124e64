"""The behaviour policy: the policy's forward pass for acting, in NumPy, as the samplers run it in this
process, in worker processes and on Ray actors (:class:`BehaviourPolicy`)."""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from .distributions import Distribution
from .policies import CategoricalPolicy, GaussianPolicy


class BehaviourPolicy:
    """The policy's forward pass for acting: no autograd, cheap to ship to workers.

    A tanh-MLP policy (:class:`~qntrpo.policy.policies.GaussianPolicy`,
    :class:`~qntrpo.policy.policies.CategoricalPolicy`) acts in NumPy, without torch threads; a policy with a
    convolutional encoder acts through a copy of its module under ``torch.no_grad``. The action is drawn by
    the policy's own distribution (its ``act``), with one generator per environment, so the actions of env i
    do not depend on how the environments are split between processes.
    """

    def __init__(
        self,
        layers: list[tuple[np.ndarray, np.ndarray]],
        log_std: np.ndarray | None,
        distribution: Distribution,
        module: nn.Module | None = None,
    ):
        self.layers, self.log_std, self.distribution, self.module = layers, log_std, distribution, module

    @classmethod
    def from_module(cls, policy: GaussianPolicy | CategoricalPolicy) -> BehaviourPolicy:
        log_std = policy.log_std.detach().numpy().copy() if isinstance(policy, GaussianPolicy) else None
        if policy.encoder is not None:
            module = copy.deepcopy(policy).requires_grad_(False)
            return cls([], log_std, policy.distribution, module)
        net = policy.mean if isinstance(policy, GaussianPolicy) else policy.logits
        linears = [m for m in net if isinstance(m, nn.Linear)]
        layers = [(m.weight.detach().numpy().copy(), m.bias.detach().numpy().copy()) for m in linears]
        return cls(layers, log_std, policy.distribution)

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
        return self.distribution.act(self.forward(obs), self.log_std, rngs, deterministic)
