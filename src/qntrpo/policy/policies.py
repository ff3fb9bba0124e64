"""Policy and value networks: 64-64 tanh MLPs, as in the paper and the authors' code, behind a
convolutional encoder where the observation holds images (:class:`Encoder`)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import torch
from torch import nn

from .distributions import Categorical, DiagGaussian, Distribution
from .spaces import ImagePart, ObservationLayout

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


def cnn(part: ImagePart) -> tuple[nn.Sequential, int]:
    """A convolutional encoder of one image and the length of its features.

    Images of 36 pixels a side or more get the Nature-DQN network SB3's ``CnnPolicy`` uses (32 8×8 filters at
    stride 4, 64 4×4 at stride 2, 64 3×3, then 512 ReLU units); smaller ones, such as MinAtar's 10×10, one
    layer of 16 3×3 filters, as MinAtar's own baselines use. Orthogonal initialisation with gain √2, as SB3's.
    """
    channels, height, width = part.chw
    layers: list[nn.Module]
    if min(height, width) >= 36:
        layers = [
            nn.Conv2d(channels, 32, 8, stride=4, dtype=DTYPE), nn.ReLU(),
            nn.Conv2d(32, 64, 4, stride=2, dtype=DTYPE), nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=1, dtype=DTYPE), nn.ReLU(), nn.Flatten(),
        ]  # fmt: skip
    else:
        layers = [nn.Conv2d(channels, 16, 3, stride=1, dtype=DTYPE), nn.ReLU(), nn.Flatten()]
    net = nn.Sequential(*layers)
    with torch.no_grad():
        flat = int(net(torch.zeros(1, channels, height, width, dtype=DTYPE)).shape[-1])
    if min(height, width) >= 36:
        net.append(nn.Linear(flat, 512, dtype=DTYPE))
        net.append(nn.ReLU())
        flat = 512
    for m in net:
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            nn.init.orthogonal_(m.weight, gain=2**0.5)
            nn.init.zeros_(m.bias)  # type: ignore[arg-type]  # both layer kinds have a bias here
    return net, flat


class Encoder(nn.Module):
    """The flat observation (:class:`~qntrpo.policy.spaces.ObservationLayout`) as features: each image through
    its own :func:`cnn`, the other entries as they are, concatenated (images first, in the layout's order)."""

    def __init__(self, layout: ObservationLayout):
        super().__init__()
        self.parts = layout.images
        nets = [cnn(part) for part in self.parts]
        self.cnns = nn.ModuleList([net for net, _ in nets])
        keep = torch.ones(layout.dim, dtype=torch.bool)
        for part in self.parts:
            keep[part.offset : part.offset + part.size] = False
        self.rest: torch.Tensor
        self.register_buffer("rest", torch.nonzero(keep).flatten(), persistent=False)
        self.out_dim = sum(n for _, n in nets) + int(keep.sum())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        features = []
        for part, net in zip(self.parts, self.cnns):
            image = obs[:, part.offset : part.offset + part.size].reshape(-1, *part.stored)
            if part.channels_last:
                image = image.permute(0, 3, 1, 2)
            features.append(net(image))
        if self.rest.numel():
            features.append(obs.index_select(1, self.rest))
        return torch.cat(features, -1)


def encoder_for(layout: ObservationLayout | None) -> Encoder | None:
    """An :class:`Encoder` where the observation holds images; None (the MLP reads it whole) otherwise."""
    return Encoder(layout) if layout is not None and layout.has_images else None


class GaussianPolicy(nn.Module):
    """Diagonal Gaussian with an MLP mean (head scaled by ``head_gain``, 0.1) and a state-independent log-std
    (init 0); an ``encoder``, if given, reads the observation first."""

    distribution = DiagGaussian
    discrete = False

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int] = (64, 64),
        head_gain: float = 0.1,
        encoder: Encoder | None = None,
    ):
        super().__init__()
        self.encoder = encoder
        self.mean = mlp([obs_dim if encoder is None else encoder.out_dim, *hidden, act_dim], out_gain=head_gain)
        self.log_std = nn.Parameter(torch.zeros(act_dim, dtype=DTYPE))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        features = obs if self.encoder is None else self.encoder(obs)
        return self.mean(features), self.log_std


class CategoricalPolicy(nn.Module):
    """Softmax over MLP logits (head scaled by ``head_gain``, 0.01, so the initial policy is near uniform);
    with another ``distribution`` over the same logits (:class:`~qntrpo.policy.distributions.MultiCategorical`,
    :class:`~qntrpo.policy.distributions.Bernoulli`) for MultiDiscrete and MultiBinary actions. An ``encoder``,
    if given, reads the observation first."""

    distribution: Distribution = Categorical
    discrete = True

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        hidden: Sequence[int] = (64, 64),
        head_gain: float = 0.01,
        encoder: Encoder | None = None,
        distribution: Distribution | None = None,
    ):
        super().__init__()
        self.encoder = encoder
        if distribution is not None:
            self.distribution = distribution
        self.logits = mlp([obs_dim if encoder is None else encoder.out_dim, *hidden, n_actions], out_gain=head_gain)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor]:
        features = obs if self.encoder is None else self.encoder(obs)
        return (self.logits(features),)


class ValueFunction(nn.Module):
    """State-value MLP V(s), behind its own ``encoder`` if given."""

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (64, 64), encoder: Encoder | None = None):
        super().__init__()
        self.encoder = encoder
        self.net = mlp([obs_dim if encoder is None else encoder.out_dim, *hidden, 1], out_gain=1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """V(s) in ``obs``'s dtype, computed in the network's own (float32 if its parameters are)."""
        dtype = next(self.net.parameters()).dtype
        x = obs.to(dtype)
        if self.encoder is not None:
            x = self.encoder(x)
        return self.net(x).squeeze(-1).to(obs.dtype)
