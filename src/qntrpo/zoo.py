"""QNTRPO in rl-baselines3-zoo: ``qntrpo zoo train|enjoy ...`` is the zoo's own command with ``qntrpo`` added.

The zoo (``pip install 'qntrpo[zoo]'``) keeps its algorithms in tables: ``rl_zoo3.utils.ALGOS`` (name →
class), ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` and ``HYPERPARAMS_CONVERTER`` (name → Optuna search
space and its conversion to arguments). :func:`register` adds :class:`qntrpo.sb3.QNTRPO` to them, and
:func:`main` hands the command line over to the zoo's script, so that everything the zoo does — its log
folders, ``--conf-file``, ``-optimize`` with Optuna, ``enjoy`` — works for ``--algo qntrpo`` unchanged.
Unless ``--conf-file`` is given, ``--algo qntrpo`` reads the hyperparameters shipped with qntrpo
(``qntrpo/hyperparams/qntrpo.yml``: the zoo's tuned TRPO entries with QNTRM as the step).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .errors import ConfigError

HYPERPARAMS = Path(__file__).parent / "hyperparams" / "qntrpo.yml"
SCRIPTS = ("train", "enjoy")


def sample_qntrpo_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
    """Optuna's search space for QNTRPO: the zoo's TRPO space with QNTRM's radius δ̄, its inner iterations
    K and its final KL limit in place of TRPO's target KL."""
    from rl_zoo3.hyperparams_opt import convert_onpolicy_params

    sampled = {
        "n_steps_pow": trial.suggest_int("n_steps_pow", 8, 12),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 5, 10),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 0.0001, 0.03, log=True),
        "one_minus_gae_lambda": trial.suggest_float("one_minus_gae_lambda", 0.0001, 0.1, log=True),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 0.002, log=True),
        "n_critic_updates": trial.suggest_int("n_critic_updates", 5, 30),
        "cg_max_steps": trial.suggest_int("cg_max_steps", 5, 30),
        "max_radius": trial.suggest_float("max_radius", 0.02, 0.5, log=True),
        "inner_iterations": trial.suggest_int("inner_iterations", 2, 10),
        "final_kl_limit": trial.suggest_float("final_kl_limit", 0.002, 0.1, log=True),
        "net_arch": trial.suggest_categorical("net_arch", ["small", "medium"]),
        "activation_fn": trial.suggest_categorical("activation_fn", ["tanh", "relu"]),
    }
    trial.set_user_attr("gamma", 1 - sampled["one_minus_gamma"])
    trial.set_user_attr("n_steps", 2 ** sampled["n_steps_pow"])
    trial.set_user_attr("batch_size", 2 ** sampled["batch_size_pow"])
    return convert_onpolicy_params(sampled)


def register() -> None:
    """Add QNTRPO to the zoo's algorithm and search-space tables (idempotent)."""
    try:
        from rl_zoo3 import hyperparams_opt, utils
    except ImportError:
        raise ConfigError("qntrpo zoo needs rl-baselines3-zoo: pip install 'qntrpo[zoo]'") from None
    from .sb3 import QNTRPO

    utils.ALGOS["qntrpo"] = QNTRPO
    hyperparams_opt.HYPERPARAMS_SAMPLER["qntrpo"] = sample_qntrpo_params
    hyperparams_opt.HYPERPARAMS_CONVERTER["qntrpo"] = hyperparams_opt.convert_onpolicy_params


def zoo_arguments(script: str, args: Sequence[str]) -> list[str]:
    """The zoo's command line for ``script``: ``args``, with qntrpo's hyperparameter file for ``train
    --algo qntrpo`` unless one is given."""
    args = list(args)
    algo = next((args[i + 1] for i, a in enumerate(args[:-1]) if a == "--algo"), None)
    algo = algo or next((a.split("=", 1)[1] for a in args if a.startswith("--algo=")), None)
    given = any(a in ("--conf-file", "-conf") or a.startswith("--conf-file=") for a in args)
    if script == "train" and algo == "qntrpo" and not given:
        args += ["--conf-file", str(HYPERPARAMS)]
    return args


def main(argv: Sequence[str]) -> int:
    """``qntrpo zoo SCRIPT ARGS...``: run the zoo's ``train`` or ``enjoy`` with QNTRPO registered."""
    if not argv or argv[0] not in SCRIPTS:
        raise ConfigError(
            f"qntrpo zoo takes a zoo script, {' or '.join(SCRIPTS)}: "
            "e.g. qntrpo zoo train --algo qntrpo --env Hopper-v5"
        )
    register()
    import importlib

    script, rest = argv[0], zoo_arguments(argv[0], argv[1:])
    entry = getattr(importlib.import_module(f"rl_zoo3.{script}"), script)
    saved = sys.argv
    sys.argv = [f"qntrpo zoo {script}", *rest]  # the zoo's scripts parse sys.argv themselves
    try:
        entry()
    finally:
        sys.argv = saved
    return 0
