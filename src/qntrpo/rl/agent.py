"""The training loop shared by TRPO and QNTRPO, and their public classes.

One iteration, top to bottom (:meth:`PolicyOptimizer.train_iteration`):

1. collect ``batch_size`` environment steps with the current policy (:class:`~qntrpo.rl.sampler.Sampler`);
2. compute GAE(γ, λ) advantages with the current value function, bootstrapping time-limit truncations
   and unfinished episodes from V of the next observation and terminations from 0;
3. update the observation normaliser with the batch, then fit V to the GAE returns Â + V (L-BFGS);
4. take the policy step — :func:`~qntrpo.rl.steps.trpo_step` or :func:`~qntrpo.rl.steps.qntrpo_step`,
   the only difference between the two algorithms;
5. log one row of diagnostics.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Callable, ClassVar

import numpy as np
import torch

from .. import __version__
from ..io import CheckpointError, load_checkpoint, save_checkpoint
from .config import CommonConfig, ConfigError, QNTRPOConfig, TRPOConfig
from .envs import EnvInfo, inspect_env, make_env
from .objective import FlatParameters, SurrogateProblem
from .policies import DTYPE, CategoricalPolicy, GaussianPolicy, ValueFunction
from .sampler import (Batch, BehaviourPolicy, IdentityNormalizer, ParallelSampler, RunningMeanStd, Sampler,
                      compute_gae)
from .steps import TRPOStepOptions, qntrpo_step, trpo_step

Callback = Callable[[dict[str, Any]], None]


def versions() -> dict[str, str]:
    import gymnasium
    import mujoco

    return {"qntrpo": __version__, "torch": str(torch.__version__), "gymnasium": str(gymnasium.__version__),
            "mujoco": str(mujoco.__version__), "numpy": str(np.__version__)}


class PolicyOptimizer:
    """Base class of :class:`TRPO` and :class:`QNTRPO`.

    Args:
        env: a Gymnasium environment id with a Box observation space and Box or Discrete actions.
        seed: seeds network initialisation, action sampling and the environments.
        **hyperparameters: any field of the algorithm's config class (:class:`~qntrpo.rl.config.TRPOConfig`
            or :class:`~qntrpo.rl.config.QNTRPOConfig`); invalid values raise ConfigError before anything is built.
    """

    algo: ClassVar[str]
    config_class: ClassVar[type[CommonConfig]]

    def __init__(self, env: str, seed: int = 0, **hyperparameters: Any):
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {seed!r}: e.g. --seed 0")
        self.config = self.config_class.from_dict(hyperparameters)
        self.env_info: EnvInfo = inspect_env(env)
        self.env_id, self.seed = env, seed
        cfg = self.config
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            if self.env_info.discrete:
                self.policy = CategoricalPolicy(self.env_info.obs_dim, self.env_info.act_dim, cfg.hidden_sizes)
            else:
                self.policy = GaussianPolicy(self.env_info.obs_dim, self.env_info.act_dim, cfg.hidden_sizes)
            self.value = ValueFunction(self.env_info.obs_dim, cfg.hidden_sizes)
        self.policy.to(DTYPE)
        self.value.to(DTYPE)
        self.normalizer = (RunningMeanStd(self.env_info.obs_dim, clip=cfg.obs_clip) if cfg.normalize_obs
                           else IdentityNormalizer(self.env_info.obs_dim))
        self.rng = np.random.default_rng(seed)
        self.torch_generator = torch.Generator().manual_seed(seed)
        self.iteration = 0
        self.env_steps = 0
        self._sampler: Sampler | ParallelSampler | None = None
        self.time_physics = False  # benchmarks set it to time mujoco.mj_step inside sampling
        self._sampler_state: list[dict] | None = None  # env states from a checkpoint, applied when sampling starts

    # ----------------------------------------------------------------------------------------------- acting
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions for raw observations ([D] or [N, D]); Box actions are clipped to the action bounds."""
        return self._predict(BehaviourPolicy.from_module(self.policy), obs, deterministic)

    def _predict(self, behaviour: BehaviourPolicy, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        single = obs.ndim == 1
        norm = self.normalizer.normalize(obs.reshape(-1, self.env_info.obs_dim))
        action = behaviour.act(norm, [self.rng] * norm.shape[0], deterministic)
        if not self.env_info.discrete:
            action = np.clip(action, self.env_info.action_low, self.env_info.action_high)
        return action[0] if single else action

    def evaluate(self, episodes: int = 10, seed: int | None = None, deterministic: bool = True) -> list[float]:
        """Returns of ``episodes`` full episodes on a fresh environment (normaliser frozen)."""
        env = make_env(self.env_id)
        behaviour = BehaviourPolicy.from_module(self.policy)  # the weights once, not at every step
        base = (self.seed + 1_000_003) if seed is None else seed
        returns = []
        try:
            for episode in range(episodes):
                obs, _ = env.reset(seed=base + episode)
                total, done = 0.0, False
                while not done:
                    obs, reward, terminated, truncated, _ = env.step(self._predict(behaviour, obs, deterministic))
                    total += float(reward)
                    done = terminated or truncated
                returns.append(total)
        finally:
            env.close()
        return returns

    # --------------------------------------------------------------------------------------------- training
    @property
    def steps_per_env(self) -> int:
        return math.ceil(self.config.batch_size / self.config.n_envs)

    def _ensure_sampler(self) -> Sampler | ParallelSampler:
        if self._sampler is None:
            info, cfg = self.env_info, self.config
            # Fresh episodes, seeded by where the run is; a checkpoint's env states replace them just below.
            seed = self.seed + 7919 * self.iteration
            if cfg.n_workers > 1:
                self._sampler = ParallelSampler(self.env_id, cfg.n_envs, seed, cfg.n_workers,
                                                info.action_low, info.action_high, self.time_physics)
            else:
                self._sampler = Sampler(self.env_id, cfg.n_envs, seed, info.action_low, info.action_high,
                                        self.time_physics)
            if self._sampler_state is not None:  # resuming: continue the saved episodes exactly
                self._sampler.set_state(self._sampler_state)
                self._sampler_state = None
        return self._sampler

    def learn(self, total_steps: int, callback: Callback | None = None) -> "PolicyOptimizer":
        """Train until ``total_steps`` environment steps have been collected in all (whole iterations).

        ``callback(row)`` is called after every iteration with the logged row (see :meth:`train_iteration`).
        """
        if isinstance(total_steps, bool) or not isinstance(total_steps, int) or total_steps < 1:
            raise ConfigError(f"total_steps must be a positive integer, got {total_steps!r}: e.g. --total-steps 100000")
        while self.env_steps < total_steps:
            row = self.train_iteration()
            if callback is not None:
                callback(row)
        return self

    def train_iteration(self) -> dict[str, Any]:
        """Run one iteration and return its log row."""
        batch, problem, info = self.collect_problem()

        # 4. Policy step: the one place where TRPO and QNTRPO differ.
        started = time.perf_counter()
        theta, step_info = self.policy_step(problem)
        return self.finish_iteration(batch, problem, info, theta, step_info, time.perf_counter() - started)

    def finish_iteration(self, batch: Batch, problem: SurrogateProblem, info: dict[str, float], theta: torch.Tensor,
                         step_info: dict[str, Any], time_policy: float) -> dict[str, Any]:
        """Take the policy step ``theta`` that solved ``problem`` (from ``collect_problem``), advance the
        iteration and env-step counters, and return the iteration's log row. ``time_policy`` (s) is the time
        the step took; ``train_iteration`` is ``collect_problem`` + ``policy_step`` + this."""
        FlatParameters.assign(self.policy, theta)
        entropy = problem.entropy(theta)
        self.iteration += 1
        self.env_steps += batch.size
        ep_returns, ep_lengths = batch.episode_returns, batch.episode_lengths
        row: dict[str, Any] = {
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "episodes": len(ep_returns),
            "dropped_episodes": batch.dropped_episodes,
            "dropped_reason": "; ".join(batch.dropped_reasons),
            "return_mean": float(np.mean(ep_returns)) if ep_returns else math.nan,
            "return_median": float(np.median(ep_returns)) if ep_returns else math.nan,
            "length_mean": float(np.mean(ep_lengths)) if ep_lengths else math.nan,
            "length_median": float(np.median(ep_lengths)) if ep_lengths else math.nan,
            "time_total": info["time_sampling"] + info["time_advantages"] + info["time_value"] + time_policy,
            "time_sampling": info["time_sampling"],
            "time_advantages": info["time_advantages"],
            "time_value": info["time_value"],
            "time_policy": time_policy,
            "time_env": batch.env_seconds,
            "entropy": entropy,
            "value_loss_before": info["value_loss_before"],
            "value_loss": info["value_loss"],
            "fun_evaluations": problem.n_fun,
            "fisher_products": problem.n_fvp,
            **step_info,
        }
        return row

    def collect_problem(self) -> tuple[Batch, SurrogateProblem, dict[str, float]]:
        """Steps 1–3 of an iteration: sample, compute advantages, fit V. Returns the batch, the policy
        problem for step 4 (not yet solved) and the timings (s) and value losses of the steps."""
        cfg = self.config
        sampler = self._ensure_sampler()
        t_start = time.perf_counter()

        # 1. Sampling.
        batch = sampler.collect(BehaviourPolicy.from_module(self.policy), self.normalizer, self.steps_per_env)
        t_sampled = time.perf_counter()

        # 2. Advantages, with the value function before this iteration's fit. Steps of dropped episodes
        # (non-finite rewards or observations) leave the batch here.
        advantages, returns, values = self._advantages(batch)
        keep = batch.valid.reshape(-1)
        self.normalizer.update(batch.raw_obs.reshape(batch.size, -1)[keep])
        t_advantages = time.perf_counter()

        obs = torch.as_tensor(batch.obs.reshape(batch.size, -1)[keep], dtype=DTYPE)
        flat_actions = batch.actions.reshape(batch.size, -1)[keep]
        actions = torch.as_tensor(flat_actions.squeeze(-1) if self.env_info.discrete else flat_actions, dtype=DTYPE)
        returns = returns.reshape(-1)[keep]
        adv = torch.as_tensor(advantages.reshape(-1)[keep], dtype=DTYPE)
        if cfg.normalize_advantages:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)

        # 3. Value fit on the GAE returns.
        value_loss_before, value_loss = self._fit_value(obs, torch.as_tensor(returns, dtype=DTYPE))
        t_value = time.perf_counter()

        problem = SurrogateProblem(self.policy, obs, actions, adv, cfg.fisher_fraction, self.torch_generator,
                                   fisher_dtype=getattr(torch, cfg.fisher_precision), clip=cfg.surrogate_clip,
                                   entropy_coef=cfg.entropy_coef)
        info = {"time_sampling": t_sampled - t_start, "time_advantages": t_advantages - t_sampled,
                "time_value": t_value - t_advantages, "value_loss_before": value_loss_before, "value_loss": value_loss}
        return batch, problem, info

    def _advantages(self, batch: Batch) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        T, E, D = batch.obs.shape
        with torch.no_grad():
            stacked = np.concatenate([batch.obs.reshape(-1, D), batch.final_obs.reshape(-1, D), batch.last_obs])
            v = self.value(torch.as_tensor(stacked, dtype=DTYPE)).numpy()
        values = v[: T * E].reshape(T, E)
        final_values = v[T * E: 2 * T * E].reshape(T, E)
        next_values = np.concatenate([values[1:], v[2 * T * E:].reshape(1, E)])
        done = batch.terminated | batch.truncated
        next_values = np.where(done, final_values, next_values)
        advantages = compute_gae(batch.rewards, values, next_values, batch.terminated, done,
                                 self.config.gamma, self.config.gae_lambda)
        return advantages, advantages + values, values

    def _fit_value(self, obs: torch.Tensor, targets: torch.Tensor) -> tuple[float, float]:
        cfg = self.config
        weights = [p for name, p in self.value.named_parameters() if name.endswith("weight")]
        optimizer = torch.optim.LBFGS(self.value.parameters(), lr=1.0, max_iter=cfg.value_iterations,
                                      line_search_fn="strong_wolfe")

        def closure() -> torch.Tensor:
            optimizer.zero_grad()
            loss = (self.value(obs) - targets).pow(2).mean() + cfg.value_l2 * sum(w.pow(2).sum() for w in weights)
            loss.backward()
            return loss

        with torch.no_grad():
            before = float((self.value(obs) - targets).pow(2).mean())
        optimizer.step(closure)
        with torch.no_grad():
            after = float((self.value(obs) - targets).pow(2).mean())
        return before, after

    def policy_step(self, problem: SurrogateProblem) -> tuple[torch.Tensor, dict[str, Any]]:
        raise NotImplementedError

    # ------------------------------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        return {
            "algo": self.algo, "env_id": self.env_id, "seed": self.seed, "config": self.config.to_dict(),
            "versions": versions(), "iteration": self.iteration, "env_steps": self.env_steps,
            "policy": self.policy.state_dict(), "value": self.value.state_dict(),
            "normalizer": _to_tensors(self.normalizer.state_dict()),
            "numpy_rng": self.rng.bit_generator.state,
            "torch_rng": self.torch_generator.get_state(),
            "sampler": _to_tensors(self._sampler.get_state() if self._sampler is not None else self._sampler_state),
        }

    def save(self, path: str | Path) -> None:
        """Write the full training state (networks, normaliser, counters, RNGs) atomically to ``path``."""
        save_checkpoint(path, self.state_dict())

    @classmethod
    def load(cls, path: str | Path) -> "PolicyOptimizer":
        """Load a model saved by :meth:`save` (``QNTRPO.load`` refuses a TRPO checkpoint and vice versa;
        ``PolicyOptimizer.load`` takes either)."""
        state = load_checkpoint(path)
        algo = state.get("algo")
        target = ALGORITHMS.get(algo) if cls is PolicyOptimizer else cls
        if target is None or target.algo != algo:
            raise CheckpointError(f"checkpoint {path} holds a {algo!r} model, not {cls.algo!r}: "
                                  f"load it with {ALGORITHMS[algo].__name__}.load" if algo in ALGORITHMS
                                  else f"checkpoint {path} names an unknown algorithm {algo!r}")
        try:
            agent = target(state["env_id"], seed=int(state["seed"]), **state["config"])
            agent.load_state_dict(state)
        except (KeyError, RuntimeError, TypeError, ValueError) as exc:
            if isinstance(exc, ConfigError):
                raise
            raise CheckpointError(f"checkpoint {path} does not match its own configuration ({type(exc).__name__}: {exc})") from None
        return agent

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.policy.load_state_dict(state["policy"])
        self.value.load_state_dict(state["value"])
        self.normalizer.load_state_dict(_from_tensors(state["normalizer"]))
        self.rng.bit_generator.state = state["numpy_rng"]
        self.torch_generator.set_state(state["torch_rng"])
        self.iteration, self.env_steps = int(state["iteration"]), int(state["env_steps"])
        if self._sampler is not None:
            self._sampler.close()
            self._sampler = None
        saved = state.get("sampler")
        self._sampler_state = _from_tensors(saved) if saved and len(saved) == self.config.n_envs else None

    def close(self) -> None:
        if self._sampler is not None:
            self._sampler.close()
            self._sampler = None


