"""Running a sweep: every cell a normal ``qntrpo train`` process, on a local pool or a Ray cluster.

A cell whose run directory holds ``model.pt`` is finished and skipped; one with a ``config.json`` but no
``model.pt`` is resumed from its newest checkpoint (``--resume``); a cell whose process dies (killed, out
of memory, a lost Ray worker) is retried from its checkpoint up to ``retries`` times. A refusal of the
cell's input (exit status 2) is not retried. Before any cell starts, every run directory already present
must have been started with the cell's algorithm, seed and hyperparameters (``check_existing``): a spec
edited between two invocations would otherwise mix two settings under one label. Process output goes to
``DIR/logs/<env>-<label>-seed-<s>.log``.

A cell's process runs with the sweep directory as its working directory, and that directory may hold what
an archive or anyone else put there, so its Python starts with ``-P``: the working directory is not put on
``sys.path``, and a ``qntrpo/`` package (or any module) planted there is never imported in place of the
installed one. ``PYTHONPATH`` is honoured as set.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..algos import CONFIGS
from ..errors import ConfigError, flag
from ..processes import die_with_parent
from ..run import RunDirectory, changed_hyperparameters
from .spec import Cell, Spec

USAGE_ERROR = 2
# How a cell's process starts a module: -P keeps its working directory (the sweep's) off sys.path.
PYTHON = (sys.executable, "-P", "-m")


@dataclass
class CellOutcome:
    cell: Cell
    status: str  # "skipped" (already finished), "done", "failed"
    attempts: int
    returncode: int


def train_command(cell: Cell, root: Path, n_workers: int | None = None) -> list[str]:
    """The ``qntrpo train`` (or peer) command line that runs ``cell`` into its directory, with ``n_workers``
    sampling processes unless the cell sets them (the transitions do not depend on it: it only keeps
    concurrent runs from oversubscribing the cores)."""
    out = cell.path(root)
    resume = (out / "config.json").exists()
    common = ["--env", cell.env, "--seed", str(cell.seed), "--total-steps", str(cell.total_steps)]
    common += ["--out", str(out), "--label", cell.label]
    if cell.tensorboard is not None:
        common += ["--tensorboard", cell.tensorboard]
    if cell.algo in CONFIGS:
        cmd = [*PYTHON, "qntrpo.cli", "train", "--algo", cell.algo, *common, "--no-progress"]
        if cell.preset is not None:  # recorded in config.json; the resolved values follow as flags
            cmd += ["--preset", cell.preset]
        if n_workers is not None and "n_workers" not in cell.hyperparameters:
            cmd += ["--n-workers", str(n_workers)]
    else:
        cmd = [*PYTHON, "qntrpo.integrations.peer", "--algo", cell.algo, *common]
        if cell.preset is not None:  # sb3-qntrpo's step from a preset
            cmd += ["--preset", cell.preset]
    for key, value in sorted(cell.hyperparameters.items()):
        text = "none" if value is None else ",".join(map(str, value)) if isinstance(value, list | tuple) else str(value)
        cmd += [flag(key), text]
    if resume:
        cmd.append("--resume")
    return cmd


def _differences(cell: Cell, saved: dict[str, Any]) -> list[str]:
    """The settings of ``cell`` that a run directory's saved ``config.json`` disagrees with."""
    changed = [
        key
        for key, given in (("algo", cell.algo), ("env_id", cell.env), ("seed", cell.seed))
        if saved.get(key) != given
    ]
    stored = saved.get("hyperparameters") or {}
    if cell.algo in CONFIGS:
        if saved.get("algo") != cell.algo:  # another algorithm's settings cannot be read as this one's
            return changed
        return changed_hyperparameters(CONFIGS[cell.algo].from_dict(cell.hyperparameters), stored)
    from ..integrations.peer import default_obs_norm_update
    from ..settings.presets import zoo_hyperparameters

    # sb3-qntrpo's step starts from its preset; a run written before the peer recorded one took the paper's.
    if cell.algo == "sb3-qntrpo" and saved.get("preset", "paper") != cell.preset:
        changed.append("preset")
    # A run written before the peer recorded obs_norm_update learned its statistics at every step.
    stored = {"obs_norm_update": "step", **stored}
    wanted = {
        **zoo_hyperparameters(cell.env),
        "obs_norm_update": default_obs_norm_update(cell.algo),
        **cell.hyperparameters,
    }
    return changed + sorted(key for key in wanted if stored.get(key) != wanted[key])


