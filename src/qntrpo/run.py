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
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd

from .algos import ALGORITHMS, CONFIGS
from .errors import CheckpointError, ConfigError
from .io import atomic_write_json, atomic_write_text, check_writable_directory
from .rl.agent import PolicyOptimizer, machine, versions
from .rl.backends import backend_for
from .rl.config import CommonConfig, check_total_steps, retired_message, retired_settings
from .rl.presets import saved_hyperparameters

CHECKPOINT_RE = re.compile(r"iter-(\d+)\.pt$")
# The files a run writes: what --overwrite may delete (RunDirectory.foreign_entries). ``.NAME.XXXX.tmp`` are
# the atomic writer's temporaries of a killed process.
_TEMPORARY = r"|\..+\.tmp"
_RUN_FILE = re.compile(
    r"config\.json|progress\.csv|model\.pt|model\.zip|model-vecnormalize\.pkl|eval\.json"
    r"|\.lock|\.untrusted" + _TEMPORARY
)
_RUN_CHECKPOINT = re.compile(r"iter-\d+\.pt|latest\.zip|latest-vecnormalize\.pkl" + _TEMPORARY)


def _holder_named_in(fd: int) -> str:
    """The process a lock file names (its holder writes its pid there), as a refusal names it."""
    import os

    pid = os.pread(fd, 32, 0).decode(errors="replace").strip()
    return f"process {pid}" if pid.isdigit() else "another process"


