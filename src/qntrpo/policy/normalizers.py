"""Running normalisers: of observations (:class:`RunningMeanStd`, by their running mean and variance) and
of rewards (:class:`ReturnNormalizer`, by the running standard deviation of the discounted return, as
``VecNormalize(norm_reward=True)`` does).

Both carry their statistics in :meth:`state_dict` (NumPy arrays and floats), saved in every checkpoint.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class RunningMeanStd:
    """Running mean and variance over batches (Chan et al.'s parallel update), for observation normalisation.

    ``fixed``, if given, is a scale per entry: where it is not NaN (an image's pixels), the entry is
    multiplied by it instead of normalised by the running statistics.
    """

    def __init__(self, dim: int, clip: float = 5.0, epsilon: float = 1e-8, fixed: np.ndarray | None = None):
        self.mean = np.zeros(dim)
        self.var = np.ones(dim)
        self.count = 1e-4
        self.clip, self.epsilon = clip, epsilon
        self.fixed_at: np.ndarray | None = None
        if fixed is not None and not np.isnan(fixed).all():
            self.fixed_at = np.flatnonzero(~np.isnan(fixed))
            self.fixed_scale = fixed[self.fixed_at]

    def _scaled(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out`` with the fixed entries set to those of ``x`` times their scale."""
        if self.fixed_at is not None:
            out[..., self.fixed_at] = x[..., self.fixed_at] * self.fixed_scale
        return out

    def update(self, x: np.ndarray) -> None:
        x = x.reshape(-1, self.mean.shape[0])
        batch_mean, batch_var, n = x.mean(0), x.var(0), x.shape[0]
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return self._scaled(x, np.clip((x - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip, self.clip))

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count, "clip": self.clip}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.mean, self.var = np.asarray(state["mean"], float).copy(), np.asarray(state["var"], float).copy()
        self.count, self.clip = float(state["count"]), float(state["clip"])


class IdentityNormalizer(RunningMeanStd):
    """Leaves observations as they are (``normalize_obs=False``), but for the ``fixed`` scale of images."""

    def update(self, x: np.ndarray) -> None:
        pass

    def normalize(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        return x if self.fixed_at is None else self._scaled(x, x.copy())


class ReturnNormalizer:
    """Rewards divided by a running estimate of the standard deviation of the discounted return, then
    clipped to ±``clip``: exactly what Stable-Baselines3's ``VecNormalize(norm_reward=True)`` does, step by
    step. Per env, R ← γR + r; the running variance of R over all envs and steps so far is updated with
    each step's R (the same parallel update as :class:`RunningMeanStd`), the step's reward is scaled by
    1/√(var + ε), and R restarts at 0 where an episode ends. R carries over from one batch to the next.
    """

    def __init__(self, n_envs: int, gamma: float, clip: float = 10.0, epsilon: float = 1e-8):
        self.gamma, self.clip, self.epsilon = gamma, clip, epsilon
        self.returns = np.zeros(n_envs)
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def __call__(self, rewards: np.ndarray, done: np.ndarray) -> np.ndarray:
        """The normalised rewards of a batch, [T, E] (``done`` = terminated | truncated), updating the statistics."""
        out = np.empty_like(rewards)
        for t in range(rewards.shape[0]):
            self.returns = self.returns * self.gamma + rewards[t]
            self._update(self.returns)
            out[t] = np.clip(rewards[t] / np.sqrt(self.var + self.epsilon), -self.clip, self.clip)
            self.returns[done[t]] = 0.0
        return out

    def _update(self, x: np.ndarray) -> None:
        batch_mean, batch_var, n = float(x.mean()), float(x.var()), x.size
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean += delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def state_dict(self) -> dict[str, Any]:
        return {"returns": self.returns.copy(), "mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.returns = np.asarray(state["returns"], dtype=np.float64).copy()
        self.mean, self.var, self.count = float(state["mean"]), float(state["var"]), float(state["count"])
