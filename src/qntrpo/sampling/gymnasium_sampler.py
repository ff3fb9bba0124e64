"""Collecting batches: observation normalisation, groups of environments, episode bookkeeping.

Episodes are reset on the *same step* they end (Gymnasium's ``SAME_STEP`` autoreset semantics), chosen on
purpose: every transition in a batch is a real one (no reset-only step to mask out, as the default
``NEXT_STEP`` mode would insert), and the observation the episode ended in is kept as ``final_obs``. A
time-limit truncation is bootstrapped from that final observation; a termination is not. Episodes carry
over from one batch to the next.

The environments of a group are stepped in a plain loop rather than through
:class:`gymnasium.vector.SyncVectorEnv`, with the same semantics: the loop is where an episode with a
non-finite reward or observation is dropped and where an env's exception is reported with its id. It is
not faster: ``bench/results/envloop.md`` measured 0.87–1.16× SyncVectorEnv's rate, normalisation and
checks included on our side.

What an env returns that no run can use stops the run with a :class:`~qntrpo.errors.SamplerError` naming the
env and the step: an observation of another shape than its space's, a reward or observation entry beyond
±:data:`LARGEST` (finite, but more than the normalisers and networks can hold), an exception, or an exit
(``SystemExit``, or any ``BaseException`` but ``KeyboardInterrupt``, which stays an interrupt).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym
import numpy as np

from ..errors import SamplerError
from ..policy.behaviour import BehaviourPolicy
from ..policy.envs import make_env
from ..policy.normalizers import RunningMeanStd
from ..policy.spaces import ObservationLayout
from .batch import Batch

if TYPE_CHECKING:
    from .base import Placement

LARGEST = 1e30
"""The largest magnitude of a reward or an observation entry a run takes. Beyond it the running sums of
squares of the normalisers (:mod:`qntrpo.policy.normalizers`: a discounted return is up to 1/(1 − γ) rewards,
its square summed over a batch) and float32 arithmetic (Fisher-vector products, a float32 value network)
come within reach of overflow, where the statistics, the value network and the step would turn NaN; no
environment's rewards or observations need to be that large, and one whose are should be rescaled."""


def _time_limit(env: Any) -> Any:
    while env is not None:
        if hasattr(env, "_elapsed_steps"):
            return env
        env = getattr(env, "env", None)
    return None


def env_state(env: gym.Env[Any, Any]) -> dict[str, Any]:
    """What it takes to continue an env's episode exactly: the physics (MuJoCo's full integration state,
    warm start included) or, for other envs, the pickled env; its RNG; its time-limit counter."""
    import pickle

    inner: Any = env.unwrapped  # a MuJoCo env has model and data; others are pickled
    limit = _time_limit(env)
    state: dict[str, Any] = {"elapsed": None if limit is None else int(limit._elapsed_steps)}
    model, data = getattr(inner, "model", None), getattr(inner, "data", None)
    if model is not None and data is not None and type(data).__name__ == "MjData":
        import mujoco

        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        buffer = np.empty(mujoco.mj_stateSize(model, spec))
        mujoco.mj_getState(model, data, buffer, spec)
        state["mujoco"] = buffer
        state["np_random"] = inner.np_random.bit_generator.state
    else:
        state["pickle"] = pickle.dumps(inner)
    return state


def restore_env_state(env: gym.Env[Any, Any], state: dict[str, Any]) -> None:
    """Inverse of :func:`env_state` on an env of the same id that has been reset once."""
    import pickle

    limit = _time_limit(env)
    if limit is not None and state["elapsed"] is not None:
        limit._elapsed_steps = state["elapsed"]
    inner: Any = env.unwrapped  # a MuJoCo env has model and data; others are pickled
    if "mujoco" in state:
        import mujoco

        mujoco.mj_setState(
            inner.model, inner.data, np.asarray(state["mujoco"], dtype=np.float64), mujoco.mjtState.mjSTATE_INTEGRATION
        )
        mujoco.mj_forward(inner.model, inner.data)
        inner.np_random.bit_generator.state = state["np_random"]
    else:
        inner.__dict__.update(pickle.loads(state["pickle"]).__dict__)


def env_streams(seed: int, n_envs: int) -> tuple[list[int], list[np.random.Generator]]:
    """Per-env reset seeds and action-noise generators, derived from ``seed`` by env index."""
    children = np.random.SeedSequence(seed).spawn(n_envs)
    return [int(c.generate_state(1)[0]) for c in children], [np.random.default_rng(c) for c in children]


