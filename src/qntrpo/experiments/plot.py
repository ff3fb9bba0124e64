"""Learning curves in the style of the paper's Figure 2: return vs environment steps, mean ± std over seeds."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ConfigError
from ..io import check_writable_directory
from ..run import RunDirectory

PEER_COLORS = {"sb3-trpo": "tab:green", "sb3-qntrpo": "tab:orange"}


def load_curves(run_dirs: Sequence[str | Path]) -> dict[str, dict[str, list[pd.DataFrame]]]:
    """{env_id: {label: [progress frames]}} for the given run directories (label defaults to the algorithm)."""
    curves: dict[str, dict[str, list[pd.DataFrame]]] = defaultdict(lambda: defaultdict(list))
    for d in run_dirs:
        run = RunDirectory(d)
        config = run.read_config()
        progress = run.read_progress()
        if progress.empty or "return_mean" not in progress:
            raise ConfigError(f"{run.progress_path} has no iterations yet: train the run before plotting it")
        label = config.get("label") or config["algo"]
        curves[config["env_id"]][label].append(progress[["iteration", "env_steps", "return_mean"]].dropna())
    return curves


def check_plot_path(out: str | Path) -> None:
    """Refuse, as bad input, a figure path that is a directory or whose directory cannot be written."""
    out = Path(out)
    if out.is_dir():
        raise ConfigError(f"out {out} is a directory: give a .png file path, e.g. {out / 'curves.png'}", ("out",))
    check_writable_directory(out.parent, "plot directory")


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
    check_plot_path(out)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..algos import REGISTRY

    colors = {**{name: a.color for name, a in REGISTRY.items()}, **PEER_COLORS}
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
    tmp = out.with_name(f".{out.name}.tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(out)
    return out