class TRPO(PolicyOptimizer):
    """Trust Region Policy Optimization (Schulman et al., 2015) on the shared training loop."""

    algo = "trpo"
    config_class = TRPOConfig
    config: TRPOConfig

    def policy_step(self, problem: SurrogateProblem) -> tuple[torch.Tensor, dict[str, Any]]:
        cfg = self.config
        return trpo_step(problem, TRPOStepOptions(
            max_kl=cfg.max_kl, damping=cfg.cg_damping, cg_max_iter=cfg.cg_iterations,
            line_search_steps=cfg.line_search_steps, line_search_shrink=cfg.line_search_shrink,
            accept_ratio=cfg.line_search_accept))


class QNTRPO(PolicyOptimizer):
    """Quasi-Newton Trust Region Policy Optimization (Jha, Raghunathan & Romeres, CoRL 2019)."""

    algo = "qntrpo"
    config_class = QNTRPOConfig
    config: QNTRPOConfig

    def policy_step(self, problem: SurrogateProblem) -> tuple[torch.Tensor, dict[str, Any]]:
        return qntrpo_step(problem, self.config.qntrm_options(), self.config.final_kl_limit)


ALGORITHMS: dict[str, type[PolicyOptimizer]] = {"trpo": TRPO, "qntrpo": QNTRPO}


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
