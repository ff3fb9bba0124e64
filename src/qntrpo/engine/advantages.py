"""Generalised advantage estimation (Schulman et al., 2016) over a batch of episodes that start and end
anywhere in it.

Time-limit truncations are bootstrapped from V of the observation the episode ended in, unfinished
episodes at the end of the batch from V of the next observation, terminations from 0.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ..policy.policies import DTYPE
from ..sampling.batch import Batch


def compute_gae(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    terminated: np.ndarray,
    done: np.ndarray,
    gamma: float,
    lam: float,
) -> np.ndarray:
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


def gae(batch: Batch, rewards: np.ndarray, value: nn.Module, gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """GAE(γ, λ) advantages Â and value targets Â + V, both [T, E], of ``batch`` with the rewards ``rewards``
    (the batch's own, or normalised ones) under the value function ``value``."""
    T, E, D = batch.obs.shape
    with torch.no_grad():
        stacked = np.concatenate([batch.obs.reshape(-1, D), batch.final_obs.reshape(-1, D), batch.last_obs])
        v = value(torch.as_tensor(stacked, dtype=DTYPE)).numpy()
    values = v[: T * E].reshape(T, E)
    final_values = v[T * E : 2 * T * E].reshape(T, E)
    next_values = np.concatenate([values[1:], v[2 * T * E :].reshape(1, E)])
    done = batch.terminated | batch.truncated
    next_values = np.where(done, final_values, next_values)
    advantages = compute_gae(rewards, values, next_values, batch.terminated, done, gamma, lam)
    return advantages, advantages + values
