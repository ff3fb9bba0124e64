"""The per-iteration policy problem every algorithm's step solves, on a flat parameter vector θ.

For a batch {(s_i, a_i, Â_i)} collected with π_old = π_θold,

    f(θ) = −L(θ) = −mean_i[ exp(log π_θ(a_i|s_i) − log π_old(a_i|s_i)) · Â_i ],
    D̄_KL(θ) = mean_i KL(π_old(·|s_i) ‖ π_θ(·|s_i)),

and the Fisher information at θ, F(θ) = mean_i J_iᵀ M_i J_i, with J_i the Jacobian of the distribution
parameters at s_i with respect to θ and M_i their Fisher information (closed form, see
:mod:`qntrpo.policy.distributions`). F(θ_old) is the Hessian of D̄_KL at θ_old. F·v costs one forward-mode
Jacobian product and one reverse-mode product, on an optional random sub-sample of the batch.

Every evaluation runs the network afresh at the θ it is given (``torch.func.functional_call``), so a
gradient at a trial point never comes from a graph built elsewhere.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import torch
from torch import nn
from torch.func import functional_call, jvp, vjp

from ..policy.distributions import Distribution
from ..policy.fisher import analytic_fisher, supports_analytic_fisher


class FlatParameters:
    """Maps a flat vector to a module's named parameters (views, so gradients flow to the vector)."""

    def __init__(self, module: nn.Module):
        self.names = [name for name, _ in module.named_parameters()]
        self.shapes = [p.shape for _, p in module.named_parameters()]
        self.numels = [p.numel() for _, p in module.named_parameters()]

    def rows(self, name: str) -> torch.Tensor:
        """The positions of parameter ``name`` in the flat vector (none if the module has no such parameter)."""
        if name not in self.names:
            return torch.zeros(0, dtype=torch.long)
        i = self.names.index(name)
        start = sum(self.numels[:i])
        return torch.arange(start, start + self.numels[i])

    def unflatten(self, theta: torch.Tensor) -> dict[str, torch.Tensor]:
        return {n: t.view(s) for n, t, s in zip(self.names, theta.split(self.numels), self.shapes)}

    @staticmethod
    def flatten(module: nn.Module) -> torch.Tensor:
        return torch.cat([p.detach().reshape(-1) for p in module.parameters()])

    @staticmethod
    def assign(module: nn.Module, theta: torch.Tensor) -> None:
        torch.nn.utils.vector_to_parameters(theta.detach().clone(), module.parameters())


