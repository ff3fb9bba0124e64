"""QNTRPO as a Stable-Baselines3 algorithm: sb3-contrib's TRPO with its policy step replaced by QNTRM.

``qntrpo.sb3.QNTRPO`` is sb3-contrib's :class:`~sb3_contrib.TRPO` (rollouts, GAE, the critic's Adam
epochs, logging, callbacks, ``save``/``load``, VecEnvs and ``VecNormalize``) whose ``train()`` takes the
policy step with :func:`qntrpo.rl.steps.qntrpo_step`, the same function our own engine calls, on the
rollout's surrogate problem. So sb3-contrib's TRPO and this class differ in the policy step only.
Install with ``pip install 'qntrpo[sb3]'``::

    from qntrpo.sb3 import QNTRPO

    model = QNTRPO("MlpPolicy", "Hopper-v5", max_radius=0.1, verbose=1)
    model.learn(1_000_000)

Every QNTRM setting is a keyword argument named as in :class:`qntrpo.QNTRPOConfig` (``inner_iterations``,
``max_radius``, ``initial_radius``, ``accept_ratio``, ``expand_ratio``, ``shrink_factor``, ``expand_factor``,
``min_curvature``, ``curvature_test``, ``scale_initial_hessian``, ``trust_region``, ``initial_hessian``,
``bfgs_cg_iterations``, ``final_kl_limit``, ``holdout_fraction``, ``inner_kl_limit``, ``ratio_limit``,
``guard_stop``, ``log_std_step``, ``entropy_drop_limit``), with the paper's value as its default, as
sb3-contrib's TRPO keeps the paper's defaults and rl-zoo's files hold the tuned ones
(``hyperparams/qntrpo.yml``); the damping of the metric is TRPO's ``cg_damping`` and its CG iterations TRPO's
``cg_max_steps``. The KL is measured as sb3-contrib measures it (per action dimension for Box actions). The
solver's diagnostics are logged under ``train/`` (``inner_accepted``, ``bfgs_updates``, ``steps_qn``,
``steps_dogleg``, ``steps_gd``, ``final_radius``, ``kl_divergence``).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from sb3_contrib import TRPO
from stable_baselines3.common.distributions import Distribution, kl_divergence
from stable_baselines3.common.utils import explained_variance
from torch import nn
from torch.func import functional_call
from torch.nn import functional as F

from .errors import ConfigError
from .rl.config import QNTRPO_STEP_SETTINGS, QNTRPOConfig
from .rl.objective import Surrogate
from .rl.steps import QNTRMDetails, qntrpo_step


class _Distribution(nn.Module):
    """The policy's action distribution as a module's output, so that ``functional_call`` can evaluate it
    at any parameter vector without touching the policy's own parameters."""

    def __init__(self, policy: nn.Module):
        super().__init__()
        self.policy = policy

    def forward(self, obs: torch.Tensor) -> Distribution:
        return self.policy.get_distribution(obs)  # type: ignore[operator]


