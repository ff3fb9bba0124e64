"""Analytic Fisher-vector products for the MLP policies, without automatic differentiation.

The Fisher of a policy whose distribution parameters φ(s; θ) are an MLP output is the Gauss-Newton form
F = mean_s J(s)ᵀ M(s) J(s), J = ∂φ/∂θ. For a tanh MLP with layers z_l = h_{l−1}W_lᵀ + b_l,
h_l = tanh(z_l) (the last layer linear), and activations h_l cached at θ:

* forward (J v), tangents (dW_l, db_l):  dz_l = dh_{l−1}W_lᵀ + h_{l−1}dW_lᵀ + db_l,  dh_l = (1 − h_l²)⊙dz_l;
* backward (Jᵀ w), cotangent w on the output:  ∂W_l = g_lᵀh_{l−1},  ∂b_l = Σ g_l,
  g_{l−1} = (g_l W_l)⊙(1 − h_{l−1}²).

With ReLU layers, h_l = max(z_l, 0), the derivative (1 − h_l² for tanh) is the indicator h_l > 0. M is diag(1/σ²) on
a Gaussian's mean and 2 on each log σ (a state-independent parameter, so its block is 2·I), and
diag(p) − ppᵀ on a softmax's logits.

A product costs four matrix products per layer, with none of autograd's bookkeeping. :func:`mlp_fisher`
computes it for any parameter layout: :func:`analytic_fisher` for this library's policies (equal to the
``torch.func`` product of :meth:`qntrpo.engine.objective.SurrogateProblem.fisher_at`) and
``qntrpo.integrations.sb3`` for Stable-Baselines3's MLP policies (equal to its double back-propagation; both tested).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from .distributions import Categorical, DiagGaussian
from .policies import CategoricalPolicy, GaussianPolicy

ACTIVATIONS = {nn.Tanh: "tanh", nn.ReLU: "relu"}  # the hidden layers' nonlinearities mlp_fisher takes


def supports_analytic_fisher(policy: nn.Module) -> bool:
    """Whether :func:`analytic_fisher` computes ``policy``'s Fisher: a tanh MLP with a Gaussian or one
    softmax, without an encoder (any other policy takes ``torch.func``'s products)."""
    net = policy.mean if isinstance(policy, GaussianPolicy) else getattr(policy, "logits", None)
    if not isinstance(policy, (GaussianPolicy, CategoricalPolicy)) or not isinstance(net, nn.Sequential):
        return False
    if policy.encoder is not None or policy.distribution not in (DiagGaussian, Categorical):
        return False
    return all(isinstance(m, (nn.Linear, nn.Tanh)) for m in net)


def analytic_fisher(
    policy: nn.Module, theta: torch.Tensor, obs: torch.Tensor, dtype: torch.dtype = torch.float64
) -> Callable[[torch.Tensor], torch.Tensor]:
    """v ↦ F(θ)·v over ``obs`` (undamped), for a :class:`GaussianPolicy` or :class:`CategoricalPolicy`.

    ``dtype`` is the precision of the products' arithmetic (activations cached in it); v and the result
    keep θ's dtype. float32 halves the cost; ``tests/test_rl.py`` bounds what it changes in a policy step.
    """
    gaussian = isinstance(policy, GaussianPolicy)
    names = [name for name, _ in policy.named_parameters()]
    layer_idx = [i for i, name in enumerate(names) if name != "log_std"]  # (weight, bias) pairs in order
    layers = [(layer_idx[2 * l], layer_idx[2 * l + 1]) for l in range(len(layer_idx) // 2)]
    shapes = [p.shape for p in policy.parameters()]
    std_idx = names.index("log_std") if gaussian else None
    return mlp_fisher(theta, shapes, layers, std_idx, obs, dtype, "tanh")


def mlp_fisher(
    theta: torch.Tensor,
    shapes: list[torch.Size],
    layers: list[tuple[int, int]],
    std_index: int | None,
    obs: torch.Tensor,
    dtype: torch.dtype = torch.float64,
    activation: str = "tanh",
) -> Callable[[torch.Tensor], torch.Tensor]:
    """v ↦ F(θ)·v over ``obs`` (undamped) of an MLP's Gaussian (``std_index`` given) or softmax.

    θ is a flat vector of pieces of the given ``shapes``; ``layers`` are the (weight, bias) pieces of each
    linear layer, input first, with ``activation`` ("tanh" or "relu") after every layer but the last, whose
    output is the Gaussian's mean or the logits. ``std_index`` is the piece holding the Gaussian's log σ
    (one per action dimension, the same in every state); every piece is in ``layers`` or is log σ. The
    KL is summed over action dimensions and averaged over ``obs``. v and the result keep θ's dtype; the
    arithmetic is in ``dtype``.
    """
    if activation not in ACTIVATIONS.values():
        raise ValueError(f"activation {activation!r}: mlp_fisher takes one of {sorted(ACTIVATIONS.values())}")
    out_dtype = theta.dtype
    theta, obs = theta.to(dtype), obs.to(dtype)
    sizes = [int(torch.Size(s).numel()) for s in shapes]
    pieces = [t.view(s) for t, s in zip(theta.detach().split(sizes), shapes)]
    n_layers = len(layers)
    weights = [pieces[w] for w, _ in layers]
    biases = [pieces[b] for _, b in layers]
    hidden = torch.tanh if activation == "tanh" else torch.relu

    # Cache the activations h_0 … h_{L−1} and the output at θ.
    hs = [obs]
    for l, w in enumerate(weights):
        z = torch.addmm(biases[l], hs[-1], w.T)
        hs.append(hidden(z) if l < n_layers - 1 else z)
    out = hs.pop()
    if activation == "tanh":
        derivs = [1.0 - h * h for h in hs[1:]]  # tanh' at each hidden layer
    else:
        derivs = [(h > 0).to(dtype) for h in hs[1:]]
    n = obs.shape[0]
    # M's factor: 1/σ² per action dimension (Gaussian mean) or the softmax probabilities (categorical).
    out_weight = torch.exp(-2.0 * pieces[std_index]) / n if std_index is not None else torch.softmax(out, -1)
    gaussian = std_index is not None

    def product(v: torch.Tensor) -> torch.Tensor:
        vs = [t.view(s) for t, s in zip(v.to(dtype).split(sizes), shapes)]
        dh = torch.empty(0)
        for l, w in enumerate(weights):
            dz = torch.addmm(vs[layers[l][1]], hs[l], vs[layers[l][0]].T)
            if l > 0:
                dz = dz.addmm_(dh, w.T)
            dh = dz * derivs[l] if l < n_layers - 1 else dz
        if gaussian:
            g = dh * out_weight
        else:
            pd = out_weight * dh
            g = (pd - out_weight * pd.sum(-1, keepdim=True)) / n
        grads: list[torch.Tensor] = [None] * len(pieces)  # type: ignore[list-item]
        for l in reversed(range(n_layers)):
            grads[layers[l][0]] = g.T @ hs[l]
            grads[layers[l][1]] = g.sum(0)
            if l > 0:
                g = (g @ weights[l]) * derivs[l - 1]
        if std_index is not None:
            grads[std_index] = 2.0 * vs[std_index]
        return torch.cat([t.reshape(-1) for t in grads]).to(out_dtype)

    return product
