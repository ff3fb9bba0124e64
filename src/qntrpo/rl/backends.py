"""Where a run's environments are stepped: one protocol every sampler implements (:class:`SamplerBackend`),
and the table that chooses one from a run's settings (:func:`backend_for`, first matching row):

| backend | chosen when | exact resume | seeding |
|---|---|---|---|
| ``envpool`` | ``env_backend="envpool"`` | no | EnvPool's own rule, from the seed |
| ``ray`` | ``ray_address`` is set | yes | env i from stream i of the seed |
| ``processes`` | more than one sampling worker | yes | the same: in-process's transitions |
| ``in-process`` | otherwise | yes | env i from stream i of the seed |

With several sampling workers the ``envpool`` backend puts an EnvPool in each worker process, for its slice
of the envs (the same transitions as one pool). A backend states its own rules: whether it can save its
envs' states for an exact resume (``exact_resume``; ``qntrpo train --resume`` refuses a run whose backend
cannot), and which env ids it takes (``check_task``, before any work). The training loop only opens one
(``open``), collects segments, saves and restores its state and closes it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Protocol

import numpy as np

if TYPE_CHECKING:
    from .batch import Batch
    from .config import CommonConfig
    from .normalizers import RunningMeanStd
    from .sampler import BehaviourPolicy


@dataclass(frozen=True)
class Placement:
    """What a backend is opened with: the envs, their seed, the sampling workers and where they run."""

    env_id: str
    n_envs: int
    seed: int
    workers: int
    action_low: np.ndarray | None
    action_high: np.ndarray | None
    time_physics: bool
    ray_address: str | None


class SamplerBackend(Protocol):
    """A sampler: ``n_envs`` envs stepped with the behaviour policy, wherever they run."""

    name: ClassVar[str]
    exact_resume: ClassVar[bool]

    @classmethod
    def check_task(cls, env_id: str) -> None:
        """Refuse, as bad input, an env id this backend cannot step."""

    @classmethod
    def open(cls, placement: Placement) -> SamplerBackend:
        """The backend's sampler for ``placement``, its envs reset from the seed."""

    def collect(self, policy: BehaviourPolicy, normalizer: RunningMeanStd, steps_per_env: int) -> Batch:
        """``steps_per_env`` steps of every env; the normaliser is applied, not updated."""

    def get_state(self) -> list[dict]:
        """What continues every env's episode exactly (empty where the backend cannot save it)."""

    def set_state(self, states: list[dict]) -> None:
        """Continue the episodes :meth:`get_state` saved."""

    def close(self) -> None:
        """Stop the envs and whatever steps them."""


def backend_for(config: CommonConfig) -> type[SamplerBackend]:
    """The backend the table of the module docstring chooses for ``config``."""
    from .envpool_sampler import EnvPoolSampler
    from .ray_sampler import RaySampler
    from .sampler import ParallelSampler, Sampler

    table: tuple[tuple[Callable[[CommonConfig], bool], type[SamplerBackend]], ...] = (
        (lambda c: c.env_backend == "envpool", EnvPoolSampler),
        (lambda c: c.ray_address is not None, RaySampler),
        (lambda c: c.sampling_workers() > 1, ParallelSampler),
        (lambda c: True, Sampler),
    )
    return next(backend for chosen, backend in table if chosen(config))