class _RolloutProblem(Surrogate):
    """The surrogate problem of one rollout for :func:`qntrpo_step`, on the flat vector θ of the actor's
    parameters (in float64 for the solver; the policy computes in its own dtype)."""

    def __init__(
        self,
        policy: nn.Module,
        names: list[str],
        obs: torch.Tensor,
        actions: torch.Tensor,
        old_log_prob: torch.Tensor,
        advantages: torch.Tensor,
    ):
        self.module, self.names = _Distribution(policy), names
        params = dict(policy.named_parameters())
        self.shapes = [params[n].shape for n in names]
        self.dtype = params[names[0]].dtype
        self.theta_old = torch.cat([params[n].detach().reshape(-1) for n in names]).to(torch.float64)
        self.log_std_rows = torch.zeros(0, dtype=torch.long)
        if "log_std" in names:
            start = sum(params[n].numel() for n in names[: names.index("log_std")])
            self.log_std_rows = torch.arange(start, start + params["log_std"].numel())
        self.obs, self.actions, self.old_log_prob, self.advantages = obs, actions, old_log_prob, advantages
        with torch.no_grad():
            self.old = self._distribution(self.theta_old, obs)
        self.n_fun = self.n_fvp = 0

    def _distribution(self, theta: torch.Tensor, obs: torch.Tensor) -> Distribution:
        pieces = theta.to(self.dtype).split([int(np.prod(s)) for s in self.shapes])
        params = {f"policy.{n}": p.view(s) for n, p, s in zip(self.names, pieces, self.shapes)}
        # SB3's policy returns one Distribution object that every call re-fills: a copy keeps this one.
        return copy.copy(functional_call(self.module, params, (obs,)))

    def _loss(self, theta: torch.Tensor) -> torch.Tensor:
        dist = self._distribution(theta, self.obs)
        ratio = torch.exp(dist.log_prob(self.actions) - self.old_log_prob)
        return -(ratio * self.advantages).mean()

    def kl(self, theta: torch.Tensor) -> float:
        """KL(π_old ‖ π_θ), averaged as sb3-contrib's TRPO averages it."""
        with torch.no_grad():
            return float(kl_divergence(self.old, self._distribution(theta, self.obs)).mean())

    def log_ratio(self, theta: torch.Tensor) -> torch.Tensor:
        """log π_θ(a_i|s_i) − log π_old(a_i|s_i) for every sample."""
        with torch.no_grad():
            return self._distribution(theta, self.obs).log_prob(self.actions) - self.old_log_prob

    def fisher_at(self, theta: torch.Tensor) -> Any:
        """v ↦ ∇²KL(π_θ ‖ π_θ')|θ'=θ · v by double back-propagation, from a graph built here at θ."""
        at = theta.detach().clone().requires_grad_(True)
        with torch.no_grad():
            fixed = self._distribution(theta, self.obs)
        (grad,) = torch.autograd.grad(
            kl_divergence(fixed, self._distribution(at, self.obs)).mean(), at, create_graph=True
        )

        def product(v: torch.Tensor) -> torch.Tensor:
            self.n_fvp += 1
            (hv,) = torch.autograd.grad(grad @ v.to(grad.dtype), at, retain_graph=True)
            return hv.to(torch.float64)

        return product

    def restricted(self, rows: torch.Tensor) -> _RolloutProblem:
        other = object.__new__(_RolloutProblem)
        other.__dict__.update(self.__dict__)
        other.obs, other.actions = self.obs[rows], self.actions[rows]
        other.old_log_prob, other.advantages = self.old_log_prob[rows], self.advantages[rows]
        with torch.no_grad():
            other.old = self._distribution(self.theta_old, other.obs)
        other.n_fun = other.n_fvp = 0
        return other


