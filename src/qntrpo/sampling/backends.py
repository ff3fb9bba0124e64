"""The choice of a run's sampler from its settings (:func:`backend_for`, the first matching row of the
table):

| backend | chosen when | exact resume | seeding |
|---|---|---|---|
| ``envpool`` | ``env_backend="envpool"`` | no | EnvPool's own rule, from the seed |
| ``ray`` | ``ray_address`` is set | yes | env i from stream i of the seed |
| ``processes`` | more than one sampling worker | yes | the same: in-process's transitions |
| ``in-process`` | otherwise | yes | env i from stream i of the seed |

With several sampling workers the ``envpool`` backend puts an EnvPool in each worker process, for its slice
of the envs (the same transitions as one pool). Each backend implements
:class:`~qntrpo.sampling.base.SamplerBackend`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from .base import SamplerBackend
from .envpool_sampler import EnvPoolSampler
from .gymnasium_sampler import ParallelSampler, Sampler
from .ray_sampler import RaySampler

if TYPE_CHECKING:
    from ..settings.config import CommonConfig


def backend_for(config: CommonConfig) -> type[SamplerBackend]:
    """The backend the table of the module docstring chooses for ``config``."""
    table: tuple[tuple[Callable[[CommonConfig], bool], type[SamplerBackend]], ...] = (
        (lambda c: c.env_backend == "envpool", EnvPoolSampler),
        (lambda c: c.ray_address is not None, RaySampler),
        (lambda c: c.sampling_workers() > 1, ParallelSampler),
        (lambda c: True, Sampler),
    )
    return next(backend for chosen, backend in table if chosen(config))
