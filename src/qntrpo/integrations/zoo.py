"""QNTRPO in rl-baselines3-zoo: ``qntrpo zoo train|enjoy ...`` is the zoo's own command with ``qntrpo`` added.

The zoo (``pip install 'qntrpo[zoo]'``) keeps its algorithms in tables: ``rl_zoo3.utils.ALGOS`` (name →
class), ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` and ``HYPERPARAMS_CONVERTER`` (name → Optuna search
space and its conversion to arguments). :func:`register` adds :class:`qntrpo.integrations.sb3.QNTRPO` to them, and
:func:`main` hands the command line over to the zoo's script, so that everything the zoo does — its log
folders, ``--conf-file``, ``-optimize`` with Optuna, ``enjoy`` — works for ``--algo qntrpo`` unchanged.
Unless ``--conf-file`` is given, ``--algo qntrpo`` reads the hyperparameters shipped with qntrpo
(``qntrpo/integrations/hyperparams/qntrpo.yml``: the zoo's tuned TRPO entries with QNTRM as the step).

YAML is read as data: a ``--conf-file`` YAML is checked with the safe loader before the zoo starts, and
while the zoo runs, the YAML it reads with PyYAML's unsafe loader (a log folder's ``config.yml`` and
``args.yml``, which ``enjoy`` reads) goes through :class:`ZooLoader`, the safe loader with the two Python
tags the zoo writes there. A Python tag that would import, call or build an object (a file made to run
code as it is read) is refused in one line, and nothing in it runs. Beyond YAML tags, the zoo treats much
of what it reads as code, by its design: a ``--conf-file`` as a Python file or module, the strings it
``eval``s (``policy_kwargs: "dict(...)"``, ``normalize``, ``--hyperparams``), the wrappers and callbacks
a config names (imported and called), a log folder's ``vecnormalize.pkl`` (unpickled) and the zips of its
own algorithms (cloudpickled). So a zoo log folder, like a conf file, is code: ``qntrpo zoo enjoy`` only
what you trained or trust.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import re
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import yaml

from ..errors import ConfigError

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


class ZooLoader(yaml.SafeLoader):
    """PyYAML's safe loader with the two Python tags the zoo writes itself in a log folder (its settings as
    an ``OrderedDict``, and tuples), both plain data; any other Python tag is refused, never constructed."""


def _ordered_dict(loader: ZooLoader, node: yaml.Node) -> collections.OrderedDict:
    arguments = loader.construct_sequence(node, deep=True)  # type: ignore[arg-type]
    try:
        return collections.OrderedDict(*arguments)
    except (TypeError, ValueError):
        raise yaml.constructor.ConstructorError(
            None, None, "an OrderedDict that is not a list of key-value pairs", node.start_mark
        ) from None


ZooLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _ordered_dict)
ZooLoader.add_constructor(
    "tag:yaml.org,2002:python/tuple",
    lambda loader, node: tuple(loader.construct_sequence(node)),  # type: ignore[arg-type]
)


def yaml_problem(exc: yaml.YAMLError, path: str | Path | None = None) -> str:
    """One line on a YAML file the zoo would read: the file, the line, and the fix."""
    mark = getattr(exc, "problem_mark", None)
    name = str(path) if path is not None else getattr(mark, "name", None) or "a YAML file the zoo read"
    where = f"{name}, line {mark.line + 1}" if mark is not None else name
    tag = re.search(r"tag '([^']+)'", str(exc))
    if tag:
        shown = tag.group(1).replace("tag:yaml.org,2002:", "!!")
        return (
            f"{where}: the YAML tag {shown} asks to build a Python object as the file is read (a file made "
            "to run code does so); qntrpo zoo reads YAML as data: write the value as plain YAML, or remove it"
        )
    problem = str(getattr(exc, "problem", None) or exc).splitlines()[0]
    return f"{where} is not valid YAML ({problem}): fix the file"


def _conf_file(args: Sequence[str]) -> str | None:
    """The ``--conf-file`` (``-conf``) of a zoo command line, as the zoo's own parser reads it, or None."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("-conf", "--conf-file", default=None)
    try:
        known, _ = parser.parse_known_args(list(args))
    except SystemExit:  # the option without a value: the zoo's parser says so
        return None
    return known.conf_file


def check_conf_file(args: Sequence[str]) -> None:
    """Refuse, before the zoo starts, a ``--conf-file`` YAML that cannot be read or is not plain YAML."""
    conf = _conf_file(args)
    if conf is None or not conf.endswith((".yml", ".yaml")):
        return  # a Python file or module is code, by the zoo's design
    try:
        text = Path(conf).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
        raise ConfigError(f"cannot read conf-file {conf}: {reason}; give the zoo a readable file") from None
    try:
        yaml.safe_load(text)  # as the zoo reads it
    except yaml.YAMLError as exc:
        raise ConfigError(yaml_problem(exc, conf)) from None


@contextlib.contextmanager
def safe_zoo_yaml() -> Iterator[None]:
    """For the ``with`` block, PyYAML's unsafe loader (the zoo's, for its log folders) is :class:`ZooLoader`."""
    unsafe = yaml.UnsafeLoader
    setattr(yaml, "UnsafeLoader", ZooLoader)  # noqa: B010 (the stubs declare it a class, not a variable)
    try:
        yield
    finally:
        setattr(yaml, "UnsafeLoader", unsafe)  # noqa: B010


def zoo_arguments(script: str, args: Sequence[str]) -> list[str]:
    """The zoo's command line for ``script``: ``args``, with qntrpo's hyperparameter file for ``train
    --algo qntrpo`` unless one is given."""
    args = list(args)
    algo = next((args[i + 1] for i, a in enumerate(args[:-1]) if a == "--algo"), None)
    algo = algo or next((a.split("=", 1)[1] for a in args if a.startswith("--algo=")), None)
    given = _conf_file(args) is not None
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
    script, rest = argv[0], zoo_arguments(argv[0], argv[1:])
    check_conf_file(rest)
    register()
    import importlib

    entry = getattr(importlib.import_module(f"rl_zoo3.{script}"), script)
    saved = sys.argv
    sys.argv = [f"qntrpo zoo {script}", *rest]  # the zoo's scripts parse sys.argv themselves
    try:
        with safe_zoo_yaml():
            entry()
    except yaml.YAMLError as exc:  # a log folder's file: refused as it was read, before it was used
        raise ConfigError(yaml_problem(exc)) from None
    finally:
        sys.argv = saved
    return 0
