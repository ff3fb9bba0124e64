"""Stepping a run's environments with EnvPool (``env_backend: envpool``; the ``envpool`` extra).

EnvPool steps all envs of the batch in C++ threads, without Python per step. :class:`EnvPoolSampler` keeps
what the Gymnasium sampler guarantees where EnvPool allows it:

* *Episode edges.* EnvPool resets an ended env on the step *after* the end (the action of that step is
  ignored); the sampler asks for that reset at once, stepping only the ended envs, so a batch has the
  same-step semantics of :mod:`qntrpo.sampling.gymnasium_sampler`: every transition real, the final observation kept, a
  time-limit truncation (at EnvPool's ``max_episode_steps``, 1000 for the MuJoCo tasks) bootstrapped.
* *Non-finite steps* drop their episode, as there.
* *Seeding.* Action noise comes from the same per-env streams; the envs are seeded by EnvPool from the
  run's seed, by its own rule, so the transitions are not Gymnasium's for the same seed.
* *No exact resume.* EnvPool cannot save or restore its envs' states, so a run sampled with it cannot
  continue its episodes: ``qntrpo train --resume`` refuses such a run, and a loaded model starts fresh
  episodes.

``bench/results/envpool-equivalence.md`` compares the tasks with Gymnasium's: Hopper-v5, Walker2d-v5 and
HalfCheetah-v5 are the same to 1e-5; Humanoid-v5's contact-force observations differ.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..errors import ConfigError
from .gymnasium_sampler import EnvGroup, ParallelSampler, env_streams

if TYPE_CHECKING:
    from .base import Placement, SamplerBackend


def _envpool() -> Any:
    try:
        import envpool
    except ImportError:
        raise ConfigError(
            "env_backend envpool needs EnvPool: pip install 'qntrpo[envpool]'", ("env_backend",)
        ) from None
    return envpool


def check_envpool_task(env_id: str) -> None:
    """Refuse, before any work, an env id that EnvPool does not have."""
    tasks = _envpool().list_all_envs()
    if env_id not in tasks:
        family = env_id.split("-")[0]
        close = sorted(t for t in tasks if t.split("-")[0] == family)
        hint = f"it has {', '.join(close)}" if close else "see envpool.list_all_envs()"
        raise ConfigError(
            f"env_backend envpool: EnvPool has no {env_id} ({hint}); use env_backend=gymnasium for it",
            ("env_backend",),
        )


class EnvPoolSampler(EnvGroup):
    """All ``n_envs`` envs in one EnvPool with ``n_threads`` threads (the module docstring), or the envs of
    ``indices`` only (consecutive global indices, as :func:`~qntrpo.sampling.gymnasium_sampler.env_chunks`
    gives a sampling worker): EnvPool seeds its env j with its seed + j, so a pool seeded with
    ``seed + indices[0]`` steps those envs as the whole pool would, and their action noise is drawn from the
    same streams.

    A :class:`~qntrpo.sampling.base.SamplerBackend` that cannot resume exactly: ``get_state`` returns nothing
    (no env states to save) and ``set_state`` ignores what it is given.
    """

    name: ClassVar[str] = "envpool"
    exact_resume: ClassVar[bool] = False

    @classmethod
    def check_task(cls, env_id: str) -> None:
        check_envpool_task(env_id)

    @classmethod
    def open(cls, placement: Placement) -> SamplerBackend:
        """With more than one sampling worker, an EnvPool of one thread in each worker process for its slice
        of the envs, which steps them as one pool would (the same transitions) and was as fast as one pool's
        threads or faster on the four MuJoCo tasks of ``bench/results/samplers.md``: each process runs its
        own envs' policy and bookkeeping. With one worker, one pool in this process."""
        p = placement
        if p.workers > 1 and p.n_envs > 1:
            group = functools.partial(cls, p.env_id, p.n_envs, p.seed, 1, p.action_low, p.action_high)
            return ParallelSampler(p.env_id, p.n_envs, p.seed, p.workers, group=group)
        return cls(p.env_id, p.n_envs, p.seed, p.workers, p.action_low, p.action_high)

    def __init__(
        self,
        env_id: str,
        n_envs: int,
        seed: int,
        n_threads: int,
        action_low: np.ndarray | None = None,
        action_high: np.ndarray | None = None,
        indices: list[int] | None = None,
    ):
        self.env_id, self.n_envs = env_id, n_envs
        self.indices = list(range(n_envs)) if indices is None else list(indices)
        if self.indices != list(range(self.indices[0], self.indices[0] + len(self.indices))):
            raise ValueError(f"an EnvPool holds consecutive envs, not {self.indices}")
        self.action_low, self.action_high = action_low, action_high
        self.pool = _envpool().make_gymnasium(
            env_id, num_envs=len(self.indices), num_threads=n_threads, seed=seed + self.indices[0]
        )
        self.envs: list[Any] = []
        self.reset(seed, n_envs)

    def reset(self, seed: int, n_envs: int) -> None:
        rngs = env_streams(seed, n_envs)[1]
        self.rngs = [rngs[i] for i in self.indices]
        obs, info = self.pool.reset()
        self._obs = self._ordered(np.asarray(obs, dtype=np.float64), info)
        self._ep_return = np.zeros(len(self.indices))
        self._ep_length = np.zeros(len(self.indices), dtype=np.int64)

    @staticmethod
    def _ordered(values: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """``values`` in env order (EnvPool returns the envs in the order it finished them)."""
        out = np.empty_like(values)
        out[np.asarray(info["env_id"])] = values
        return out

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        obs, reward, term, trunc, info = self.pool.step(np.asarray(actions), np.arange(len(self.indices)))
        obs = self._ordered(np.asarray(obs, dtype=np.float64), info)
        reward, term, trunc = (self._ordered(np.asarray(x), info) for x in (reward, term, trunc))
        reward = reward.astype(np.float64)
        term, trunc = term.astype(bool), trunc.astype(bool)
        broken = ~(np.isfinite(reward) & np.isfinite(obs).all(axis=1))
        ended = term | trunc | broken
        ends_in = np.where(ended[:, None], obs, 0.0)
        if ended.any():  # EnvPool's reset of these would come with the next step: take it now
            ids = np.flatnonzero(ended)
            first, _, _, _, reset_info = self.pool.step(np.zeros_like(np.asarray(actions)[ids]), ids)
            obs[np.asarray(reset_info["env_id"])] = np.asarray(first, dtype=np.float64)
        return obs, reward, term, trunc, broken, ends_in

    def get_state(self) -> list[dict]:
        return []

    def set_state(self, states: list[dict]) -> None:
        pass

    def close(self) -> None:
        self.pool.close()