class Surrogate:
    """f(θ) and ∇f(θ) from a subclass's differentiable ``_loss``, each from a fresh evaluation at θ, counted
    in ``n_fun``."""

    n_fun: int = 0

    def _loss(self, theta: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def loss(self, theta: torch.Tensor) -> float:
        """f(θ) = −L(θ)."""
        self.n_fun += 1
        with torch.no_grad():
            return float(self._loss(theta))

    def loss_and_grad(self, theta: torch.Tensor) -> tuple[float, torch.Tensor]:
        """(f(θ), ∇f(θ)) from a fresh forward and backward pass at θ."""
        self.n_fun += 1
        theta = theta.detach().requires_grad_(True)
        loss = self._loss(theta)
        (grad,) = torch.autograd.grad(loss, theta)
        return float(loss.detach()), grad


class SurrogateProblem(Surrogate):
    """f, ∇f, D̄_KL and F·v for one batch.

    Args:
        policy: the policy module; its parameters are θ_old and are not changed here.
        obs, actions, advantages: the batch (advantages already normalised if wanted).
        fisher_fraction: fraction of the batch used for F·v (1.0 = all; e.g. 0.2 for a cheaper product).
        generator: RNG for the Fisher sub-sample.
        analytic: use the hand-written Fisher product when the policy supports it (default True).
        fisher_dtype: arithmetic precision of the Fisher product (default float64).
        kl_scale: a factor on the KL and its Fisher: 1/A (with A action dimensions) makes D̄_KL the mean KL
            per action dimension, which is what sb3-contrib's TRPO bounds for Box actions. 1 (default): the
            KL of the joint action distribution.
    """

    def __init__(
        self,
        policy: nn.Module,
        obs: torch.Tensor,
        actions: torch.Tensor,
        advantages: torch.Tensor,
        fisher_fraction: float = 1.0,
        generator: torch.Generator | None = None,
        analytic: bool = True,
        fisher_dtype: torch.dtype = torch.float64,
        kl_scale: float = 1.0,
    ):
        self.policy = policy
        self.dist: Distribution = policy.distribution  # type: ignore[assignment]  # an nn.Module attribute
        self.flat = FlatParameters(policy)
        self.theta_old = FlatParameters.flatten(policy)
        self.obs, self.actions, self.advantages = obs, actions, advantages
        with torch.no_grad():
            self.old_params = tuple(t.detach() for t in self._dist_params(self.theta_old, obs))
            self.old_log_prob = self.dist.log_prob(self.old_params, actions)
        n = obs.shape[0]
        if fisher_fraction < 1.0:
            m = max(1, round(fisher_fraction * n))
            self.fisher_obs = obs[torch.randperm(n, generator=generator)[:m]]
        else:
            self.fisher_obs = obs
        self.n_fun = self.n_fvp = 0
        self.analytic = analytic and supports_analytic_fisher(policy)
        self.fisher_dtype = fisher_dtype
        self.kl_scale = kl_scale
        self._last: tuple[torch.Tensor, tuple[torch.Tensor, ...]] | None = None

    def twin(self) -> SurrogateProblem:
        """The same batch, θ_old and Fisher sub-sample, with fresh counters: two solvers compared on exactly
        one problem."""
        other = copy.copy(self)  # the tensors are shared; none of them is changed in place
        other.n_fun = other.n_fvp = 0
        return other

    def _dist_params(self, theta: torch.Tensor, obs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return functional_call(self.policy, self.flat.unflatten(theta), (obs,))

    def _batch_params(self, theta: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """π_θ's distribution parameters on the batch, without autograd. Those of the last θ are kept: the
        guards, the landing and the final check ask for the KL and the ratios at the point the solver has
        just evaluated, and the forward pass is the same one (the same values, bit for bit)."""
        if self._last is not None and torch.equal(self._last[0], theta):
            return self._last[1]
        with torch.no_grad():
            params = tuple(t.detach() for t in self._dist_params(theta, self.obs))
        self._last = (theta.detach().clone(), params)
        return params

    def _loss(self, theta: torch.Tensor) -> torch.Tensor:
        params = self._dist_params(theta, self.obs)
        self._last = (theta.detach().clone(), tuple(t.detach() for t in params))
        ratio = torch.exp(self.dist.log_prob(params, self.actions) - self.old_log_prob)
        return -(ratio * self.advantages).mean()

    def kl(self, theta: torch.Tensor) -> float:
        """D̄_KL(θ) = mean KL(π_old ‖ π_θ) over the batch (times ``kl_scale``)."""
        with torch.no_grad():
            kl = self.dist.kl(self.old_params, self._batch_params(theta)).mean()
            return float(kl) * self.kl_scale

    def log_ratio(self, theta: torch.Tensor) -> torch.Tensor:
        """log π_θ(a_i|s_i) − log π_old(a_i|s_i) for every sample."""
        with torch.no_grad():
            return self.dist.log_prob(self._batch_params(theta), self.actions) - self.old_log_prob

    def entropy(self, theta: torch.Tensor) -> float:
        with torch.no_grad():
            return float(self.dist.entropy(self._batch_params(theta)).mean())

    def fisher_at(self, theta: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
        """v ↦ F(θ)·v, undamped, with the forward pass at θ cached for repeated products.

        Uses the hand-written Gauss-Newton product of :mod:`qntrpo.policy.fisher` for the tanh-MLP policies
        and ``torch.func`` (forward-mode J·v, reverse-mode Jᵀ·w) for any other policy module. With a
        ``kl_scale`` the product is that of the scaled KL's Hessian, ``kl_scale``·F.
        """
        product: Callable[[torch.Tensor], torch.Tensor]
        if self.analytic:
            inner = analytic_fisher(self.policy, theta, self.fisher_obs, self.fisher_dtype)

            def counted(v: torch.Tensor) -> torch.Tensor:
                self.n_fvp += 1
                return inner(v)

            product = counted
        else:
            product = self.fisher_autodiff(theta)
        if self.kl_scale == 1.0:
            return product
        scale = self.kl_scale
        return lambda v: scale * product(v)

    def fisher_autodiff(self, theta: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
        """v ↦ F(θ)·v by ``torch.func`` Jacobian products (any policy module), in ``fisher_dtype``: the
        parameters, the observations and the product's arithmetic in that precision, the result in θ's."""
        dtype = self.fisher_dtype
        point = theta.detach().to(dtype)
        obs = self.fisher_obs.to(dtype)
        n = obs.shape[0]

        def params_of(t: torch.Tensor) -> tuple[torch.Tensor, ...]:
            return self._dist_params(t, obs)

        outputs, pullback = vjp(params_of, point)[:2]  # no auxiliary output: (outputs, pullback)
        params = tuple(p.detach() for p in outputs)

        def product(v: torch.Tensor) -> torch.Tensor:
            self.n_fvp += 1
            tangent = jvp(params_of, (point,), (v.to(dtype),))[1]
            (out,) = pullback(self.dist.fisher_weight(params, tangent, n))
            return out.to(theta.dtype)

        return product
