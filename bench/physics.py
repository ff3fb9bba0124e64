"""The benchmarks' physics timer: the wall time Gymnasium's MuJoCo envs spend stepping the simulation
(``MujocoEnv._step_mujoco_simulation``: ``mujoco.mj_step`` and the force pass after it), in this process and
in the sampling workers it forks while the timer is on.

    with PhysicsTimer() as physics:
        before = physics.seconds()
        batch = sampler.collect(policy, normalizer, steps)
        physics_seconds = physics.seconds() - before

The workers of :class:`~qntrpo.sampling.gymnasium_sampler.ParallelSampler` are forked, so they inherit the
timed method and the shared memory it adds to (one slot per process, so no two processes write one number);
a Ray actor or an EnvPool steps no Gymnasium MuJoCo env of this process, and is not timed.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from typing import Any

SLOTS = 64  # processes that may step envs under one timer: this one and the workers it forks


class PhysicsTimer:
    """Times ``MujocoEnv._step_mujoco_simulation`` while entered (module docstring)."""

    def __init__(self) -> None:
        context = mp.get_context("fork")
        self._seconds = context.RawArray("d", SLOTS)  # per process, summed by seconds()
        self._taken = context.Value("i", 0)  # slots handed out so far
        self._slot: dict[int, int] = {}  # pid → slot; a forked worker finds its own pid missing and takes one
        self._original: Any = None

    def _slot_of_this_process(self) -> int:
        pid = os.getpid()
        slot = self._slot.get(pid)
        if slot is None:
            with self._taken.get_lock():
                slot = self._taken.value
                self._taken.value += 1
            if slot >= SLOTS:
                raise RuntimeError(f"more than {SLOTS} processes stepped MuJoCo envs under one PhysicsTimer")
            self._slot[pid] = slot
        return slot

    def __enter__(self) -> PhysicsTimer:
        from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

        original = self._original = MujocoEnv._step_mujoco_simulation
        timer = self

        def timed(env: Any, *args: Any, **kwargs: Any) -> Any:
            started = time.perf_counter()
            try:
                return original(env, *args, **kwargs)
            finally:
                timer._seconds[timer._slot_of_this_process()] += time.perf_counter() - started

        MujocoEnv._step_mujoco_simulation = timed  # type: ignore[method-assign]
        return self

    def __exit__(self, *exc: object) -> None:
        from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

        MujocoEnv._step_mujoco_simulation = self._original  # type: ignore[method-assign]

    def seconds(self) -> float:
        """The time inside the simulation so far, summed over this process and its forked workers."""
        return float(sum(self._seconds))
