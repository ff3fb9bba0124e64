"""The interface of a sampler, where a run's environments are stepped: what a backend is opened with
(:class:`Placement`) and the protocol every sampler implements (:class:`SamplerBackend`);
:func:`qntrpo.sampling.backends.backend_for` chooses one from a run's settings.

A backend states its own rules: whether it can save its envs' states for an exact resume
(``exact_resume``; ``qntrpo train --resume`` refuses a run whose backend cannot), and which env ids it
takes (``check_task``, before any work). The training loop only opens one (``open``), collects segments,
saves and restores its state and closes it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Protocol

import numpy as np

if TYPE_CHECKING:
    from ..policy.behaviour import BehaviourPolicy
    from ..policy.normalizers import RunningMeanStd
    from .batch import Batch


@dataclass(frozen=True)
class Placement:
    """What a backend is opened with: the envs, their seed, the sampling workers and where they run."""

    env_id: str
    n_envs: int
    seed: int
    workers: int
    action_low: np.ndarray | None
    action_high: np.ndarray | None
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
