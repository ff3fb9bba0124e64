"""The training loop every algorithm of :mod:`qntrpo.algos` shares, and its base class.

One iteration, top to bottom (:meth:`PolicyOptimizer.train_iteration`):

1. sample ``batch_size`` environment steps with the current policy (:mod:`qntrpo.sampling`);
2. compute GAE(γ, λ) advantages with the value function before this iteration's fit
   (:mod:`qntrpo.engine.advantages`), from the rewards or, with ``normalize_reward``, the rewards scaled by
   the running std of the discounted return (:mod:`qntrpo.policy.normalizers`);
3. update the observation normaliser with the batch (:mod:`qntrpo.policy.normalizers`);
4. fit V to the value targets Â + V, by L-BFGS or Adam (:mod:`qntrpo.engine.critic`);
5. take the policy step on the surrogate problem of the batch (:meth:`PolicyOptimizer.policy_step`:
   :func:`~qntrpo.algos.trpo.trpo_step`, :func:`~qntrpo.algos.qntrpo.qntrpo_step`, ..., the only difference
   between the algorithms, and the one method to override to change or observe the step);
6. apply the step's parameters;
7. log one row of diagnostics (:class:`Iteration`, whose columns :mod:`qntrpo.engine.progress` lists).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch

from .. import __version__
from ..errors import CheckpointError, ConfigError, SamplerError
from ..io import is_sealed, load_checkpoint, save_checkpoint, seal
from ..policy.behaviour import BehaviourPolicy
from ..policy.distributions import Bernoulli, Categorical, Distribution, MultiCategorical
from ..policy.envs import EnvInfo, check_env_id, inspect_env, make_env
from ..policy.normalizers import IdentityNormalizer, ReturnNormalizer, RunningMeanStd
from ..policy.policies import DTYPE, CategoricalPolicy, GaussianPolicy, ValueFunction, encoder_for
from ..sampling.backends import backend_for
from ..sampling.base import Placement, SamplerBackend
from ..sampling.batch import Batch
from ..sampling.ray_sampler import connect
from ..settings.config import CommonConfig, check_seed, check_total_steps
from ..settings.presets import resolve, saved_hyperparameters
from ..settings.retired import retired_message, retired_settings
from .advantages import gae
from .critic import AdamFit, LBFGSFit, ValueFit
from .objective import FlatParameters, SurrogateProblem
from .progress import column_names
from .steps import PolicyStep

T = TypeVar("T")

Callback = Callable[[dict[str, Any]], None]


def _with_workers_resolved(config: CommonConfig) -> CommonConfig:
    """``config`` with ``n_workers`` resolved: for auto, one per core this process may use or, on a Ray
    cluster (joined here, so that a wrong address is refused before any work), one per CPU of the
    cluster; at most ``n_envs``."""
    workers = config.n_workers
    if workers is None:
        cores = connect(config.ray_address) if config.ray_address is not None else None
        workers = config.sampling_workers() if cores is None else max(1, min(config.n_envs, cores))
    return dataclasses.replace(config, n_workers=workers)


def versions() -> dict[str, str]:
    import gymnasium
    import mujoco

    return {
        "qntrpo": __version__,
        "torch": str(torch.__version__),
        "gymnasium": str(gymnasium.__version__),
        "mujoco": str(mujoco.__version__),
        "numpy": str(np.__version__),
    }


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; the platform's processor where there is none)."""
    import platform
    from pathlib import Path

    cpuinfo = Path("/proc/cpuinfo")
    lines = cpuinfo.read_text().splitlines() if cpuinfo.exists() else []
    fallback = platform.processor() or platform.machine()
    return next((line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")), fallback)


def machine() -> str:
    """The CPU model and the cores this process may use, as a run records where its times were measured."""
    import os

    return f"{cpu_model()}, {len(os.sched_getaffinity(0))} cores"


@dataclass(frozen=True)
class Timings:
    """Wall time (s) of the phases of one iteration; ``env`` is the part of sampling spent in the envs.
    ``elapsed`` is the iteration's own wall time where the value fit ran beside the policy step (the phases
    then add up to more than it)."""

    sampling: float
    advantages: float
    value: float
    policy: float
    env: float
    elapsed: float | None = None

    @property
    def total(self) -> float:
        if self.elapsed is not None:
            return self.elapsed
        return self.sampling + self.advantages + self.value + self.policy


@dataclass(frozen=True)
class Iteration:
    """What one iteration produced: its counters, the batch's episodes, timings, value fit and policy step."""

    iteration: int
    env_steps: int
    batch: Batch
    timings: Timings
    value_fit: ValueFit
    step: PolicyStep
    entropy: float
    fun_evaluations: int
    fisher_products: int

    def row(self, algo: str) -> dict[str, Any]:
        """The ``progress.csv`` row, in the column order of :func:`~qntrpo.engine.progress.column_names` for
        the algorithm ``algo``."""
        returns, lengths = self.batch.episode_returns, self.batch.episode_lengths
        t = self.timings
        values: dict[str, Any] = {
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "episodes": len(returns),
            "dropped_episodes": self.batch.dropped_episodes,
            "dropped_reason": "; ".join(self.batch.dropped_reasons),
            "return_mean": float(np.mean(returns)) if returns else math.nan,
            "return_median": float(np.median(returns)) if returns else math.nan,
            "length_mean": float(np.mean(lengths)) if lengths else math.nan,
            "length_median": float(np.median(lengths)) if lengths else math.nan,
            "time_total": t.total,
            "time_sampling": t.sampling,
            "time_advantages": t.advantages,
            "time_value": t.value,
            "time_policy": t.policy,
            "time_env": t.env,
            "entropy": self.entropy,
            "value_loss_before": self.value_fit.loss_before,
            "value_loss": self.value_fit.loss_after,
            "fun_evaluations": self.fun_evaluations,
            "fisher_products": self.fisher_products,
            **self.step.columns(),
        }
        return {name: values[name] for name in column_names(ALGORITHMS[algo].details_class)}


class PolicyOptimizer:
    """Base class of the algorithms' optimizers (:class:`~qntrpo.TRPO`, :class:`~qntrpo.QNTRPO`, ...).

    Args:
        env: a Gymnasium environment id whose spaces :func:`~qntrpo.policy.envs.describe_spaces` takes (Box
            vectors and images, Dict, Discrete, MultiDiscrete, MultiBinary observations; Box, Discrete,
            MultiDiscrete, MultiBinary actions).
        seed: seeds network initialisation, action sampling and the environments.
        preset: a named bundle of settings (:mod:`qntrpo.settings.presets`: ``default``, ``paper``, ``zoo``);
            the keyword arguments override it.
        config: the settings as one validated object of the algorithm's config class (``config_class``), as
            the command line and ``qntrpo.run.prepare_run`` pass them; or, instead of it,
        **hyperparameters: any field of that class (:class:`~qntrpo.TRPOConfig`, :class:`~qntrpo.QNTRPOConfig`,
            ...); invalid values raise ConfigError before anything is built.

    ``config`` holds the resolved settings (``n_workers`` as the number of sampling processes used).
    """

    algo: ClassVar[str]
    config_class: ClassVar[type[CommonConfig]]
    details_class: ClassVar[type[Any]]  # the step's diagnostics, with a ``skipped()`` constructor

    def __init__(
        self,
        env: str,
        seed: int = 0,
        preset: str | None = None,
        *,
        config: CommonConfig | None = None,
        **hyperparameters: Any,
    ):
        check_seed(seed)
        if config is None:  # the Python API's boundary: the one place keyword arguments become a config
            config = self.config_class.from_dict(resolve(preset, self.algo, env, hyperparameters))
        elif preset is not None or hyperparameters or type(config) is not self.config_class:
            raise ConfigError(
                f"{type(self).__name__}: give either config (a {self.config_class.__name__}) or preset and keyword "
                "arguments, not both"
            )
        self.config = _with_workers_resolved(config)
        self.env_info: EnvInfo = inspect_env(env, self.config)  # spaces that fit in memory at this config
        backend_for(self.config).check_task(env)  # an id the chosen sampler cannot step, before any work
        self.env_id, self.seed = env, seed
        self.retired_settings: dict[str, Any] = {}  # of a loaded model trained with options since removed
        self.final_only = False  # loaded from a checkpoint without the training state (io.final_policy)
        cfg = self.config
        self.policy: GaussianPolicy | CategoricalPolicy
        info = self.env_info
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            if info.discrete:
                gain = 0.01 if cfg.policy_head_gain is None else cfg.policy_head_gain
                distribution: Distribution = Categorical
                logits = info.act_dim
                if info.action_kind == "multidiscrete":
                    distribution, logits = MultiCategorical(info.nvec), sum(info.nvec)
                elif info.action_kind == "multibinary":
                    distribution = Bernoulli
                self.policy = CategoricalPolicy(
                    info.obs_dim, logits, cfg.hidden_sizes, gain, encoder_for(info.observation), distribution
                )
            else:
                gain = 0.1 if cfg.policy_head_gain is None else cfg.policy_head_gain
                self.policy = GaussianPolicy(
                    info.obs_dim, info.act_dim, cfg.hidden_sizes, gain, encoder_for(info.observation)
                )
            self.value = ValueFunction(info.obs_dim, cfg.hidden_sizes, encoder_for(info.observation))
        self.policy.to(DTYPE)
        self.value.to(DTYPE)
        self.critic: LBFGSFit | AdamFit = (
            LBFGSFit(self.value, cfg.value_iterations, cfg.value_l2)
            if cfg.value_fit == "lbfgs"
            else AdamFit(self.value, cfg.value_lr, cfg.value_epochs, cfg.value_minibatch, seed)
        )
        self.reward_normalizer = (
            ReturnNormalizer(cfg.n_envs, cfg.gamma, cfg.reward_clip) if cfg.normalize_reward else None
        )
        self.normalizer = (
            RunningMeanStd(info.obs_dim, clip=cfg.obs_clip, fixed=info.layout.scale)
            if cfg.normalize_obs
            else IdentityNormalizer(info.obs_dim, fixed=info.layout.scale)
        )
        self.rng = np.random.default_rng(seed)
        self.torch_generator = torch.Generator().manual_seed(seed)
        self.iteration = 0
        self.env_steps = 0
        self._sampler: SamplerBackend | None = None
        self._critic_pool: ThreadPoolExecutor | None = None  # the critic_thread, started at its first fit
        self._sampler_state: list[dict[str, Any]] | None = (
            None  # env states from a checkpoint, applied when sampling starts
        )

    # ----------------------------------------------------------------------------------------------- acting
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions for raw observations, one or a batch ([D] or [N, D] for a vector; an image, a dict of the
        space's entries, or a batch of them); Box actions are clipped to the action bounds."""
        return self._predict(BehaviourPolicy.from_module(self.policy), obs, deterministic)

    def _predict(self, behaviour: BehaviourPolicy, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        layout = self.env_info.layout
        single = layout.is_single(obs)
        norm = self.normalizer.normalize(layout.flatten_many(obs))
        action = behaviour.act(norm, [self.rng] * norm.shape[0], deterministic)
        if not self.env_info.discrete:
            action = np.clip(action, self.env_info.action_low, self.env_info.action_high)
        return action[0] if single else action

    def evaluate(
        self,
        episodes: int = 10,
        seed: int | None = None,
        deterministic: bool = True,
        on_frame: Callable[[np.ndarray], None] | None = None,
    ) -> list[float]:
        """Returns of ``episodes`` full episodes on a fresh environment (normaliser frozen).

        With ``on_frame`` the environment renders (``render_mode="rgb_array"``) and each frame, the reset's
        and every step's, is handed to it: ``qntrpo record`` films the episodes ``qntrpo evaluate`` scores.
        """
        env = make_env(self.env_id) if on_frame is None else make_env(self.env_id, render_mode="rgb_array")
        behaviour = BehaviourPolicy.from_module(self.policy)  # the weights once, not at every step
        base = (self.seed + 1_000_003) if seed is None else seed
        returns = []
        try:
            for episode in range(episodes):
                obs, _ = env.reset(seed=base + episode)
                total, done = 0.0, False
                while True:
                    if on_frame is not None:
                        on_frame(np.asarray(env.render()))  # rgb_array: one [H, W, 3] frame
                    if done:
                        break
                    obs, reward, terminated, truncated, _ = env.step(self._predict(behaviour, obs, deterministic))
                    total += float(reward)
                    done = terminated or truncated
                returns.append(total)
        finally:
            env.close()
        return returns

    # --------------------------------------------------------------------------------------------- training
    def learn(self, total_steps: int, callback: Callback | None = None) -> PolicyOptimizer:
        """Train until ``total_steps`` environment steps have been collected in all (whole iterations).

        ``callback(row)`` is called after every iteration with its ``progress.csv`` row (a dict).
        """
        check_total_steps(total_steps)
        if self.retired_settings:
            raise ConfigError(f"cannot train this model on: {retired_message(self.retired_settings)}")
        while self.env_steps < total_steps:
            row = self.train_iteration().row(self.algo)
            if callback is not None:
                callback(row)
        return self

    def train_iteration(self) -> Iteration:
        """Run one iteration (the steps of the module docstring, in order) and return what it produced."""
        cfg = self.config
        started = time.perf_counter()

        # 1. Sample with the current policy; observations are normalised as the policy sees them.
        try:
            batch = self._ensure_sampler().collect(
                BehaviourPolicy.from_module(self.policy), self.normalizer, math.ceil(cfg.batch_size / cfg.n_envs)
            )
        except SamplerError as exc:  # an env failed: say in which iteration
            raise SamplerError(f"iteration {self.iteration + 1}: {exc}") from None
        sampled = time.perf_counter()
        usable = batch.size if batch.valid is None else int(batch.valid.sum())
        if usable < 2:  # every episode dropped: nothing to learn from, and nothing may learn from it
            return self._skipped(batch, started, sampled, usable)

        # 2. Advantages, with V before this iteration's fit. Steps of dropped episodes (non-finite rewards
        # or observations) leave the batch from here on (Batch.flat).
        rewards = batch.rewards
        if self.reward_normalizer is not None:  # VecNormalize's reward scaling, step by step
            rewards = self.reward_normalizer(batch.rewards, batch.terminated | batch.truncated)
        advantages, targets = gae(batch, rewards, self.value, cfg.gamma, cfg.gae_lambda)
        obs = torch.as_tensor(batch.flat(batch.obs), dtype=DTYPE)
        adv = torch.as_tensor(batch.flat(advantages), dtype=DTYPE)
        if cfg.normalize_advantages:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)

        # 3. The observation normaliser learns from the raw observations (it acts from the next batch on).
        self.normalizer.update(batch.flat(batch.raw_obs))
        advantaged = time.perf_counter()

        # 4. Value fit on the targets Â + V, and 5. the policy step on the surrogate problem of this batch.
        # Both start from the batch and the advantages above and neither reads what the other changes (the
        # critic's network and optimiser, the policy's parameters), so with critic_thread the fit runs in a
        # second thread beside the step, each timed in its own thread.
        value_targets = torch.as_tensor(batch.flat(targets), dtype=DTYPE)
        actions = torch.as_tensor(batch.flat(batch.actions), dtype=DTYPE)  # [N] indices or [N, A] vectors
        problem = SurrogateProblem(
            self.policy,
            obs,
            actions,
            adv,
            cfg.fisher_fraction,
            self.torch_generator,
            fisher_dtype=getattr(torch, cfg.fisher_precision),
            kl_scale=1.0 / self.env_info.act_dim if cfg.kl_per_action_dim and not self.env_info.discrete else 1.0,
        )
        if self._overlap():  # torch's intra-op threads are set per thread: the fit takes this thread's number
            fit = self._critic_thread().submit(_threaded, torch.get_num_threads(), self.critic.fit, obs, value_targets)
            step, policy_seconds = _timed(self.policy_step, problem)
            value_fit, value_seconds = fit.result()
        else:
            value_fit, value_seconds = _timed(self.critic.fit, obs, value_targets)
            step, policy_seconds = _timed(self.policy_step, problem)
        stepped = time.perf_counter()

        # 6. Apply it.
        fun_evaluations, fisher_products = problem.n_fun, problem.n_fvp
        FlatParameters.assign(self.policy, step.theta)
        self.iteration += 1
        self.env_steps += batch.size

        # 7. What the iteration produced.
        timings = Timings(
            sampling=sampled - started,
            advantages=advantaged - sampled,
            value=value_seconds,
            policy=policy_seconds,
            env=batch.env_seconds,
            elapsed=stepped - started,
        )
        return Iteration(
            self.iteration,
            self.env_steps,
            batch,
            timings,
            value_fit,
            step,
            entropy=problem.entropy(step.theta),
            fun_evaluations=fun_evaluations,
            fisher_products=fisher_products,
        )

    def _skipped(self, batch: Batch, started: float, sampled: float, usable: int) -> Iteration:
        """The iteration of a batch with fewer than two usable samples (its episodes dropped for non-finite
        rewards or observations): the normalisers, the critic and the policy stay as they were, the steps
        count, and ``step_reason`` says why nothing was learnt."""
        self.iteration += 1
        self.env_steps += batch.size
        reason = "; ".join(batch.dropped_reasons) or "no episode"
        step = PolicyStep(
            FlatParameters.flatten(self.policy),
            math.nan,
            math.nan,
            0.0,
            False,
            f"skipped: {usable} usable samples of {batch.size} ({batch.dropped_episodes} episodes dropped: {reason})",
            0,
            self.details_class.skipped(),
        )
        timings = Timings(sampling=sampled - started, advantages=0.0, value=0.0, policy=0.0, env=batch.env_seconds)
        return Iteration(
            self.iteration,
            self.env_steps,
            batch,
            timings,
            ValueFit(math.nan, math.nan),
            step,
            entropy=math.nan,
            fun_evaluations=0,
            fisher_products=0,
        )

    def policy_step(self, problem: SurrogateProblem) -> PolicyStep:
        """Solve the policy problem of one batch from θ_old (``problem.theta_old``). Override it to observe or
        replace the step: ``problem.twin()`` gives the same problem with fresh counters for a comparison."""
        raise NotImplementedError

    def _ensure_sampler(self) -> SamplerBackend:
        if self._sampler is None:
            info, cfg = self.env_info, self.config
            # Fresh episodes, seeded by where the run is; a checkpoint's env states replace them just below.
            placement = Placement(
                self.env_id,
                cfg.n_envs,
                self.seed + 7919 * self.iteration,
                cfg.sampling_workers(),
                info.action_low,
                info.action_high,
                cfg.ray_address,
            )
            self._sampler = backend_for(cfg).open(placement)
            if self._sampler_state is not None:  # resuming: continue the saved episodes exactly
                self._sampler.set_state(self._sampler_state)
                self._sampler_state = None
        return self._sampler

    # ------------------------------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        return {
            "algo": self.algo,
            "env_id": self.env_id,
            "seed": self.seed,
            "config": self.config.to_dict(),
            "versions": versions(),
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "policy": self.policy.state_dict(),
            "value": self.value.state_dict(),
            "critic": self.critic.state_dict(),
            "normalizer": _to_tensors(self.normalizer.state_dict()),
            "reward_normalizer": _to_tensors(self.reward_normalizer.state_dict()) if self.reward_normalizer else None,
            "numpy_rng": self.rng.bit_generator.state,
            "torch_rng": self.torch_generator.get_state(),
            "sampler": _to_tensors(
                _sealed(self._sampler.get_state() if self._sampler is not None else self._sampler_state)
            ),
        }

    def save(self, path: str | Path) -> None:
        """Write the full training state (networks, normaliser, counters, RNGs) atomically to ``path``."""
        save_checkpoint(path, self.state_dict())

    @classmethod
    def load(cls, path: str | Path, trusted: bool = False, env: str | None = None) -> PolicyOptimizer:
        """Load a model saved by :meth:`save` (``QNTRPO.load`` refuses a TRPO checkpoint and vice versa;
        ``PolicyOptimizer.load`` takes either).

        Nothing in the file is unpickled: it is read with ``torch.load(weights_only=True)``. A checkpoint of
        an env without MuJoCo state carries the env pickled, to continue its episodes exactly; that state is
        used only with ``trusted=True`` (``qntrpo train --resume`` of one's own run directory). Otherwise
        training on starts fresh episodes. MuJoCo states are plain numbers and are always used. ``path`` may
        be a folder holding ``model.pt`` (a finished run directory, or a model folder of ``qntrpo export``).

        Nor does the file's env id run code: an id ``module:EnvId`` would import ``module``, which is done
        only if ``env`` names that same id (``QNTRPO.load(path, env="my_package.envs:MyEnv-v0")``), or if
        this process has imported the module already; otherwise the load is refused in one line
        (:func:`~qntrpo.policy.envs.check_env_id`). Registered ids need no ``env``. An ``env`` other than the
        checkpoint's is refused.
        """
        path = Path(path)
        if path.is_dir():
            if not (path / "model.pt").exists():
                raise CheckpointError(
                    f"{path} holds no model.pt: give a finished run, an exported folder or a .pt file"
                )
            path = path / "model.pt"
        state = load_checkpoint(path)
        algo = str(state.get("algo"))
        target = ALGORITHMS.get(algo) if cls is PolicyOptimizer else cls
        if target is None or target.algo != algo:
            raise CheckpointError(
                f"checkpoint {path} holds a {algo!r} model, not {cls.algo!r}: "
                f"load it with {ALGORITHMS[algo].__name__}.load"
                if algo in ALGORITHMS
                else f"checkpoint {path} names an unknown algorithm {algo!r}"
            )
        saved_env = state.get("env_id")
        if not isinstance(saved_env, str) or not saved_env:
            raise CheckpointError(f"checkpoint {path} names no environment id: it is damaged; use one qntrpo wrote")
        if env is not None and env != saved_env:
            raise ConfigError(
                f"checkpoint {path} holds a model of environment {saved_env!r}, not {env!r}: load it with the "
                "id it was trained on, or load a model of that environment"
            )
        # The file's id imports a module only where the caller named it: checked before anything is built.
        check_env_id(saved_env, read_from=None if env is not None else f"checkpoint {path}")
        try:
            # Where the saved run sampled (n_workers, ray_address) is not the model's: loaded, it samples here.
            outcome = set(target.config_class.outcome_fields())
            saved = saved_hyperparameters(algo, state["config"])
            retired = retired_settings(state["config"])  # such a model evaluates; it refuses to train on
            values = {key: value for key, value in saved.items() if key in outcome}
            config = target.config_class.from_dict({**values, **retired}, retired="ignore")
            agent = target(state["env_id"], seed=int(state["seed"]), config=config)
            agent.load_state_dict(state, trusted)
            agent.retired_settings = retired
            agent.final_only = bool(state.get("final_only"))  # a final policy (pack --final): no training state
        except (KeyError, RuntimeError, TypeError, ValueError) as exc:
            if isinstance(exc, ConfigError):
                raise
            raise CheckpointError(
                f"checkpoint {path} does not match its own configuration ({type(exc).__name__}: {exc})"
            ) from None
        return agent

    def set_sampling(self, config: CommonConfig) -> None:
        """Sample the next batches where ``config`` says (``n_workers``, ``ray_address``: the settings that
        do not change the transitions), keeping every other setting. A resumed run takes them from its new
        command line."""
        placement = {name: getattr(config, name) for name in self.config_class.placement_fields()}
        self.close()
        self.config = _with_workers_resolved(dataclasses.replace(self.config, **placement))

    def load_state_dict(self, state: dict[str, Any], trusted: bool = False) -> None:
        """Restore the training state; pickled env states are used only if ``trusted`` (see :meth:`load`)."""
        self.policy.load_state_dict(state["policy"])
        self.value.load_state_dict(state["value"])
        self.critic.load_state_dict(state.get("critic") or {})
        self.normalizer.load_state_dict(_from_tensors(state["normalizer"]))
        if self.reward_normalizer is not None:
            self.reward_normalizer.load_state_dict(_from_tensors(state["reward_normalizer"]))
        self.rng.bit_generator.state = state["numpy_rng"]
        self.torch_generator.set_state(state["torch_rng"])
        self.iteration, self.env_steps = int(state["iteration"]), int(state["env_steps"])
        if self._sampler is not None:
            self._sampler.close()
            self._sampler = None
        saved = state.get("sampler")
        if not saved or len(saved) != self.config.n_envs:
            saved = None
        elif any(
            "pickle" in env["env"] and not (trusted and is_sealed(env["env"]["pickle"], env["env"].get("seal")))
            for env in saved
        ):
            saved = None  # not made here (no seal of this user's key): never unpickled; fresh episodes
        self._sampler_state = _from_tensors(saved) if saved else None

    def _overlap(self) -> bool:
        """Whether the critic fit runs beside the policy step (``critic_thread``, two cores or more)."""
        return self.config.critic_thread and len(os.sched_getaffinity(0)) >= 2

    def _critic_thread(self) -> ThreadPoolExecutor:
        if self._critic_pool is None:
            self._critic_pool = ThreadPoolExecutor(1, thread_name_prefix="qntrpo-critic")
        return self._critic_pool

    def close(self) -> None:
        if self._sampler is not None:
            self._sampler.close()
            self._sampler = None
        if self._critic_pool is not None:
            self._critic_pool.shutdown()
            self._critic_pool = None


ALGORITHMS: dict[str, type[PolicyOptimizer]] = {}
"""Each algorithm's optimizer class by its name (:attr:`PolicyOptimizer.algo`), filled by :mod:`qntrpo.algos`
from its registry, which lies above the engine: what :meth:`PolicyOptimizer.load` dispatches a checkpoint
by, and :meth:`Iteration.row` takes an algorithm's columns from."""


def _threaded(threads: int, function: Callable[..., T], *args: Any) -> tuple[T, float]:
    """:func:`_timed` in another thread, with ``threads`` intra-op threads as in the thread that asked (the
    same arithmetic, so the same numbers)."""
    torch.set_num_threads(threads)
    return _timed(function, *args)


def _timed(function: Callable[..., T], *args: Any) -> tuple[T, float]:
    """``function(*args)`` and the seconds it took, measured in the thread that runs it."""
    started = time.perf_counter()
    return function(*args), time.perf_counter() - started


def _sealed(states: Any) -> Any:
    """Sampler states with each pickled env sealed under this user's key (:func:`qntrpo.io.seal`)."""
    if not states:
        return states
    out = []
    for state in states:
        env = state.get("env") if isinstance(state, dict) else None
        if isinstance(env, dict) and isinstance(env.get("pickle"), bytes):
            state = {**state, "env": {**env, "seal": seal(env["pickle"])}}
        out.append(state)
    return out


def _to_tensors(value: Any) -> Any:
    """NumPy arrays to tensors, recursively, so that checkpoints load with ``weights_only=True``."""
    if isinstance(value, np.ndarray):
        return torch.from_numpy(value.copy())
    if isinstance(value, dict):
        return {k: _to_tensors(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_to_tensors(v) for v in value]
    return value


def _from_tensors(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        return value.numpy()
    if isinstance(value, dict):
        return {k: _from_tensors(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_from_tensors(v) for v in value]
    return value