class QNTRPO(TRPO):
    """sb3-contrib's TRPO with QNTRM as its policy step (see the module docstring for the arguments)."""

    def __init__(
        self,
        policy: Any,
        env: Any,
        *,
        inner_iterations: int = 10,
        max_radius: float = 0.1,
        initial_radius: float = 0.01,
        accept_ratio: float = 0.1,
        expand_ratio: float = 0.75,
        shrink_factor: float = 0.3,
        expand_factor: float = 2.0,
        min_curvature: float = 1e-3,
        curvature_test: str = "absolute",
        scale_initial_hessian: bool = False,
        trust_region: str = "norm",
        initial_hessian: str = "identity",
        bfgs_cg_iterations: int = 50,
        final_kl_limit: float | None = None,
        holdout_fraction: float = 0.0,
        inner_kl_limit: float | None = None,
        ratio_limit: float | None = None,
        guard_stop: bool = False,
        log_std_step: str = "qntrm",
        entropy_drop_limit: float | None = None,
        **trpo_kwargs: Any,
    ):
        qntrm = {name: value for name, value in locals().items() if name in QNTRPO_STEP_SETTINGS}
        self.qntrm_settings = qntrm
        self._config(trpo_kwargs.get("cg_damping", 0.1), trpo_kwargs.get("cg_max_steps", 15))  # refuse bad input first
        super().__init__(policy, env, **trpo_kwargs)

    def _setup_model(self) -> None:
        """sb3-contrib's, then the check that needs the action space (``load`` sets the model up here too)."""
        super()._setup_model()
        if isinstance(self.action_space, spaces.Box) and not self.use_sde:
            return
        for name in self._config(self.cg_damping, self.cg_max_steps).gaussian_only_settings():
            raise ConfigError(
                f"qntrpo.sb3.QNTRPO: {name} acts on the state-independent log-std of a Gaussian policy, "
                f"so it needs Box actions and use_sde=False: remove {name}",
                (name,),
            )

    def _config(self, damping: float, cg_steps: int) -> QNTRPOConfig:
        try:
            config = QNTRPOConfig.from_dict({**self.qntrm_settings, "cg_damping": damping, "cg_iterations": cg_steps})
        except ConfigError as exc:
            raise ConfigError(f"qntrpo.sb3.QNTRPO: {exc}", exc.names) from None
        assert isinstance(config, QNTRPOConfig)
        return config

    def _actor_parameters(self) -> list[str]:
        """The parameters of the action distribution (sb3-contrib's rule: all but the value function's)."""
        return [name for name, p in self.policy.named_parameters() if "value" not in name and p.requires_grad]

    def train(self) -> None:
        """One policy step by QNTRM on the rollout, then sb3-contrib's critic epochs."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        config = self._config(self.cg_damping, self.cg_max_steps)
        names = self._actor_parameters()
        rollout = next(iter(self.rollout_buffer.get(batch_size=None)))
        obs, actions = rollout.observations[:: self.sub_sampling_factor], rollout.actions[:: self.sub_sampling_factor]
        if isinstance(self.action_space, spaces.Discrete):
            actions = actions.long().flatten()
        advantages = rollout.advantages[:: self.sub_sampling_factor]
        if self.normalize_advantage:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        problem = _RolloutProblem(
            self.policy, names, obs, actions, rollout.old_log_prob[:: self.sub_sampling_factor], advantages
        )
        generator = torch.Generator().manual_seed(int(self.num_timesteps))
        step = qntrpo_step(problem, config.qntrm_options(), generator=generator, **config.step_guards())
        with torch.no_grad():
            params = dict(self.policy.named_parameters())
            pieces = step.theta.split([params[n].numel() for n in names])
            for name, piece in zip(names, pieces):
                params[name].copy_(piece.view_as(params[name]).to(params[name].dtype))

        value_losses = []
        for _ in range(self.n_critic_updates):  # sb3-contrib's critic update, unchanged
            for data in self.rollout_buffer.get(self.batch_size):
                value_loss = F.mse_loss(data.returns, self.policy.predict_values(data.observations).flatten())
                value_losses.append(value_loss.item())
                self.policy.optimizer.zero_grad()
                value_loss.backward()
                for name, param in self.policy.named_parameters():
                    if name in names:
                        param.grad = None  # the actor moves only by the policy step
                self.policy.optimizer.step()

        self._n_updates += 1
        details: QNTRMDetails = step.details  # type: ignore[assignment]
        self.logger.record("train/policy_objective", step.surrogate_after)
        self.logger.record("train/kl_divergence_loss", step.kl)
        self.logger.record("train/value_loss", float(np.mean(value_losses)))
        self.logger.record(
            "train/explained_variance",
            float(explained_variance(self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten())),
        )
        self.logger.record("train/is_line_search_success", float(step.accepted))
        for field in dataclasses.fields(details):
            value = getattr(details, field.name)
            if not isinstance(value, str):
                self.logger.record(f"train/{field.name}", value)
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", torch.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
