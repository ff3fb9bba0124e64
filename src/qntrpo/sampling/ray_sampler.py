"""Sampling one run's environments on the actors of a Ray cluster (``ray_address``; the ``ray`` extra).

:class:`RaySampler` splits the envs over actors as :class:`~qntrpo.sampling.gymnasium_sampler.ParallelSampler`
splits them over processes, each actor an :class:`~qntrpo.sampling.gymnasium_sampler.EnvGroup` collecting
whole segments, so for the same seed the transitions are those of the serial
:class:`~qntrpo.sampling.gymnasium_sampler.Sampler`. One message each way per actor and iteration: the
behaviour policy's weights out; the segment and the group's state after it back.

That state (the envs' physics and RNGs, the noise streams, the episodes in progress; a few kB per env)
is what makes a lost actor harmless: when an actor dies (its node lost, its process killed), a new one
is started, given the state its predecessor had before the segment, and collects the segment again,
which therefore holds exactly the transitions the lost one would have returned. After
``max_replacements`` losses in one collection the sampler gives up with a :class:`SamplerError`.

Message sizes, per actor and iteration: out, the behaviour policy (its weights, 8 bytes each: 28k of them
for a 64-64 MLP on Humanoid-v5's 348 inputs, 5k on Hopper-v5's 11) and the observation statistics; back,
the segment, 8·(3·obs_dim + act_dim + 1) + 3 bytes per step (observations raw and normalised, final
observations, actions, reward, three flags): 8.5 kB per step on Humanoid-v5 (127 MB per batch of 15000),
0.3 kB on Hopper-v5 (4.4 MB). ``bench/samplers.py`` measures the rates.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..errors import ConfigError, SamplerError
from ..policy.behaviour import BehaviourPolicy
from ..policy.normalizers import RunningMeanStd
from .batch import Batch
from .gymnasium_sampler import EnvGroup, env_chunks

if TYPE_CHECKING:
    from .base import Placement


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ConfigError("ray_address needs Ray: pip install 'qntrpo[ray]'", ("ray_address",)) from None
    return ray


class _Group:
    """An :class:`EnvGroup` as a Ray actor's state, with the methods the driver calls."""

    def __init__(self, *args: Any):
        self.group = EnvGroup(*args)

    def pid(self) -> int:
        import os

        return os.getpid()

    def collect(self, policy: BehaviourPolicy, normalizer: RunningMeanStd, steps: int) -> tuple[Batch, list[dict]]:
        return self.group.collect(policy, normalizer, steps), self.group.get_state()

    def get_state(self) -> list[dict]:
        return self.group.get_state()

    def set_state(self, states: list[dict]) -> None:
        self.group.set_state(states)


def _probe(address: str, timeout: float = 5.0) -> None:
    """Refuse an address at which nothing listens at once: Ray itself retries such an address for minutes."""
    import socket

    host, _, port = address.rpartition(":")
    problem = None
    if not host or not port.isdigit():
        problem = "not 'auto' or host:port"
    else:
        try:
            socket.create_connection((host, int(port)), timeout=timeout).close()
        except OSError as exc:
            problem = f"nothing answers there ({exc.strerror or exc})"
    if problem is not None:
        raise ConfigError(
            f"ray_address {address!r}: {problem}; start a cluster with `ray start --head` and give the address "
            "it prints, e.g. ray_address=auto on its head node",
            ("ray_address",),
        )


def connect(address: str) -> int:
    """Join the Ray cluster at ``address`` ('auto' or host:port), if this process has not, and return its
    CPU count."""
    ray = _ray()
    if not ray.is_initialized():
        if address != "auto":
            _probe(address)
        try:
            ray.init(address=address, log_to_driver=False)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise ConfigError(
                f"ray_address {address!r}: no Ray cluster there ({exc}); start a cluster with `ray start "
                "--head` and give the address it prints, e.g. ray_address=auto on its head node",
                ("ray_address",),
            ) from None
    return int(ray.cluster_resources().get("CPU", 1))


