"""The running observation normaliser (by the observations' running mean and variance).

Both carry their statistics in :meth:`state_dict` (NumPy arrays and floats), saved in every checkpoint.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class RunningMeanStd:
    """Running mean and variance over batches (Chan et al.'s parallel update), for observation normalisation."""

    def __init__(self, dim: int, clip: float = 5.0, epsilon: float = 1e-8):
        self.mean = np.zeros(dim)
        self.var = np.ones(dim)
        self.count = 1e-4
        self.clip, self.epsilon = clip, epsilon

    def update(self, x: np.ndarray) -> None:
        x = x.reshape(-1, self.mean.shape[0])
        batch_mean, batch_var, n = x.mean(0), x.var(0), x.shape[0]
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return np.clip((x - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip, self.clip)

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count, "clip": self.clip}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.mean, self.var = np.asarray(state["mean"], float).copy(), np.asarray(state["var"], float).copy()
        self.count, self.clip = float(state["count"]), float(state["clip"])


class IdentityNormalizer(RunningMeanStd):
    """Leaves observations as they are (``normalize_obs=False``)."""

    def update(self, x: np.ndarray) -> None:
        pass

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=np.float64)