class RunDirectory:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._lock_fd: int | None = None

    def lock(self, timeout: float = 5.0) -> None:
        """Hold an exclusive lock on the directory (its ``.lock`` file) until :meth:`unlock` or the process ends.

        The lock is a POSIX record lock (``lockf``): the kernel releases it when the process exits, however
        it dies, and the sampling processes a run forks do not inherit it. A second process that wants the
        directory waits up to ``timeout`` seconds (a sweep's retry may start while the killed attempt is
        still being reaped), then is refused. Taking it again in the process that holds it does nothing.
        """
        import fcntl
        import os
        import time

        if self._lock_fd is not None:
            return
        self.path.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(self.path / ".lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            raise ConfigError(f"cannot lock {self.path}: {exc.strerror or exc}; choose another out", ("out",)) from None
        deadline = time.monotonic() + timeout
        while True:
            try:
                fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError:
                if time.monotonic() > deadline:
                    holder = _holder_named_in(fd)
                    os.close(fd)
                    raise self._in_use(holder) from None
                time.sleep(0.1)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)  # who holds it, for the refusal above
        self._lock_fd = fd

    def _in_use(self, by: str) -> ConfigError:
        return ConfigError(
            f"{self.path} is in use by {by}, which is training it: wait for it to finish or stop it, "
            "or choose another out",
            ("out",),
        )

    def holder(self) -> str | None:
        """Who holds the lock, if another process does ("process PID"), else None. Only for a process that
        does not hold it itself (closing the probe would release a POSIX lock of this process)."""
        import fcntl
        import os

        if self._lock_fd is not None or not (self.path / ".lock").is_file() or (self.path / ".lock").is_symlink():
            return None
        fd = os.open(self.path / ".lock", os.O_RDONLY | os.O_NOFOLLOW)
        try:
            fcntl.lockf(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return _holder_named_in(fd)
        finally:
            os.close(fd)
        return None

    def unlock(self) -> None:
        import os

        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing the descriptor releases the lock
            self._lock_fd = None

    config_path = property(lambda self: self.path / "config.json")
    progress_path = property(lambda self: self.path / "progress.csv")
    checkpoint_dir = property(lambda self: self.path / "checkpoints")
    model_path = property(lambda self: self.path / "model.pt")
    peer_model_path = property(lambda self: self.path / "model.zip")  # a finished sb3-trpo peer run

    untrusted_path = property(lambda self: self.path / ".untrusted")

    def mark_untrusted(self, names: list[str]) -> None:
        """Record that the files ``names`` (relative to the run, e.g. ``checkpoints/iter-000010.pt``) came
        from elsewhere (``qntrpo unpack``): their pickled env states are never unpickled on resume."""
        atomic_write_json(self.untrusted_path, sorted({*self.untrusted(), *names}))

    def untrusted(self) -> set[str]:
        """The files of the run (relative names) that came from elsewhere (:meth:`mark_untrusted`). A marker
        that cannot be read marks every file as untrusted."""
        if not self.untrusted_path.exists():
            return set()
        try:
            names = json.loads(self.untrusted_path.read_text())
        except (OSError, ValueError):
            names = None
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            return {"*"}
        return set(names)

    def is_trusted(self, path: Path) -> bool:
        """Whether ``path`` inside the run was written on this machine, not unpacked from an archive."""
        marked = self.untrusted()
        return "*" not in marked and path.relative_to(self.path).as_posix() not in marked

    def exists(self) -> bool:
        return self.config_path.exists()

    def is_complete(self) -> bool:
        return self.model_path.exists() or self.peer_model_path.exists()

    def read_config(self) -> dict[str, Any]:
        try:
            config = json.loads(self.config_path.read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(
                f"{self.config_path} is missing or unreadable ({type(exc).__name__}): "
                f"is {self.path} a qntrpo run directory?"
            ) from None
        if not isinstance(config, dict):
            raise ConfigError(
                f"{self.config_path} holds a JSON {type(config).__name__}, not the object a qntrpo run writes: "
                f"is {self.path} a qntrpo run directory?"
            )
        missing = [key for key in ("algo", "env_id", "seed") if key not in config]
        hyperparameters = config.get("hyperparameters", {})
        if missing or not isinstance(hyperparameters, dict):
            problem = f"has no {', '.join(missing)}" if missing else "has hyperparameters that are not an object"
            raise ConfigError(
                f"{self.config_path} {problem}, as every qntrpo run's has: is {self.path} a qntrpo run directory?"
            )
        return config

    def foreign_entries(self) -> list[str]:
        """What in the directory a qntrpo run did not write: every entry but a run's own files (config.json,
        progress.csv, model.pt, a peer's model.zip and its statistics, eval.json, the lock, the archive
        marker, the atomic writer's temporaries) and ``checkpoints/`` holding checkpoints only. A symbolic
        link is always foreign, and so is everything in a directory whose config.json is not a run's."""
        entries = sorted(self.path.iterdir()) if self.path.is_dir() else []
        if any(p.name != ".lock" for p in entries):
            try:
                self.read_config()
            except ConfigError:
                return [p.name for p in entries if p.name != ".lock" or p.is_symlink()]
        foreign = []
        for entry in entries:
            if entry.is_symlink():
                foreign.append(entry.name)
            elif entry.name == "checkpoints" and entry.is_dir():
                foreign += [
                    f"checkpoints/{p.name}"
                    for p in sorted(entry.iterdir())
                    if p.is_symlink() or not p.is_file() or not _RUN_CHECKPOINT.fullmatch(p.name)
                ]
            elif not (entry.is_file() and _RUN_FILE.fullmatch(entry.name)):
                foreign.append(entry.name)
        return foreign

    def clear(self) -> None:
        """Delete the run's files (:meth:`foreign_entries` must be empty), keeping the directory and its lock:
        the process that holds the lock keeps it while it starts the run anew."""
        for entry in sorted(self.path.iterdir()):
            if entry.name == ".lock":
                continue
            if entry.name == "checkpoints" and not entry.is_symlink():
                for checkpoint in entry.iterdir():
                    checkpoint.unlink()
                entry.rmdir()
            else:
                entry.unlink()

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
    config: CommonConfig,
    env_id: str,
    seed: int,
    total_steps: int,
    overwrite: bool = False,
    resume: bool = False,
    command: list[str] | None = None,
    label: str | None = None,
    preset: str | None = None,
) -> tuple[PolicyOptimizer, RunDirectory, list[dict[str, Any]]]:
    """Validate everything, then create (or reopen) the run directory and the agent.

    ``config`` is the run's settings, validated once where they were given (a preset's values with the given
    ones on top; ``preset`` is recorded in ``config.json``); its class names the algorithm. Nothing is
    written before the environment and the output directory have been checked.
    Returns the agent (restored from the newest checkpoint when resuming), the run directory and the
    progress rows kept so far.
    """
    algo = config.algo
    check_total_steps(total_steps)
    run = RunDirectory(out)
    if resume and overwrite:
        raise ConfigError("resume and overwrite contradict each other: choose one", ("resume", "overwrite"))
    check_writable_directory(run.path)
    if resume and run.path.exists():
        run.lock()
        try:
            if run.exists():
                return _resume(run, config, env_id, seed, total_steps)
        except BaseException:
            run.unlock()
            raise
    else:
        check_replaceable(run, overwrite)  # refused before anything is built; checked again under the lock
    agent = ALGORITHMS[algo](env_id, seed=seed, config=config)  # checks the env id and its spaces
    try:
        run.lock()  # before the directory is checked, emptied or written: one writer for its whole life
        check_replaceable(run, overwrite)
        run.clear()
    except BaseException:
        agent.close()
        run.unlock()
        raise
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


def check_replaceable(run: RunDirectory, overwrite: bool) -> None:
    """Refuse to start a run in ``run.path`` unless it is new, empty, or (with ``overwrite``) a run directory
    of this library and nothing else: never a symbolic link, the working directory or one above it, or a
    directory holding anything a run does not write."""
    path = run.path
    if path.is_symlink():
        raise ConfigError(
            f"output directory {path} is a symbolic link: give the directory itself ({path.resolve()})", ("out",)
        )
    holder = run.holder()
    if holder is not None:
        raise run._in_use(holder)
    if not path.exists() or not [p for p in path.iterdir() if p.name != ".lock" or p.is_symlink()]:
        return
    if not overwrite:
        raise ConfigError(
            f"output directory {path} already exists and is not empty: "
            f"pass overwrite to replace it, resume to continue it, or choose another out",
            ("overwrite", "resume", "out"),
        )
    here = Path.cwd().resolve()
    if here == path.resolve() or path.resolve() in here.parents:
        raise ConfigError(
            f"overwrite would replace {path}, which holds the working directory: choose another out",
            ("overwrite", "out"),
        )
    foreign = run.foreign_entries()
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise ConfigError(
            f"overwrite replaces only a qntrpo run directory, and {path} holds what a run does not write "
            f"({shown}): nothing was touched; choose another out, or move those files away yourself",
            ("overwrite", "out"),
        )


def changed_hyperparameters(config: CommonConfig, saved: dict[str, Any]) -> list[str]:
    """The settings in which ``config`` (as a run would be started now) and a run's saved hyperparameters
    differ. The saved ones are read through the same config class, a setting added to qntrpo after the run
    started at the value it ran with (:func:`~qntrpo.rl.presets.saved_hyperparameters`); settings that do
    not change what a run computes (``n_workers``) are not compared."""
    return _changed(config, type(config).from_dict(saved_hyperparameters(config.algo, saved)))


def _changed(config: CommonConfig, started: CommonConfig) -> list[str]:
    """The settings that change what a run computes in which two configs of one algorithm differ."""
    given, started_with = config.to_dict(), started.to_dict()
    return sorted(key for key in type(config).outcome_fields() if given[key] != started_with[key])


def _resume(
    run: RunDirectory, config: CommonConfig, env_id: str, seed: int, total_steps: int
) -> tuple[PolicyOptimizer, RunDirectory, list[dict[str, Any]]]:
    algo = config.algo
    saved = run.read_config()
    for key, given in (("algo", algo), ("env_id", env_id), ("seed", seed)):
        if saved.get(key) != given:
            raise ConfigError(f"cannot resume {run.path}: it was started with {key}={saved.get(key)!r}, not {given!r}")
    stored = saved.get("hyperparameters") or {}
    retired = retired_settings(stored)
    if retired:  # a setting this qntrpo no longer has: the run is kept, and the commit named continues it
        raise ConfigError(f"cannot resume {run.path}: {retired_message(retired)}")
    try:
        started = CONFIGS[algo].from_dict(saved_hyperparameters(algo, stored))
    except ConfigError as exc:  # the file's fault, not the command line's: named by its keys, not as flags
        raise ConfigError(
            f"cannot resume {run.path}: its config.json holds settings this qntrpo cannot use ({exc}); "
            "it was edited or written by another version: start the run again with overwrite, or into another out",
            ("overwrite", "out"),
        ) from None
    backend = backend_for(started)
    if not backend.exact_resume:
        raise ConfigError(
            f"cannot resume {run.path}: it sampled with env_backend {started.env_backend} (the {backend.name} "
            "sampler), which cannot save its envs' states, so its episodes cannot continue exactly; start it "
            "again (overwrite), or train with env_backend=gymnasium to be able to resume",
            ("env_backend", "overwrite"),
        )
    changed = _changed(config, started)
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
            # A checkpoint this machine wrote continues its episodes exactly; one unpacked from an archive
            # is data from elsewhere, whose pickled env states are never unpickled (fresh episodes).
            agent = ALGORITHMS[algo].load(path, trusted=run.is_trusted(path))
            break
        except CheckpointError:
            continue
    if agent is not None and agent.final_only:
        agent.close()
        raise ConfigError(
            f"cannot resume {run.path}: its newest checkpoint holds the final policy only (an archive of "
            "qntrpo pack --final), not the state that training on needs; train it again here to extend it"
        )
    if agent is None:
        agent = ALGORITHMS[algo](env_id, seed=seed, config=config)
    else:  # where to sample is this command's choice, not the checkpoint's
        agent.set_sampling(config)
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
