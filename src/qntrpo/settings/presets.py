"""Named bundles of settings: ``QNTRPO(env, preset="zoo", ...)`` and ``qntrpo train --preset zoo ...``.

A preset gives values for some fields; what it does not set keeps the config's default, and what the user
gives explicitly overrides it (defaults < preset < explicit). A field a preset sets that the algorithm does
not have (``max_kl`` for QNTRPO) is left out. A preset may make exceptions per task, keyed by the env id's
name before the version (``HalfCheetah`` for ``HalfCheetah-v5``). ``qntrpo presets`` prints them.

* ``default`` — the config's defaults, the best configuration measured at 1M steps (the fair-test study,
  docs/results/index.md): the engine of sb3-contrib's tuned TRPO (the ``zoo`` preset's values without its
  HalfCheetah exception) and, for QNTRPO, δ̄ 0.4 and K 10 with the inner KL guard and the final KL check
  at 0.01 per action dimension, the ratio guard at 20 and the guard stop, and a BFGS model that learns
  (Powell's damping, B₀ = σI rescaled by the first pair).
* ``paper`` — the paper's settings exactly: batch 15000, λ 0.97, the L-BFGS critic, the Fisher on the
  whole batch, δ̄ 0.1, no final KL check and none of the guards, and BFGS's test sᵀy ≥ κ = 1e-3 with
  B₀ = I. These were the defaults until the fair test; a spec written for them names ``preset: paper``
  with ``fisher_fraction: 0.2``.
* ``zoo`` — rl-baselines3-zoo's MuJoCo settings for sb3-contrib's TRPO (``hyperparams/trpo.yml``), with
  the parts of sb3-contrib's step that differ from ours (line search, initialisation; ``docs/design.md``,
  "Parity with sb3-contrib's TRPO"): 2 envs × 1024 steps, λ 0.95, observation (clip 10) and reward
  normalisation, an Adam critic (20 epochs of minibatch 128 at 1e-3), CG 25 with damping 0.1, the Fisher
  on the whole batch, target KL 0.01 (HalfCheetah 0.04) measured as sb3-contrib measures it for Box
  actions, per action dimension (``kl_per_action_dim``). rl-zoo has no QNTRPO, so for QNTRPO it is that
  engine with the paper's QNTRM step and BFGS model. It is derived from :data:`ZOO_TRPO_MUJOCO` (rl-zoo's
  settings in SB3's names, which the ``sb3-trpo`` peer runs as they are) and :data:`SB3_CONTRIB_TRPO`.

A run saved before one of its settings existed ran without it; :func:`saved_hyperparameters` reads such a
setting as the ``paper`` preset's value, the one it had then (every option was added off, and the
defaults were the paper's until they became the measured best).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError
from .config import CONFIGS


@dataclass(frozen=True)
class Preset:
    name: str
    summary: str
    values: dict[str, Any]
    per_env: dict[str, dict[str, Any]] = field(default_factory=dict)

    def resolve(self, algo: str, env_id: str) -> dict[str, Any]:
        """The values this preset sets for ``algo`` on ``env_id``."""
        names = set(CONFIGS[algo].field_names())
        task = env_id.split(":")[-1].split("-")[0]
        merged = {**self.values, **self.per_env.get(task, {})}
        return {k: v for k, v in merged.items() if k in names}


# QNTRPO's step as the paper gives it: the guards off, δ̄ 0.1, the paper's BFGS model.
_PAPER_QNTRPO_STEP: dict[str, Any] = {
    "max_radius": 0.1,
    "curvature_test": "absolute",
    "scale_initial_hessian": False,
    "final_kl_limit": None,
    "inner_kl_limit": None,
    "ratio_limit": None,
    "guard_stop": False,
}

# rl-baselines3-zoo's settings of sb3-contrib's TRPO on MuJoCo (its hyperparams/trpo.yml), in SB3's names,
# and its tuned exceptions by task: the one statement of them. The sb3-trpo peer runs them as they are
# (zoo_hyperparameters); the zoo preset is them in this library's names (ZOO_NAMES: n_envs × n_steps is the
# batch, SB3's critic minibatch our value_minibatch, 1 / sub_sampling_factor the Fisher's share of the batch).
ZOO_TRPO_MUJOCO: dict[str, Any] = {
    "n_envs": 2,
    "n_steps": 1024,
    "batch_size": 128,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "sub_sampling_factor": 1,
    "cg_max_steps": 25,
    "cg_damping": 0.1,
    "n_critic_updates": 20,
    "learning_rate": 1e-3,
    "target_kl": 0.01,
}
ZOO_TRPO_EXCEPTIONS: dict[str, dict[str, Any]] = {"HalfCheetah": {"target_kl": 0.04}, "Swimmer": {"gamma": 0.9999}}
ZOO_NAMES: dict[str, str] = {  # SB3's name → ours, where the value carries over as it is
    "n_envs": "n_envs",
    "gamma": "gamma",
    "gae_lambda": "gae_lambda",
    "batch_size": "value_minibatch",
    "cg_max_steps": "cg_iterations",
    "cg_damping": "cg_damping",
    "n_critic_updates": "value_epochs",
    "learning_rate": "value_lr",
    "target_kl": "max_kl",
}
# What sb3-contrib's TRPO does under rl-zoo's settings that they do not name (docs/design.md, "Parity with
# sb3-contrib's TRPO"): rl-zoo's `normalize: true` is VecNormalize with its clips of 10, the policy's last
# layer is initialised with gain 0.01, the critic is fitted with Adam, the line search and the KL are
# sb3-contrib's own.
SB3_CONTRIB_TRPO: dict[str, Any] = {
    "normalize_obs": True,
    "obs_clip": 10.0,
    "normalize_reward": True,
    "reward_clip": 10.0,
    "policy_head_gain": 0.01,
    "value_fit": "adam",
    "line_search_steps": 10,
    "line_search_shrink": 0.8,
    "line_search_accept": 0.0,
    "kl_tolerance": 1.0,
    "kl_per_action_dim": True,
}


def zoo_hyperparameters(env_id: str) -> dict[str, Any]:
    """rl-zoo's settings of sb3-contrib's TRPO for ``env_id``, in SB3's names (its exceptions applied)."""
    return {**ZOO_TRPO_MUJOCO, **ZOO_TRPO_EXCEPTIONS.get(env_id.split(":")[-1].split("-")[0], {})}


