"""Run directories: the on-disk form of one training run, written so that a kill loses nothing.

Layout of ``DIR``::

    config.json            algorithm, env, seed, total steps, every hyperparameter, package versions,
                           the machines it ran on
    progress.csv           one row per iteration (rewritten atomically after each iteration)
    checkpoints/iter-NNNNNN.pt   full training state every ``checkpoint_every`` iterations and at the end
    model.pt               the final model (written when the run completes; model.zip for an sb3-trpo peer run)

A run is resumed from its newest loadable checkpoint: rows of ``progress.csv`` after that checkpoint's
iteration are dropped (they are recomputed), so no iteration is counted twice.
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd

from .errors import CheckpointError, ConfigError
from .io import atomic_write_json, atomic_write_text, check_writable_directory
from .rl.agent import ALGORITHMS, PolicyOptimizer, machine, versions
from .rl.config import CONFIGS, check_total_steps
from .rl.presets import saved_hyperparameters

CHECKPOINT_RE = re.compile(r"iter-(\d+)\.pt$")


class RunDirectory:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._lock_fd: int | None = None

    def lock(self, timeout: float = 60.0) -> None:
        """Hold an exclusive lock on the directory for this process's lifetime (released when it exits).

        A second trainer of the same directory — e.g. a sweep retry racing a dying process — waits for
        it up to ``timeout`` seconds, then is refused.
        """
        import fcntl
        import os
        import time

        self.path.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
        deadline = time.monotonic() + timeout
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    os.close(fd)
                    raise ConfigError(
                        f"{self.path} is being trained by another process: wait for it or stop it"
                    ) from None
                time.sleep(0.2)
        self._lock_fd = fd

    def unlock(self) -> None:
        import os

        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing the descriptor releases the flock
            self._lock_fd = None

    config_path = property(lambda self: self.path / "config.json")
    progress_path = property(lambda self: self.path / "progress.csv")
    checkpoint_dir = property(lambda self: self.path / "checkpoints")
    model_path = property(lambda self: self.path / "model.pt")
    peer_model_path = property(lambda self: self.path / "model.zip")  # a finished sb3-trpo peer run

    def exists(self) -> bool:
        return self.config_path.exists()

    def is_complete(self) -> bool:
        return self.model_path.exists() or self.peer_model_path.exists()

    def read_config(self) -> dict[str, Any]:
        try:
            return json.loads(self.config_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(
                f"{self.config_path} is missing or unreadable ({type(exc).__name__}): "
                f"is {self.path} a qntrpo run directory?"
            ) from None

    def read_progress(self) -> pd.DataFrame:
        if not self.progress_path.exists() or self.progress_path.stat().st_size == 0:
            return pd.DataFrame()
        return pd.read_csv(self.progress_path)

    def write_progress(self, rows: list[dict[str, Any]]) -> None:
        atomic_write_text(self.progress_path, pd.DataFrame(rows).to_csv(index=False))

    def checkpoints(self) -> list[Path]:
        """Checkpoint files, oldest first."""
        if not self.checkpoint_dir.is_dir():
            return []
        found = [(int(m.group(1)), p) for p in self.checkpoint_dir.iterdir() if (m := CHECKPOINT_RE.search(p.name))]
        return [p for _, p in sorted(found)]

    def checkpoint_path(self, iteration: int) -> Path:
        return self.checkpoint_dir / f"iter-{iteration:06d}.pt"

    def latest_model_path(self) -> Path:
        """model.pt if the run finished, else its newest checkpoint."""
        if self.model_path.exists():
            return self.model_path
        checkpoints = self.checkpoints()
        if not checkpoints:
            raise CheckpointError(
                f"{self.path} holds no model.pt and no checkpoints: train it first (qntrpo train ... --out {self.path})"
            )
        return checkpoints[-1]


def prepare_run(
    out: str | Path,
    algo: str,
    env_id: str,
    seed: int,
    total_steps: int,
    hyperparameters: dict[str, Any],
    overwrite: bool = False,
    resume: bool = False,
    command: list[str] | None = None,
    label: str | None = None,
    preset: str | None = None,
) -> tuple[PolicyOptimizer, RunDirectory, list[dict[str, Any]]]:
    """Validate everything, then create (or reopen) the run directory and the agent.

    ``hyperparameters`` are the resolved ones (a preset's values with the given ones on top; ``preset`` is
    recorded in ``config.json``). Nothing is written before the configuration, the environment and the
    output directory have been checked.
    Returns the agent (restored from the newest checkpoint when resuming), the run directory and the
    progress rows kept so far.
    """
    if algo not in ALGORITHMS:
        raise ConfigError(f"unknown algorithm {algo!r}: choose one of {', '.join(ALGORITHMS)}")
    check_total_steps(total_steps)
    run = RunDirectory(out)
    if resume and overwrite:
        raise ConfigError("resume and overwrite contradict each other: choose one", ("resume", "overwrite"))
    check_writable_directory(run.path)
    if resume and run.path.exists():
        run.lock()
        if run.exists():
            try:
                return _resume(run, algo, env_id, seed, total_steps, hyperparameters)
            except BaseException:
                run.unlock()
                raise
    if run.path.exists() and any(p.name != ".lock" for p in run.path.iterdir()) and not overwrite:
        raise ConfigError(
            f"output directory {run.path} already exists and is not empty: "
            f"pass overwrite to replace it, resume to continue it, or choose another out",
            ("overwrite", "resume", "out"),
        )
    agent = ALGORITHMS[algo](env_id, seed=seed, **hyperparameters)  # validates config, env id and spaces
    if run.path.exists():
        shutil.rmtree(run.path)
    run.lock()
    atomic_write_json(
        run.config_path,
        {
            "algo": algo,
            "label": label or algo,
            "preset": preset,
            "env_id": env_id,
            "seed": seed,
            "total_steps": total_steps,
            "hyperparameters": agent.config.to_dict(),
            "versions": versions(),
            "machines": [machine()],
            "command": command or [],
        },
    )
    return agent, run, []


def changed_hyperparameters(algo: str, given: dict[str, Any], saved: dict[str, Any]) -> list[str]:
    """The hyperparameters of ``algo`` in which ``given`` (as a run would be started now) and a run's saved
    ones differ. Both are read through the config, a setting added to qntrpo after the run started at the
    value it ran with (:func:`~qntrpo.rl.presets.saved_hyperparameters`); settings that do not change what
    a run computes (``n_workers``) are not compared."""
    config, started_with = (
        CONFIGS[algo].from_dict(values).to_dict() for values in (given, saved_hyperparameters(algo, saved))
    )
    compared = CONFIGS[algo].outcome_fields()
    return sorted(key for key in compared if config[key] != started_with.get(key))


def _resume(
    run: RunDirectory, algo: str, env_id: str, seed: int, total_steps: int, hyperparameters: dict[str, Any]
) -> tuple[PolicyOptimizer, RunDirectory, list[dict[str, Any]]]:
    saved = run.read_config()
    for key, given in (("algo", algo), ("env_id", env_id), ("seed", seed)):
        if saved.get(key) != given:
            raise ConfigError(f"cannot resume {run.path}: it was started with {key}={saved.get(key)!r}, not {given!r}")
    if (saved.get("hyperparameters") or {}).get("env_backend") == "envpool":
        raise ConfigError(
            f"cannot resume {run.path}: it sampled with env_backend envpool, which cannot save its envs' "
            "states, so its episodes cannot continue exactly; start it again (overwrite), or train with "
            "env_backend=gymnasium to be able to resume",
            ("env_backend", "overwrite"),
        )
    changed = changed_hyperparameters(algo, hyperparameters, saved.get("hyperparameters") or {})
    if changed:
        raise ConfigError(
            f"cannot resume {run.path} with different hyperparameters ({', '.join(changed)}): "
            f"give the same flags as the original run"
        )
    for stale in run.path.rglob(".*.tmp"):  # half-written files of a killed process; we hold the lock
        stale.unlink(missing_ok=True)
    agent: PolicyOptimizer | None = None
    for path in reversed(run.checkpoints()):  # newest loadable checkpoint; a damaged newest one is skipped
        try:
            agent = ALGORITHMS[algo].load(path, trusted=True)  # one's own run directory
            break
        except CheckpointError:
            continue
    if agent is None:
        agent = ALGORITHMS[algo](env_id, seed=seed, **hyperparameters)
    else:  # where to sample is this command's choice, not the checkpoint's
        outcome = set(CONFIGS[algo].outcome_fields())
        agent.place_sampling(**{key: value for key, value in hyperparameters.items() if key not in outcome})
    progress = run.read_progress()
    # Rows after the checkpoint are dropped: they are recomputed. Missing values stay missing (written
    # back as empty fields, as the original run wrote them), so the file reads the same as before the kill.
    rows = [] if progress.empty else [row for row in progress.to_dict("records") if row["iteration"] <= agent.iteration]
    # Every machine the run's iterations were timed on, for reading its times ("not recorded" for the part
    # run before qntrpo recorded them).
    machines = saved.get("machines", ["not recorded"])
    if machine() not in machines:
        machines = [*machines, machine()]
    if saved.get("total_steps") != total_steps or saved.get("machines") != machines:
        saved.update(total_steps=total_steps, machines=machines)
        atomic_write_json(run.config_path, saved)
    run.model_path.unlink(missing_ok=True)
    return agent, run, rows


def execute_run(
    agent: PolicyOptimizer,
    run: RunDirectory,
    rows: list[dict[str, Any]],
    total_steps: int,
    callback: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Train ``agent`` to ``total_steps``, logging every iteration and checkpointing into ``run``."""
    every = agent.config.checkpoint_every

    def on_iteration(row: dict[str, Any]) -> None:
        rows.append(row)
        run.write_progress(rows)
        if agent.iteration % every == 0 or agent.env_steps >= total_steps:
            agent.save(run.checkpoint_path(agent.iteration))
        if callback is not None:
            callback(row)

    try:
        agent.learn(total_steps, callback=on_iteration)
        agent.save(run.model_path)
    finally:
        agent.close()
        run.unlock()
    return rows
