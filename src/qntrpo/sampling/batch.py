"""A batch of transitions as the sampler collected it, and its flat view for the update."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Batch:
    """T steps of E environments; arrays are [T, E, ...]. Observations are normalised as the policy saw them."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    final_obs: np.ndarray  # the observation an episode ended in, where terminated | truncated (else zeros)
    last_obs: np.ndarray  # [E, D]: the observation after the last step, for bootstrapping unfinished episodes
    raw_obs: np.ndarray
    episode_returns: list[float] = field(default_factory=list)  # finished episodes, ordered by (end step, env)
    episode_lengths: list[int] = field(default_factory=list)
    episode_ends: list[tuple[int, int]] = field(default_factory=list)  # (step, env) where each episode ended
    env_seconds: float = 0.0  # wall time stepping and resetting envs (sampling minus the policy), summed over workers
    valid: np.ndarray | None = None  # [T, E]: False for the steps of dropped episodes (all True if none)
    dropped_episodes: int = 0
    dropped_reasons: list[str] = field(default_factory=list)

    @property
    def size(self) -> int:
        return self.rewards.size

    def flat(self, values: np.ndarray) -> np.ndarray:
        """``values`` of shape [T, E, ...] as one row per step, [N, ...], without the steps of dropped
        episodes: the one place where the update's view of the batch is made."""
        flat = values.reshape(self.size, *values.shape[2:])
        return flat if self.valid is None else flat[self.valid.reshape(-1)]

    @staticmethod
    def concatenate(parts: list[Batch]) -> Batch:
        """Join batches of disjoint env groups along the env axis (in group order)."""

        def cat(name: str, axis: int = 1) -> np.ndarray:
            return np.concatenate([getattr(p, name) for p in parts], axis=axis)

        ends = []
        offset = 0
        for p in parts:
            ends += [
                (t, e + offset, r, n) for (t, e), r, n in zip(p.episode_ends, p.episode_returns, p.episode_lengths)
            ]
            offset += p.rewards.shape[1]
        ends.sort()
        batch = Batch(
            obs=cat("obs"),
            actions=cat("actions"),
            rewards=cat("rewards"),
            terminated=cat("terminated"),
            truncated=cat("truncated"),
            final_obs=cat("final_obs"),
            last_obs=cat("last_obs", 0),
            raw_obs=cat("raw_obs"),
            episode_returns=[r for *_, r, _ in ends],
            episode_lengths=[n for *_, n in ends],
            episode_ends=[(t, e) for t, e, _, _ in ends],
            env_seconds=sum(p.env_seconds for p in parts),
            valid=cat("valid"),
            dropped_episodes=sum(p.dropped_episodes for p in parts),
            dropped_reasons=sorted({r for p in parts for r in p.dropped_reasons}),
        )
        return batch
