"""The observation spaces the engine takes, and the one flat vector every part of it holds.

An observation of any supported space becomes one float64 vector at the environment's boundary
(:meth:`ObservationLayout.flatten`, Gymnasium's :func:`gymnasium.spaces.flatten` order), so that the sampler,
the normaliser, the batch, checkpoints and exact resume are the same for every space. What the vector holds
is described by the layout: which stretches are images (a 3-D ``uint8`` or ``bool`` Box, stored
height × width × channels or channels × height × width), scaled to [0, 1] rather than running-normalised,
and read by a convolutional encoder (:mod:`qntrpo.policy.policies`); everything else (1-D Boxes, the entries of
a ``Dict``, one-hot ``Discrete`` and ``MultiDiscrete`` entries, ``MultiBinary`` bits) is running-normalised and
read by the MLP.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np


@dataclass(frozen=True)
class ImagePart:
    """One image of the flat observation: ``size`` entries from ``offset``, stored as ``stored`` (HWC if
    ``channels_last``, else CHW), each multiplied by ``scale`` (1/255 for uint8, 1 for bool)."""

    offset: int
    stored: tuple[int, int, int]
    channels_last: bool
    scale: float

    @property
    def size(self) -> int:
        return int(np.prod(self.stored))

    @property
    def chw(self) -> tuple[int, int, int]:
        """Channels, height, width: the shape a convolution reads."""
        if self.channels_last:
            h, w, c = self.stored
            return c, h, w
        return self.stored


def is_image(space: gym.Space[Any]) -> bool:
    """A 3-D Box of ``uint8`` pixels or ``bool`` planes (MinAtar's): what the convolutional encoder reads."""
    return isinstance(space, gym.spaces.Box) and len(space.shape) == 3 and space.dtype in (np.uint8, np.bool_)


def channels_last(shape: tuple[int, ...]) -> bool:
    """HWC unless the first axis is the short one (CHW, as PyTorch and SB3's transposed images store it)."""
    return not (shape[0] <= 4 < shape[-1])


def unsupported_observation(space: gym.Space[Any]) -> str | None:
    """Why the engine cannot read observations of ``space``, or None if it can."""
    if isinstance(space, gym.spaces.Box):
        numeric = np.issubdtype(space.dtype, np.number) or space.dtype == np.bool_
        return None if numeric else f"a Box of {space.dtype}"
    if isinstance(space, (gym.spaces.Discrete, gym.spaces.MultiBinary)):
        return None
    if isinstance(space, gym.spaces.MultiDiscrete):
        return None if space.nvec.ndim == 1 else "a MultiDiscrete with more than one axis"
    if isinstance(space, gym.spaces.Dict):
        for key, sub in space.spaces.items():
            if isinstance(sub, gym.spaces.Dict):
                return f"a Dict nested in a Dict (at key {key!r})"
            problem = unsupported_observation(sub)
            if problem is not None:
                return f"{problem} at key {key!r}"
        return None
    return f"{type(space).__name__}"


class ObservationLayout:
    """Where each part of an observation space lies in the flat vector (module docstring)."""

    def __init__(self, space: gym.Space[Any]):
        self.space = space
        self.plain_box = isinstance(space, gym.spaces.Box) and len(space.shape) == 1 and not is_image(space)
        self.dim = int(gym.spaces.flatdim(space))
        parts = list(space.spaces.values()) if isinstance(space, gym.spaces.Dict) else [space]
        images, offset = [], 0
        for part in parts:
            if is_image(part):
                scale = 1.0 / 255.0 if part.dtype == np.uint8 else 1.0
                assert isinstance(part, gym.spaces.Box)
                h, w, c = (int(n) for n in part.shape)
                images.append(ImagePart(offset, (h, w, c), channels_last((h, w, c)), scale))
            offset += int(gym.spaces.flatdim(part))
        self.images: tuple[ImagePart, ...] = tuple(images)
        self.scale = np.ones(self.dim)  # the fixed scale of each entry; running normalisation where it is NaN
        self.scale[:] = np.nan
        for image in self.images:
            self.scale[image.offset : image.offset + image.size] = image.scale

    def flatten(self, obs: Any) -> np.ndarray:
        """One observation as the flat float64 vector."""
        if self.plain_box:
            return np.asarray(obs, dtype=np.float64)
        return np.asarray(gym.spaces.flatten(self.space, obs), dtype=np.float64)

    def is_single(self, obs: Any) -> bool:
        """Whether ``obs`` is one observation rather than a batch of them."""
        if isinstance(self.space, gym.spaces.Dict):
            key, sub = next(iter(self.space.spaces.items()))
            return np.shape(obs[key]) == sub.shape
        return np.shape(obs) == self.space.shape

    def flatten_many(self, obs: Any) -> np.ndarray:
        """Observations given by a user, one or a batch (a vector's [D] or [N, D], an image's [H, W, C] or
        [N, H, W, C], a Dict of such), as rows [N, D]."""
        if self.is_single(obs):
            return self.flatten(obs)[None]
        if self.plain_box:
            return np.asarray(obs, dtype=np.float64).reshape(-1, self.dim)
        if isinstance(self.space, gym.spaces.Dict):
            keys = list(self.space.spaces)
            return np.stack([self.flatten({k: obs[k][i] for k in keys}) for i in range(len(obs[keys[0]]))])
        return np.stack([self.flatten(o) for o in obs])

    @property
    def has_images(self) -> bool:
        return bool(self.images)
