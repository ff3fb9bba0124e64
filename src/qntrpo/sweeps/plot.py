"""Learning curves in the style of the paper's Figure 2: return vs environment steps, mean ± std over seeds."""

from __future__ import annotations

import json
import shutil
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import ConfigError
from ..io import check_writable_directory
from ..run import RunDirectory


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_name(value: Any) -> bool:
    return isinstance(value, str) and bool(value.strip())


# The keys of a run's config.json that plots and reports use, with the type a qntrpo run writes there:
# (key, test, what a run writes); a nested key is written "outer.inner". RunDirectory.read_config refuses
# a config without algo, env_id or seed; the others may be missing.
RUN_CONFIG_TYPES: tuple[tuple[str, Callable[[Any], bool], str], ...] = (
    ("algo", _is_name, "the algorithm's name, a string"),
    ("env_id", _is_name, "the environment's id, a string"),
    ("seed", lambda v: _is_int(v) and v >= 0, "a non-negative integer"),
    ("label", lambda v: v is None or _is_name(v), "a string (or null)"),
    ("machines", lambda v: isinstance(v, list) and all(isinstance(m, str) for m in v), "a list of strings"),
    ("hyperparameters.batch_size", _is_int, "an integer"),
)


def read_run_config(run: RunDirectory) -> dict[str, Any]:
    """``run``'s config.json, refused in one line naming the file and the key if a value plots and reports
    use is not of the type a qntrpo run writes (a file edited by hand, or crafted)."""
    config = run.read_config()
    for key, valid, what in RUN_CONFIG_TYPES:
        outer, _, inner = key.partition(".")
        holder = config.get(outer, {}) if inner else config
        name = inner or outer
        if name not in holder:
            continue  # read_config refuses a run without a required key
        value = holder[name]
        if not valid(value):
            text = json.dumps(value)
            text = text if len(text) <= 40 else text[:37] + "..."
            raise ConfigError(
                f"{run.config_path} has {key} {text}, where a qntrpo run writes {what}: "
                f"mend the file or leave the run out"
            )
    return config


def load_curves(run_dirs: Sequence[str | Path]) -> dict[str, dict[str, list[pd.DataFrame]]]:
    """{env_id: {label: [progress frames]}} for the given run directories (label defaults to the algorithm)."""
    curves: dict[str, dict[str, list[pd.DataFrame]]] = defaultdict(lambda: defaultdict(list))
    for d in run_dirs:
        run = RunDirectory(d)
        config = read_run_config(run)
        progress = run.read_progress()
        if progress.empty or "return_mean" not in progress:
            raise ConfigError(f"{run.progress_path} has no iterations yet: train the run before plotting it")
        label = config.get("label") or config["algo"]
        curves[config["env_id"]][label].append(progress[["iteration", "env_steps", "return_mean"]].dropna())
    return curves


def figure_formats() -> list[str]:
    """The file formats matplotlib writes a figure in here (its Agg canvas's, less PGF where its TeX
    system is missing), by file extension."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    formats = sorted(FigureCanvasAgg.get_supported_filetypes())
    if shutil.which(matplotlib.rcParams["pgf.texsystem"]) is None:
        formats.remove("pgf")  # matplotlib writes PGF through TeX, which is not installed
    return formats


def check_plot_path(out: str | Path) -> str:
    """The figure format of ``out`` (its extension); refuses, as bad input, a path that is a directory,
    whose extension matplotlib does not write, or whose directory cannot be written."""
    out = Path(out)
    if out.is_dir():
        raise ConfigError(f"out {out} is a directory: give a .png file path, e.g. {out / 'curves.png'}", ("out",))
    formats = figure_formats()
    extension = out.suffix[1:].lower()
    if extension not in formats:
        given = f"the extension .{out.suffix[1:]}" if extension else "no extension"
        raise ConfigError(
            f"out {out} has {given}, and a figure is written in the format its extension names: "
            f"end it with one of .{', .'.join(formats)}, e.g. {out.with_suffix('.png').name}",
            ("out",),
        )
    check_writable_directory(out.parent, "plot directory")
    return extension


def mean_std_curve(
    frames: list[pd.DataFrame], points: int = 200, x: str = "env_steps"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Interpolate each run's return onto a common grid of ``x`` (up to the shortest run) and average."""
    end = min(f[x].max() for f in frames)
    start = max(f[x].min() for f in frames)
    grid = np.linspace(start, end, points) if end > start else np.array([end])
    values = np.stack([np.interp(grid, f[x], f["return_mean"]) for f in frames])
    return grid, values.mean(0), values.std(0)


def plot_runs(
    run_dirs: Sequence[str | Path],
    out: str | Path,
    title: str | None = None,
    x: str = "env_steps",
    columns: int | None = None,
) -> Path:
    """One panel per env, return against ``x`` (``"env_steps"`` or ``"iteration"``), ``columns`` panels a row
    (default: all in one row)."""
    extension = check_plot_path(out)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..algos import PEERS, REGISTRY

    colors = {**{name: a.color for name, a in REGISTRY.items()}, **{name: p.color for name, p in PEERS.items()}}
    curves = load_curves(run_dirs)
    envs = sorted(curves)
    columns = min(columns or len(envs), len(envs))
    rows = -(-len(envs) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(5.5 * columns, 4 * rows), squeeze=False)
    for ax in axes.flat[len(envs) :]:
        ax.set_visible(False)
    for ax, env in zip(axes.flat, envs):
        for algo in sorted(curves[env]):
            frames = curves[env][algo]
            steps, mean, std = mean_std_curve(frames, x=x)
            color = colors.get(algo)  # known labels keep their colour; variants get matplotlib's cycle
            ax.plot(steps, mean, label=f"{algo} ({len(frames)} seed{'s' if len(frames) > 1 else ''})", color=color)
            if len(frames) > 1:
                ax.fill_between(steps, mean - std, mean + std, alpha=0.2, color=color)
        ax.set_title(env)
        ax.set_xlabel("iterations" if x == "iteration" else "environment steps")
        ax.set_ylabel("average batch return")
        ax.grid(alpha=0.3)
        ax.legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        fig.savefig(tmp, dpi=120, format=extension)  # the format out names, whatever tmp's name says
        tmp.replace(out)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)
    return out