def check_existing(cells: list[Cell], root: Path) -> None:
    """Refuse to sweep into run directories that were started with other settings than their cells'.

    Raises ``ConfigError`` naming each such directory and the settings that differ. Longer or shorter
    ``total_steps`` is not a difference: a finished run is kept, an unfinished one is resumed to the new
    budget.
    """
    problems = []
    for cell in cells:
        run = RunDirectory(cell.path(root))
        if not run.config_path.exists():
            continue
        changed = _differences(cell, run.read_config())
        if changed:
            problems.append(f"{run.path} ({', '.join(changed)})")
    if problems:
        raise ConfigError(
            f"{len(problems)} run directories were started with other settings than the spec gives: "
            + "; ".join(problems)
            + ". Sweep into a new --out, or move those directories away"
        )


def run_cell(
    cell: Cell, root: Path, retries: int = 2, env: dict[str, str] | None = None, n_workers: int | None = None
) -> CellOutcome:
    """Run one cell to completion in a subprocess, resuming from its checkpoint after a crash."""
    run = RunDirectory(cell.path(root))
    if run.is_complete() and _steps_done(run) >= cell.total_steps:
        return CellOutcome(cell, "skipped", 0, 0)  # a finished run whose budget grew is extended below
    log = root / "logs" / f"{cell.env}-{cell.label}-seed-{cell.seed}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    returncode = -1
    for attempt in range(1, retries + 2):
        with open(log, "a") as fh:
            command = train_command(cell, root, n_workers)
            fh.write(f"# attempt {attempt}: {' '.join(command)}\n")
            fh.flush()
            returncode = subprocess.run(
                command,
                stdout=fh,
                stderr=subprocess.STDOUT,
                env=env,
                cwd=root,
                preexec_fn=die_with_parent,
            ).returncode
        if returncode == 0 and run.is_complete():
            return CellOutcome(cell, "done", attempt, 0)
        if returncode == USAGE_ERROR:
            break
    return CellOutcome(cell, "failed", attempt, returncode)


def _steps_done(run: RunDirectory) -> int:
    progress = run.read_progress()
    return 0 if progress.empty else int(progress["env_steps"].max())


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def run_local(
    spec: Spec, root: Path, workers: int, retries: int, on_done: Callable[[CellOutcome], None] | None = None
) -> list[CellOutcome]:
    """Run the cells on a pool of ``workers`` concurrent processes on the local machine, each sampling with
    its share of the cores."""
    env = _child_env()
    cores = len(os.sched_getaffinity(0))
    share = max(1, cores // min(workers, max(1, len(spec.cells))))
    outcomes = []
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for outcome in pool.map(lambda c: run_cell(c, root, retries, env, share), spec.cells):
            outcomes.append(outcome)
            if on_done:
                on_done(outcome)
    return outcomes


def run_ray(
    spec: Spec, root: Path, address: str, retries: int, on_done: Callable[[CellOutcome], None] | None = None
) -> list[CellOutcome]:
    """Run the cells as Ray tasks on an existing cluster (one CPU each).

    Every node must see ``root`` at the same path (one machine, or a shared file system). A task whose
    worker dies is retried by Ray (``max_retries``); the retry resumes the cell from its checkpoint.
    """
    try:
        import ray
    except ImportError:
        raise ConfigError("the Ray backend needs Ray: pip install 'qntrpo[ray]'") from None
    ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    env = _child_env()

    @ray.remote(num_cpus=1, max_retries=retries, retry_exceptions=False)
    def remote_cell(cell: Cell) -> CellOutcome:
        return run_cell(cell, root, retries, env, n_workers=1)  # a task holds one CPU

    pending = {remote_cell.remote(cell): cell for cell in spec.cells}
    outcomes = []
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            cell = pending.pop(ref)
            try:
                outcome = ray.get(ref)
            except Exception:
                outcome = CellOutcome(cell, "failed", retries + 1, -1)
            outcomes.append(outcome)
            if on_done:
                on_done(outcome)
    return outcomes


def summarize(outcomes: list[CellOutcome]) -> dict[str, Any]:
    counts: dict[str, int] = {}
    for o in outcomes:
        counts[o.status] = counts.get(o.status, 0) + 1
    return counts