def _in_our_names(zoo: dict[str, Any]) -> dict[str, Any]:
    """rl-zoo's settings ``zoo`` (SB3's names) as this library's hyperparameters."""
    ours = {ZOO_NAMES[key]: value for key, value in zoo.items() if key in ZOO_NAMES}
    if "n_steps" in zoo:
        ours["batch_size"] = zoo["n_envs"] * zoo["n_steps"]
    if "sub_sampling_factor" in zoo:
        ours["fisher_fraction"] = 1.0 / zoo["sub_sampling_factor"]
    return ours


PRESETS: dict[str, Preset] = {
    preset.name: preset
    for preset in (
        Preset(
            "default",
            "the library defaults: the best measured configuration (the zoo engine; QNTRPO with its KL and ratio "
            "guards, the guard stop and Powell-damped BFGS)",
            {},
        ),
        Preset(
            "paper",
            "the paper's settings exactly (batch 15000, λ 0.97, L-BFGS critic, full-batch Fisher, no final KL check)",
            {
                "batch_size": 15000,
                "n_envs": 8,
                "gamma": 0.99,
                "gae_lambda": 0.97,
                "normalize_obs": True,
                "obs_clip": 5.0,
                "normalize_reward": False,
                "kl_per_action_dim": False,
                "policy_head_gain": None,
                "value_fit": "lbfgs",
                "value_iterations": 25,
                "value_l2": 1e-3,
                "cg_iterations": 10,
                "cg_damping": 0.1,
                "fisher_fraction": 1.0,
                "max_kl": 0.01,
                "line_search_steps": 10,
                "line_search_shrink": 0.5,
                "line_search_accept": 0.1,
                "kl_tolerance": 1.5,
                "inner_iterations": 10,
                "initial_radius": 0.01,
                "min_curvature": 1e-3,
                **_PAPER_QNTRPO_STEP,
            },
        ),
        Preset(
            "zoo",
            "rl-zoo's MuJoCo settings of sb3-contrib's TRPO (2 × 1024 steps, λ 0.95, normalised rewards, Adam critic)",
            {**_in_our_names(ZOO_TRPO_MUJOCO), **SB3_CONTRIB_TRPO, **_PAPER_QNTRPO_STEP},
            per_env={task: _in_our_names(values) for task, values in ZOO_TRPO_EXCEPTIONS.items()},
        ),
    )
}


def resolve(preset: str | None, algo: str, env_id: str, given: dict[str, Any]) -> dict[str, Any]:
    """The hyperparameters of a run: ``preset``'s values for ``algo`` and ``env_id``, then ``given`` on top."""
    if preset is None:
        return dict(given)
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}: choose one of {', '.join(PRESETS)}")
    return {**PRESETS[preset].resolve(algo, env_id), **given}


def saved_hyperparameters(algo: str, saved: dict[str, Any]) -> dict[str, Any]:
    """A run's saved hyperparameters with every setting it predates at the value it ran with: the ``paper``
    preset's (the module docstring). A setting the paper preset leaves to the config keeps its default."""
    return {**PRESETS["paper"].resolve(algo, "any"), **saved}


def describe() -> str:
    """Every preset with its values, as ``qntrpo presets`` prints them."""
    lines = []
    for p in PRESETS.values():
        lines.append(f"{p.name}: {p.summary}")
        for key, value in p.values.items():
            lines.append(f"    {key} = {'none' if value is None else value}")
        for task, over in p.per_env.items():
            lines.append(f"    on {task}: " + ", ".join(f"{k} = {v}" for k, v in over.items()))
        if not p.values:
            lines.append("    (every field at its default; `qntrpo train --help` lists them)")
    return "\n".join(lines)