class RaySampler:
    """:class:`~qntrpo.sampling.gymnasium_sampler.ParallelSampler` with Ray actors for processes (module docstring).

    Args:
        env_id, n_envs, seed, n_workers, action_low, action_high: as for ``ParallelSampler``;
            ``n_workers`` actors of one CPU each.
        address: the cluster, 'auto' or host:port (:func:`connect`).
        max_replacements: lost actors replaced within one collection before giving up.
    """

    name: ClassVar[str] = "ray"
    exact_resume: ClassVar[bool] = True

    @classmethod
    def check_task(cls, env_id: str) -> None:
        """Any Gymnasium id (:func:`~qntrpo.policy.envs.check_env_id` has checked it)."""

    @classmethod
    def open(cls, placement: Placement) -> RaySampler:
        p = placement
        assert p.ray_address is not None, "the ray backend is chosen for a ray_address"
        return cls(p.env_id, p.n_envs, p.seed, p.workers, p.action_low, p.action_high, address=p.ray_address)

    def __init__(
        self,
        env_id: str,
        n_envs: int,
        seed: int,
        n_workers: int,
        action_low: np.ndarray | None = None,
        action_high: np.ndarray | None = None,
        address: str = "auto",
        max_replacements: int = 3,
    ):
        ray = _ray()
        connect(address)
        self.n_envs, self.max_replacements, self.replacements = n_envs, max_replacements, 0
        self.chunks = env_chunks(n_envs, n_workers)
        self._actor_class = ray.remote(num_cpus=1, max_restarts=0)(_Group)
        self._args = [(env_id, chunk, n_envs, seed, action_low, action_high) for chunk in self.chunks]
        self.actors = [self._actor_class.remote(*args) for args in self._args]
        # The state of each actor's envs before its next segment; None: as constructed from the seed.
        self.states: list[list[dict] | None] = [None] * len(self.chunks)
        ray.get([actor.pid.remote() for actor in self.actors])  # started, or the construction error

    def _replace(self, j: int) -> None:
        """A new actor in place of actor ``j``, in the state its predecessor had before the segment."""
        ray = _ray()
        self.replacements += 1
        self.actors[j] = self._actor_class.remote(*self._args[j])
        if self.states[j] is not None:
            ray.get(self.actors[j].set_state.remote(self.states[j]))

    def collect(self, policy: BehaviourPolicy, normalizer: RunningMeanStd, steps_per_env: int) -> Batch:
        ray = _ray()
        policy_ref, normalizer_ref = ray.put(policy), ray.put(normalizer)
        refs = [actor.collect.remote(policy_ref, normalizer_ref, steps_per_env) for actor in self.actors]
        segments: list[Batch] = []
        losses = 0
        for j in range(len(self.actors)):
            while True:
                try:
                    segment, state = ray.get(refs[j])
                    break
                except ray.exceptions.RayActorError as exc:
                    losses += 1
                    if losses > self.max_replacements:
                        raise SamplerError(f"{losses} sampling actors lost in one collection: {exc}") from None
                    self._replace(j)
                    refs[j] = self.actors[j].collect.remote(policy_ref, normalizer_ref, steps_per_env)
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause if isinstance(exc.cause, SamplerError) else exc
                    raise SamplerError(str(cause).strip().splitlines()[-1]) from None
            segments.append(segment)
            self.states[j] = state
        return Batch.concatenate(segments)

    def get_state(self) -> list[dict]:
        ray = _ray()
        for j, actor in enumerate(self.actors):
            if self.states[j] is None:
                self.states[j] = ray.get(actor.get_state.remote())
        return [env for states in self.states for env in states or []]

    def set_state(self, states: list[dict]) -> None:
        ray = _ray()
        offset = 0
        for j, chunk in enumerate(self.chunks):
            self.states[j] = states[offset : offset + len(chunk)]
            offset += len(chunk)
        ray.get([actor.set_state.remote(s) for actor, s in zip(self.actors, self.states)])

    def close(self) -> None:
        ray = _ray()
        for actor in self.actors:
            ray.kill(actor)
        self.actors = []
