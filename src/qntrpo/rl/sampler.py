"""Collecting batches: observation normalisation, vectorised environments, episode bookkeeping.

Episodes run on a :class:`gymnasium.vector.SyncVectorEnv` in ``SAME_STEP`` autoreset mode, chosen on
purpose: an env that ends at step t is reset within that same step, so every transition in a batch is a
real one (no reset-only step to mask out), and the observation the episode ended in arrives in
``infos["final_obs"]``. That final observation is what a time-limit truncation is bootstrapped from; a
termination is not bootstrapped. Episodes carry over from one batch to the next.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from .envs import make_env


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

    def state_dict(self) -> dict:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count, "clip": self.clip}

    def load_state_dict(self, state: dict) -> None:
        self.mean, self.var = np.asarray(state["mean"], float).copy(), np.asarray(state["var"], float).copy()
        self.count, self.clip = float(state["count"]), float(state["clip"])


class IdentityNormalizer(RunningMeanStd):
    """Leaves observations as they are (``normalize_obs=False``)."""

    def update(self, x: np.ndarray) -> None:
        pass

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=np.float64)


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
    episode_returns: list[float] = field(default_factory=list)
    episode_lengths: list[int] = field(default_factory=list)

    @property
    def size(self) -> int:
        return self.rewards.size


ActFn = Callable[[np.ndarray], np.ndarray]


class Sampler:
    """Steps ``n_envs`` copies of an environment with a policy and returns :class:`Batch` es.

    Args:
        env_id: a Gymnasium id.
        n_envs: number of environments.
        seed: seeds the environments (env i is reset with a seed drawn from ``SeedSequence(seed)``).
        normalizer: observation normaliser, applied before the policy sees an observation.
        action_low, action_high: Box action bounds; sampled actions are clipped to them for the env only.
    """

    def __init__(self, env_id: str, n_envs: int, seed: int, normalizer: RunningMeanStd,
                 action_low: np.ndarray | None = None, action_high: np.ndarray | None = None):
        self.env_id, self.n_envs, self.normalizer = env_id, n_envs, normalizer
        self.action_low, self.action_high = action_low, action_high
        self.envs = SyncVectorEnv([lambda: make_env(env_id) for _ in range(n_envs)],
                                  autoreset_mode=AutoresetMode.SAME_STEP)
        self.reset(seed)

    def reset(self, seed: int) -> None:
        """Start fresh episodes in every env, seeded from ``seed``."""
        env_seeds = np.random.SeedSequence(seed).generate_state(self.n_envs).tolist()
        self._obs, _ = self.envs.reset(seed=env_seeds)
        self.envs.action_space.seed(seed)
        self._ep_return = np.zeros(self.n_envs)
        self._ep_length = np.zeros(self.n_envs, dtype=np.int64)

    def collect(self, act: ActFn, steps_per_env: int) -> Batch:
        """Run ``steps_per_env`` vector steps with ``act`` (normalised obs [E, D] → actions [E, ...])."""
        T, E = steps_per_env, self.n_envs
        dim = self._obs.shape[1]
        raw_obs = np.empty((T, E, dim))
        obs = np.empty((T, E, dim))
        final_obs = np.zeros((T, E, dim))
        rewards = np.empty((T, E))
        terminated = np.zeros((T, E), dtype=bool)
        truncated = np.zeros((T, E), dtype=bool)
        actions = None
        returns, lengths = [], []
        for t in range(T):
            raw_obs[t] = self._obs
            obs[t] = self.normalizer.normalize(self._obs)
            action = act(obs[t])
            if actions is None:
                actions = np.empty((T, *action.shape), dtype=action.dtype)
            actions[t] = action
            env_action = action if self.action_low is None else np.clip(action, self.action_low, self.action_high)
            self._obs, reward, term, trunc, infos = self.envs.step(env_action)
            rewards[t], terminated[t], truncated[t] = reward, term, trunc
            self._ep_return += reward
            self._ep_length += 1
            done = term | trunc
            if done.any():
                for i in np.flatnonzero(done):
                    final_obs[t, i] = self.normalizer.normalize(infos["final_obs"][i])
                    returns.append(float(self._ep_return[i]))
                    lengths.append(int(self._ep_length[i]))
                self._ep_return[done] = 0.0
                self._ep_length[done] = 0
        return Batch(obs=obs, actions=actions, rewards=rewards, terminated=terminated, truncated=truncated,
                     final_obs=final_obs, last_obs=self.normalizer.normalize(self._obs), raw_obs=raw_obs,
                     episode_returns=returns, episode_lengths=lengths)

    def close(self) -> None:
        self.envs.close()


def compute_gae(rewards: np.ndarray, values: np.ndarray, next_values: np.ndarray, terminated: np.ndarray,
                done: np.ndarray, gamma: float, lam: float) -> np.ndarray:
    """Generalised advantage estimates, [T, E].

    ``values[t]`` = V(s_t); ``next_values[t]`` = V(s_{t+1}) of the same episode — for a truncated episode
    the value of its final observation, for the last step of the batch the value of the next observation.
    The TD error is δ_t = r_t + γ(1 − terminated_t)·next_values[t] − values[t], and the recursion
    A_t = δ_t + γλ(1 − done_t)·A_{t+1} stops at every episode end (done = terminated | truncated).
    """
    T = rewards.shape[0]
    adv = np.zeros_like(rewards)
    last = np.zeros(rewards.shape[1])
    for t in reversed(range(T)):
        delta = rewards[t] + gamma * (1.0 - terminated[t]) * next_values[t] - values[t]
        last = delta + gamma * lam * (1.0 - done[t]) * last
        adv[t] = last
    return adv
