"""TensorBoard logging of a run: every numeric ``progress.csv`` column as a scalar at its env step.

Tags follow Stable-Baselines3's namespaces, so that our runs and SB3's sit side by side in one TensorBoard:
``rollout/`` for the episodes of the batch, ``time/`` for wall times (``time/iteration`` is the column
``time_total``), ``train/`` for the value fit and the policy step. The run's settings are written once, as
TensorBoard's hyperparameters (the HParams tab, with ``rollout/return_mean`` as the metric) and as a text
table. Event files only ever grow; a run resumed from a checkpoint at env step E writes a new event file
whose ``purge_step`` tells TensorBoard to drop the steps after E that the killed run had logged.

The ``tensorboard`` package is an optional extra (``pip install 'qntrpo[tensorboard]'``).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from ..errors import ConfigError

ROLLOUT = {"episodes", "dropped_episodes", "return_mean", "return_median", "length_mean", "length_median"}
TIME = {"iteration", "env_steps"}


def tag(column: str) -> str:
    """The TensorBoard tag of a ``progress.csv`` column."""
    if column == "time_total":
        return "time/iteration_seconds"
    if column.startswith("time_"):
        return "time/" + column[len("time_") :] + "_seconds"
    if column in ROLLOUT:
        return "rollout/" + column
    if column in TIME:
        return "time/" + column
    return "train/" + column


def check_tensorboard(root: str | Path, log_dir: str | Path | None = None) -> None:
    """Refuse, before any work, a ``--tensorboard`` root whose package is missing, or where the run's
    ``log_dir`` under it (default: the root itself) cannot be made and written: a file where one of its
    directories would go (the env's, the label's, the seed's), a read-only or full place."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        raise ConfigError(
            "tensorboard logging needs the tensorboard package: pip install 'qntrpo[tensorboard]', "
            "or leave out tensorboard",
            ("tensorboard",),
        ) from None
    target = Path(root) if log_dir is None else Path(log_dir)
    existing = next(p for p in [target, *target.parents] if p.exists())  # exists() is False below a file
    if not existing.is_dir():
        where = "" if existing == target else f", where the directory {target} of this run's events would go"
        raise ConfigError(
            f"tensorboard {root}: {existing} is a file{where}: move the file or choose another tensorboard",
            ("tensorboard",),
        )
    try:  # a probe in the deepest directory that exists, where the missing ones would be made
        fd, probe = tempfile.mkstemp(dir=existing, prefix=".qntrpo-probe.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(
            f"cannot write tensorboard directory {target}: {exc.strerror or exc}; choose another tensorboard",
            ("tensorboard",),
        ) from None


def run_log_dir(root: str | Path, env_id: str, label: str, seed: int) -> Path:
    """Where a run's events go under ``root``: ``<env>/<label>/seed-<s>``, the layout of a sweep directory."""
    return Path(root) / env_id / label / f"seed-{seed}"


class TensorBoardLogger:
    """A ``learn`` callback that writes each progress row; ``resumed_at`` is the env step of the checkpoint
    a resumed run starts from (``None`` for a new run, whose settings are written once)."""

    def __init__(self, log_dir: str | Path, settings: dict[str, Any], resumed_at: int | None = None):
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(str(log_dir), purge_step=None if resumed_at is None else resumed_at + 1)
        if resumed_at is None:
            self._write_settings(settings)

    def _write_settings(self, settings: dict[str, Any]) -> None:
        from torch.utils.tensorboard.summary import hparams

        flat = {k: _hparam_value(v) for k, v in settings.items()}
        writer = self.writer.file_writer  # into the run's own event file, as SB3's HParam output does
        assert writer is not None  # SummaryWriter opens it on construction
        for summary in hparams(flat, {"rollout/return_mean": math.nan}):
            writer.add_summary(summary)
        table = "\n".join(
            ["| setting | value |", "|---|---|"] + [f"| {k} | {json.dumps(v)} |" for k, v in settings.items()]
        )
        self.writer.add_text("settings", table, 0)

    def __call__(self, row: dict[str, Any]) -> None:
        step = int(row["env_steps"])
        for column, value in row.items():
            if isinstance(value, bool | int | float) and column != "env_steps":
                self.writer.add_scalar(tag(column), float(value), step)
        self.writer.flush()  # a row in progress.csv is a row in TensorBoard, even if the run is killed next

    def close(self) -> None:
        self.writer.close()


def _hparam_value(value: Any) -> bool | int | float | str:
    if isinstance(value, bool | int | float | str):
        return value
    return json.dumps(value)