def env_chunks(n_envs: int, n_workers: int) -> list[list[int]]:
    """The envs' global indices, split over ``n_workers`` workers as evenly as they go, in order."""
    return [[int(i) for i in c] for c in np.array_split(np.arange(n_envs), n_workers) if len(c)]


class EnvGroup:
    """Some of the environments (global indices ``indices``), stepped together in one process."""

    _t: int | None = None  # the step of the batch being collected, for errors; None before the first batch

    def __init__(
        self,
        env_id: str,
        indices: list[int],
        n_envs: int,
        seed: int,
        action_low: np.ndarray | None,
        action_high: np.ndarray | None,
    ):
        self.env_id, self.indices = env_id, indices
        self.action_low, self.action_high = action_low, action_high
        self.envs = []
        for i in range(len(indices)):
            try:
                self.envs.append(make_env(env_id))
            except KeyboardInterrupt:
                raise
            except BaseException as exc:
                raise self._failure(i, "gymnasium.make", exc) from None
        self.layout = ObservationLayout(self.envs[0].observation_space)  # any space as one flat vector
        self.reset(seed, n_envs)

    def reset(self, seed: int, n_envs: int) -> None:
        """Start fresh episodes, env i seeded and its action noise drawn from stream i of ``seed``."""
        seeds, rngs = env_streams(seed, n_envs)
        self.rngs = [rngs[i] for i in self.indices]
        self._obs = np.stack(
            [self._flat(j, self._reset(j, seed=seeds[i]), "reset") for j, i in enumerate(self.indices)]
        )
        self._ep_return = np.zeros(len(self.indices))
        self._ep_length = np.zeros(len(self.indices), dtype=np.int64)

    def collect(self, policy: BehaviourPolicy, normalizer: RunningMeanStd, steps: int) -> Batch:
        T, E = steps, len(self.indices)
        dim = self._obs.shape[1]
        raw_obs, obs, final_obs = np.empty((T, E, dim)), np.empty((T, E, dim)), np.zeros((T, E, dim))
        rewards = np.empty((T, E))
        terminated, truncated = np.zeros((T, E), dtype=bool), np.zeros((T, E), dtype=bool)
        valid = np.ones((T, E), dtype=bool)
        episode_start = np.zeros(E, dtype=np.int64)  # step of this batch where each env's episode began
        actions: np.ndarray | None = None
        ends, returns, lengths = [], [], []
        dropped, reasons = 0, set()
        started = time.perf_counter()
        policy_seconds = 0.0
        current = self._obs
        for t in range(T):
            self._t = t
            self._check_range(current, None, "an observation", "before")
            raw_obs[t] = current
            tick = time.perf_counter()
            obs[t] = normalizer.normalize(current)
            action = policy.act(obs[t], self.rngs)
            policy_seconds += time.perf_counter() - tick
            if actions is None:
                actions = np.empty((T, *action.shape), dtype=action.dtype)
            actions[t] = action
            env_action = action if self.action_low is None else np.clip(action, self.action_low, self.action_high)
            current, step_rewards, step_term, step_trunc, step_broken, ends_in = self.step(env_action)
            self._check_range(step_rewards[:, None], ~step_broken, "a reward", "in")
            self._check_range(ends_in, (step_term | step_trunc) & ~step_broken, "an observation", "in")
            for j in np.flatnonzero((step_term | step_trunc) & ~step_broken):
                final_obs[t, j] = normalizer.normalize(ends_in[j])
            for i in range(E):
                reward, term, trunc, broken = step_rewards[i], step_term[i], step_trunc[i], step_broken[i]
                if broken:
                    # Drop the episode: its steps in this batch leave the update, and it ends here.
                    reasons.add("non-finite reward" if not np.isfinite(reward) else "non-finite observation")
                    valid[episode_start[i] : t + 1, i] = False
                    rewards[t, i], terminated[t, i], truncated[t, i] = 0.0, True, False
                    dropped += 1
                    self._ep_return[i], self._ep_length[i] = 0.0, 0
                    episode_start[i] = t + 1
                    continue
                rewards[t, i], terminated[t, i], truncated[t, i] = reward, term, trunc
                self._ep_return[i] += reward
                self._ep_length[i] += 1
                if term or trunc:
                    ends.append((t, i))
                    returns.append(float(self._ep_return[i]))
                    lengths.append(int(self._ep_length[i]))
                    self._ep_return[i] = 0.0
                    self._ep_length[i] = 0
                    episode_start[i] = t + 1
        self._obs = current
        env_seconds = time.perf_counter() - started - policy_seconds
        assert actions is not None, "a segment has at least one step"
        return Batch(
            obs=obs,
            actions=actions,
            rewards=rewards,
            terminated=terminated,
            truncated=truncated,
            final_obs=final_obs,
            last_obs=normalizer.normalize(current),
            raw_obs=raw_obs,
            episode_returns=returns,
            episode_lengths=lengths,
            episode_ends=ends,
            env_seconds=env_seconds,
            valid=valid,
            dropped_episodes=dropped,
            dropped_reasons=sorted(reasons),
        )

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One step of every env: the observations to act on next (an ended episode's env already reset),
        rewards, terminations, truncations, which steps were broken (a non-finite reward or observation:
        the env is reset too) and the observations the ended episodes ended in."""
        E, dim = len(self.envs), self._obs.shape[1]
        current, ends_in = np.empty((E, dim)), np.zeros((E, dim))
        rewards = np.empty(E)
        term, trunc, broken = np.zeros(E, dtype=bool), np.zeros(E, dtype=bool), np.zeros(E, dtype=bool)
        for i, env in enumerate(self.envs):
            try:
                o, reward, term[i], trunc[i], _ = env.step(actions[i])
                rewards[i] = float(reward)
            except KeyboardInterrupt:
                raise
            except BaseException as exc:  # SystemExit too: an env's exit() ends the run as a failure
                raise self._failure(i, "step", exc) from None
            o = self._flat(i, o, "step")
            broken[i] = not (np.isfinite(rewards[i]) and np.isfinite(o).all())
            if term[i] or trunc[i] or broken[i]:
                ends_in[i] = o
                o = self._flat(i, self._reset(i), "reset")
            current[i] = o
        return current, rewards, term, trunc, broken, ends_in

    def _where(self, i: int, when: str = "in") -> str:
        """Which env (by its global index) and step of the batch: ``env 3, step 41 of this batch``."""
        step = "before its first step" if self._t is None else f"{when} step {self._t + 1} of this batch"
        return f"env {self.indices[i]}, {step}"

    def _failure(self, i: int, call: str, exc: BaseException) -> SamplerError:
        """The error of env ``i``'s exception (or exit) in ``call``."""
        if isinstance(exc, SystemExit):
            return SamplerError(
                f"environment {self.env_id} exited in {call} (SystemExit({exc.code!r}), {self._where(i)}): an "
                "environment must raise an exception, not end the process; fix it"
            )
        return SamplerError(
            f"environment {self.env_id} raised in {call}: {type(exc).__name__}: {exc} ({self._where(i)})"
        )

    def _reset(self, i: int, seed: int | None = None) -> Any:
        """Env ``i``'s observation after a reset (seeded, if ``seed`` is given)."""
        try:
            return self.envs[i].reset(seed=seed)[0]
        except KeyboardInterrupt:
            raise
        except BaseException as exc:
            raise self._failure(i, "reset", exc) from None

    def _flat(self, i: int, obs: Any, call: str) -> np.ndarray:
        """Env ``i``'s observation as the flat vector, or SamplerError if it does not fit the env's space."""
        try:
            flat: np.ndarray | None = self.layout.flatten(obs)
        except Exception:
            flat = None
        if flat is not None and flat.shape == (self.layout.dim,):
            return flat
        space = self.layout.space
        expected = f"of its observation space's shape {space.shape}" if isinstance(space, gym.spaces.Box) else ""
        try:
            got = f"of shape {np.shape(obs)}" if not isinstance(obs, dict) else "of other entries"
        except ValueError:
            got = "of no regular shape"
        raise SamplerError(
            f"environment {self.env_id} returned an observation {got} from {call} ({self._where(i)}), not one "
            f"{expected or 'its observation space ' + ' '.join(str(space).split())}: return observations of the "
            "space the env declares, or declare the one it returns"
        )

    def _check_range(self, values: np.ndarray, rows: np.ndarray | None, what: str, when: str) -> None:
        """Refuse (SamplerError) an entry of ``values`` [E, ·] beyond ±LARGEST in the ``rows`` (envs) given
        (all if None); a non-finite entry counts where the rows include it (a reset's observation)."""
        if float(np.max(np.abs(values), initial=0.0)) <= LARGEST:  # NaN compares false: the slow path
            return
        bad = ~(np.abs(values) <= LARGEST)
        if rows is not None:
            bad &= rows[:, None]
        if not bad.any():
            return
        i, j = (int(n) for n in np.argwhere(bad)[0])
        value = float(values[i, j])
        returned = f"{what} of {value:.3g}" if what == "a reward" else f"{what} whose entry {j} is {value:.3g}"
        kind = "rewards" if what == "a reward" else "observations"
        wrapper = "TransformReward" if what == "a reward" else "TransformObservation"
        largest = f"{LARGEST:.0e}".replace("e+", "e")
        why = (
            f"beyond the ±{largest} qntrpo takes, which keeps the normalisers' running sums of squares and float32 "
            f"arithmetic from overflowing; scale its {kind} down, e.g. with gymnasium.wrappers.{wrapper}"
            if math.isfinite(value)
            else "after a reset, where no episode can start from it; fix the env's reset"
        )
        raise SamplerError(f"environment {self.env_id} returned {returned} ({self._where(i, when)}), {why}")

    def get_state(self) -> list[dict]:
        """Per env: its state, its noise generator, the current observation and the episode so far."""
        return [
            {
                "env": env_state(env),
                "rng": rng.bit_generator.state,
                "obs": self._obs[i].copy(),
                "ep_return": float(self._ep_return[i]),
                "ep_length": int(self._ep_length[i]),
            }
            for i, (env, rng) in enumerate(zip(self.envs, self.rngs))
        ]

    def set_state(self, states: list[dict]) -> None:
        for i, (env, rng, state) in enumerate(zip(self.envs, self.rngs, states)):
            restore_env_state(env, state["env"])
            rng.bit_generator.state = state["rng"]
            self._obs[i] = state["obs"]
            self._ep_return[i], self._ep_length[i] = state["ep_return"], state["ep_length"]

    def close(self) -> None:
        for env in self.envs:
            env.close()


class Sampler:
    """Steps ``n_envs`` copies of an environment with the behaviour policy, in this process.

    Args:
        env_id: a Gymnasium id.
        n_envs: number of environments.
        seed: env i is reset with, and draws its action noise from, stream i of ``SeedSequence(seed)``.
        action_low, action_high: Box action bounds; sampled actions are clipped to them for the env only.
    """

    name: ClassVar[str] = "in-process"
    exact_resume: ClassVar[bool] = True

    def __init__(
        self,
        env_id: str,
        n_envs: int,
        seed: int,
        action_low: np.ndarray | None = None,
        action_high: np.ndarray | None = None,
    ):
        self.n_envs = n_envs
        self.group = EnvGroup(env_id, list(range(n_envs)), n_envs, seed, action_low, action_high)

    @classmethod
    def check_task(cls, env_id: str) -> None:
        """Any Gymnasium id (:func:`~qntrpo.policy.envs.check_env_id` has checked it)."""

    @classmethod
    def open(cls, placement: Placement) -> Sampler:
        p = placement
        return cls(p.env_id, p.n_envs, p.seed, p.action_low, p.action_high)

    def collect(self, policy: BehaviourPolicy, normalizer: RunningMeanStd, steps_per_env: int) -> Batch:
        """Run ``steps_per_env`` steps of every env; the normaliser is applied, not updated."""
        return Batch.concatenate([self.group.collect(policy, normalizer, steps_per_env)])

    def get_state(self) -> list[dict]:
        return self.group.get_state()

    def set_state(self, states: list[dict]) -> None:
        self.group.set_state(states)

    def close(self) -> None:
        self.group.close()


def _worker(conn: Connection, make_group: Callable[[], EnvGroup]) -> None:
    """A sampling process: owns some envs (the group ``make_group`` builds), collects whole segments on request."""
    import traceback

    from ..processes import die_with_parent

    die_with_parent()
    try:
        group = make_group()
        conn.send(("ready", None))
    except SamplerError as exc:  # an env failed to start: its one line
        conn.send(("error", str(exc)))
        return
    except Exception:
        conn.send(("error", traceback.format_exc()))
        return
    while True:
        command, payload = conn.recv()
        if command == "close":
            group.close()
            return
        try:
            if command == "get_state":
                conn.send(("state", group.get_state()))
            elif command == "set_state":
                group.set_state(payload)
                conn.send(("ok", None))
            else:
                policy, normalizer, steps = payload
                conn.send(("batch", group.collect(policy, normalizer, steps)))
        except SamplerError as exc:
            conn.send(("error", str(exc)))
        except Exception:
            conn.send(("error", traceback.format_exc()))


def _gymnasium_group(
    env_id: str,
    n_envs: int,
    seed: int,
    low: np.ndarray | None,
    high: np.ndarray | None,
    indices: list[int],
) -> EnvGroup:
    return EnvGroup(env_id, indices, n_envs, seed, low, high)


class ParallelSampler:
    """Like :class:`Sampler`, with the envs split over ``n_workers`` processes that each collect a whole segment.

    One message each way per iteration (the policy's weights out, the segment back) instead of one per step:
    per-step inter-process pipes cost more than they save on a 2-core machine. For the same seed the
    transitions are those of :class:`Sampler` (per-env seeds and noise streams). Workers die with the parent.
    ``group`` builds a worker's envs from their global indices, passed as ``indices`` (default: an
    :class:`EnvGroup` of Gymnasium envs); another group that keeps the per-env seeds, such as an EnvPool of
    those envs, keeps that rule. Such a group carries its own seed and action bounds; one
    that cannot save its envs' states (an EnvPool) makes a sampler that cannot resume them (:meth:`set_state`).
    """

    name: ClassVar[str] = "processes"
    exact_resume: ClassVar[bool] = True

    @classmethod
    def check_task(cls, env_id: str) -> None:
        """Any Gymnasium id (:func:`~qntrpo.policy.envs.check_env_id` has checked it)."""

    @classmethod
    def open(cls, placement: Placement) -> ParallelSampler:
        p = placement
        return cls(p.env_id, p.n_envs, p.seed, p.workers, p.action_low, p.action_high)

    def __init__(
        self,
        env_id: str,
        n_envs: int,
        seed: int,
        n_workers: int,
        action_low: np.ndarray | None = None,
        action_high: np.ndarray | None = None,
        group: Callable[..., EnvGroup] | None = None,
    ):
        import functools
        import multiprocessing as mp

        self.n_envs = n_envs
        if group is None:
            group = functools.partial(_gymnasium_group, env_id, n_envs, seed, action_low, action_high)
        # fork: no re-import of the user's __main__ (no guard needed) and a fast start. The workers use
        # only NumPy and the environments, never torch, so torch's threads in the parent do not matter.
        context = mp.get_context("fork")
        chunks = env_chunks(n_envs, n_workers)
        self.chunks = chunks
        self.workers, self.conns = [], []
        for chunk in chunks:
            parent, child = context.Pipe()
            proc = context.Process(target=_worker, args=(child, functools.partial(group, indices=chunk)), daemon=True)
            proc.start()
            child.close()
            self.workers.append(proc)
            self.conns.append(parent)
        for conn in self.conns:
            self._receive(conn, "ready")

    def _receive(self, conn: Connection, expected: str) -> Any:
        try:
            kind, payload = conn.recv()
        except EOFError:
            self.close()
            raise SamplerError("a sampling worker died") from None
        if kind == "error":
            self.close()
            raise SamplerError(payload.strip().splitlines()[-1] if "Traceback" in payload else payload)
        assert kind == expected, kind
        return payload

    def collect(self, policy: BehaviourPolicy, normalizer: RunningMeanStd, steps_per_env: int) -> Batch:
        for conn in self.conns:
            conn.send(("collect", (policy, normalizer, steps_per_env)))
        return Batch.concatenate([self._receive(conn, "batch") for conn in self.conns])

    def get_state(self) -> list[dict]:
        for conn in self.conns:
            conn.send(("get_state", None))
        return [state for conn in self.conns for state in self._receive(conn, "state")]

    def set_state(self, states: list[dict]) -> None:
        if len(states) != self.n_envs:  # a group that saves no states (an EnvPool) gave get_state nothing
            raise ValueError(f"{len(states)} env states for {self.n_envs} envs: these envs cannot be resumed")
        offset = 0
        for conn, chunk in zip(self.conns, self.chunks):
            conn.send(("set_state", states[offset : offset + len(chunk)]))
            offset += len(chunk)
        for conn in self.conns:
            self._receive(conn, "ok")

    def close(self) -> None:
        for conn, proc in zip(self.conns, self.workers):
            with contextlib.suppress(BrokenPipeError, OSError):
                conn.send(("close", None))
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()
        self.conns, self.workers = [], []
