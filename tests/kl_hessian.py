"""The reference Fisher-vector product of the tests: the Hessian of the batch-mean KL by double
back-propagation, from a problem's public parts (its policy, flat parameters, distribution and Fisher
sample). At θ = θ_old it is F(θ_old)·v, which the analytic and ``torch.func`` products must equal."""

from collections.abc import Callable

import torch
from torch.func import functional_call


def kl_hessian_product(problem, theta: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
    """v ↦ ∇²D̄_KL(θ)·v, D̄_KL(θ') = mean KL(π_θ ‖ π_θ') over ``problem.fisher_obs``, by double back-propagation."""
    theta = theta.detach().requires_grad_(True)
    obs = problem.fisher_obs

    def params(t: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return functional_call(problem.policy, problem.flat.unflatten(t), (obs,))

    with torch.no_grad():
        anchor = tuple(p.detach() for p in params(theta))
    kl = problem.dist.kl(anchor, params(theta)).mean()
    (grad,) = torch.autograd.grad(kl, theta, create_graph=True)

    def product(v: torch.Tensor) -> torch.Tensor:
        (hv,) = torch.autograd.grad(grad @ v, theta, retain_graph=True)
        return hv

    return product
