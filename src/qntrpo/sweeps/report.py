"""Reports of a sweep directory: learning curves per env and a Markdown table (the paper's Figure 2 and Table 2).

For every (env, label) group of runs under ``DIR/<env>/<label>/seed-<s>/``:

* final deterministic evaluation return — mean ± std over seeds of each seed's mean over ``eval_episodes``
  episodes (computed once and cached in the run's ``eval.json``);
* training return at fixed budgets — the batch-mean return interpolated at each budget, mean ± std over
  seeds (only if every seed reached the budget);
* area under the curve — the batch-mean return averaged over env steps, from the first iteration to the
  shortest seed's last step;
* env steps to reach the env's threshold — the first iteration whose 5-iteration running mean of the
  batch return reaches it (median over the seeds that did, with their count);
* wall time per iteration and per 1M env steps (mean over seeds).

and, for qntrpo's own algorithms, what the policy steps did (means over iterations, then over seeds): the
KL(π_old‖π_new) per iteration, the policy's entropy at the end, the share of QNTRM's inner steps that were
quasi-Newton, dogleg and scaled-gradient steps, the share of its inner iterations whose (s, y) pair entered
the BFGS model, and the share of iterations whose step the final KL check shortened.

Then the paper's Table 2, seconds per iteration per label and env with each label's ratio to TRPO's and the
machines the runs were timed on, and, for several envs, the paper's Figure 2: a panel per env, return
against iterations when every run has the same batch size.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..algos import PEERS
from ..errors import ConfigError
from ..io import atomic_write_json, atomic_write_text, check_writable_directory, read_json, remove_stale_temporaries
from ..policy.envs import env_directory
from ..run import RunDirectory
from .plot import read_run_config
from .spec import parse_grid_label


def find_runs(root: Path) -> list[RunDirectory]:
    return [RunDirectory(p.parent) for p in sorted(root.glob("*/*/seed-*/config.json"))]


def _seed(run: RunDirectory) -> int:
    return int(run.path.name.removeprefix("seed-"))


def evaluate_run(run: RunDirectory, episodes: int, envs: Collection[str] = ()) -> dict[str, Any]:
    """Deterministic evaluation of a finished run, cached in ``eval.json`` next to its model (valid while the
    model file's SHA-256 and the number of episodes are those it was computed for, so that it survives
    ``qntrpo pack`` and ``unpack``).

    ``envs`` are the env ids the user named: a run's ``module:EnvId`` id imports its module only if it is
    one of them (:func:`~qntrpo.policy.envs.check_env_id`); an id read from the run's files alone is refused."""
    import hashlib

    cache = run.path / "eval.json"
    model = run.model_path if run.model_path.exists() else run.peer_model_path
    digest = hashlib.sha256(model.read_bytes()).hexdigest()
    if cache.exists():
        cached = read_json(cache, str(cache), fix="remove it, and the report evaluates the run again")
        if (
            isinstance(cached, dict)
            and cached.get("episodes") == episodes
            and cached.get("model_sha256") == digest
            and _numbers(cached.get("returns"), episodes)
            and _numbers([cached.get("mean_return"), cached.get("std_return")], 2)
        ):
            return cached  # a cache of another shape is evaluated again, as a stale one is
    config = read_run_config(run)
    named = config.get("env_id") if config.get("env_id") in envs else None  # allowed to import its module
    if config["algo"] in PEERS:
        from ..integrations.peer import evaluate_peer

        returns = evaluate_peer(run.path, episodes, env=named)
    else:
        import torch

        from ..engine.agent import PolicyOptimizer

        torch.set_num_threads(1)
        agent = PolicyOptimizer.load(model, env=named)
        returns = agent.evaluate(episodes)
    result = {
        "episodes": episodes,
        "returns": returns,
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "model_sha256": digest,
    }
    atomic_write_json(cache, result)
    return result


def _numbers(values: Any, count: int) -> bool:
    """Whether ``values`` is a list of ``count`` real numbers (what an eval.json of this library holds)."""
    return (
        isinstance(values, list)
        and len(values) == count
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    )


def _pm(values: list[float], digits: int = 0) -> str:
    values = [v for v in values if not math.isnan(v)]
    if not values:
        return "—"
    return f"{np.mean(values):.{digits}f} ± {np.std(values):.{digits}f}"


def _returns(values: list[float]) -> str:
    """Returns' mean ± std to three significant digits or more: whole numbers from 100 on, one decimal from
    10, two below (Reacher's −4.1 and −3.8 are not both −4)."""
    values = [v for v in values if not math.isnan(v)]
    size = abs(float(np.mean(values))) if values else 0.0
    return _pm(values, 0 if size >= 100 else 1 if size >= 10 else 2)


def group_metrics(
    runs: list[RunDirectory],
    progress: list[pd.DataFrame],
    budgets: list[int],
    threshold: float | None,
    episodes: int,
    envs: Collection[str] = (),
) -> dict[str, Any]:
    """The table's numbers for one label's ``runs``, whose progress.csv frames are ``progress`` (``envs``: as
    for :func:`evaluate_run`)."""
    finals = [evaluate_run(r, episodes, envs)["mean_return"] for r in runs if r.is_complete()]
    curves = [p[["env_steps", "return_mean"]].dropna() for p in progress]
    end = min(c["env_steps"].max() for c in curves)
    start = max(c["env_steps"].min() for c in curves)
    grid = np.linspace(start, end, 200) if end > start else np.array([end])
    auc = [float(np.mean(np.interp(grid, c["env_steps"], c["return_mean"]))) for c in curves]
    totals = [int(p["env_steps"].max()) for p in progress]  # batches with no finished episode count too
    at_budget = {}
    for b in budgets:
        if all(total >= b for total in totals):
            at_budget[b] = [float(np.interp(b, c["env_steps"], c["return_mean"])) for c in curves]
    reached = []
    if threshold is not None:
        for c in curves:
            smooth = c["return_mean"].rolling(5, min_periods=1).mean()
            hit = c["env_steps"][smooth >= threshold]
            if len(hit):
                reached.append(int(hit.iloc[0]))
    per_iter = [float(p["time_total"].mean()) for p in progress if "time_total" in p]
    per_million = [float(p["time_total"].sum() / p["env_steps"].max() * 1e6) for p in progress if "time_total" in p]
    machines = sorted({m for r in runs for m in read_run_config(r).get("machines", ["not recorded"])})
    return {
        "seeds": len(runs),
        "complete": len(finals),
        "final": finals,
        "auc": auc,
        "at_budget": at_budget,
        "reached": reached,
        "time_per_iteration": per_iter,
        "time_per_million": per_million,
        "steps": totals,
        "machines": machines,
    }


STEP_KINDS = ("steps_qn", "steps_dogleg", "steps_gd")


def step_metrics(progress: list[pd.DataFrame]) -> dict[str, list[float]] | None:
    """Per seed (one progress.csv frame each): mean KL per iteration, last entropy, shares of inner-step
    kinds, of inner iterations whose pair entered the BFGS model, and of shortened steps."""
    if not all({"kl", "entropy"} <= set(p.columns) for p in progress):
        return None  # a peer's progress.csv has no step details
    keys = ("kl", "entropy_end", "qn", "dogleg", "gd", "bfgs", "shortened", "negative")
    out: dict[str, list[float]] = {key: [] for key in keys}
    for p in progress:
        out["kl"].append(float(p["kl"].mean()))
        out["entropy_end"].append(float(p["entropy"].dropna().iloc[-1]))
        if set(STEP_KINDS) <= set(p.columns):
            # Steihaug's negative-curvature steps (the structured model) are a fourth kind, where recorded
            kinds = p[[*STEP_KINDS, "steps_negative"] if "steps_negative" in p else list(STEP_KINDS)].sum()
            for key, kind in zip(("qn", "dogleg", "gd", "negative"), (*STEP_KINDS, "steps_negative")):
                out[key].append(float(kinds.get(kind, 0.0) / max(kinds.sum(), 1)))
            out["bfgs"].append(float(p["bfgs_updates"].sum() / max(p["inner_iterations"].sum(), 1)))
            if "step_reason" in p:
                reasons = p["step_reason"].fillna("").astype(str)
                out["shortened"].append(float(reasons.str.contains("final KL check").mean()))
    return out


def time_section(groups: dict[str, dict[str, list[RunDirectory]]], progress: dict[Path, pd.DataFrame]) -> list[str]:
    """The paper's Table 2: seconds per iteration, mean ± std over every iteration of every seed, per label
    and env; each label's ratio to TRPO's where one label of the report is TRPO; the machines named."""
    labels = sorted({label for by_label in groups.values() for label in by_label})
    envs = sorted(groups)
    seconds = {}
    for env, by_label in groups.items():
        for label, runs in by_label.items():
            frames = [progress[r.path] for r in runs]
            timed = [f["time_total"].dropna().to_numpy() for f in frames if "time_total" in f]
            if timed:
                seconds[env, label] = np.concatenate(timed)
    runs = [r for by_label in groups.values() for rs in by_label.values() for r in rs]
    configs = [read_run_config(r) for r in runs]
    recorded = [c.get("machines", ["not recorded"]) for c in configs]
    machines = sorted({m for names in recorded for m in names} - {"not recorded"})
    if any("not recorded" in names for names in recorded):
        machines.append("for iterations run before config.json recorded the machine, not recorded")
    trpo = sorted({c.get("label") or c["algo"] for c in configs if c["algo"] == "trpo"})
    lines = [
        "## Seconds per iteration",
        "",
        "Wall time of an iteration (sampling, value fit, policy step), mean ± std over every iteration of "
        "every seed, under the runs' own conditions (a sweep on the local pool runs several at a time). "
        f"Machines: {'; '.join(machines)}.",
        "",
        "| algorithm | " + " | ".join(envs) + " |",
        "|---|" + "---|" * len(envs),
    ]
    for label in labels:
        cells = [_pm(list(seconds[env, label]), 2) + " s" if (env, label) in seconds else "—" for env in envs]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if len(trpo) == 1:
        for label in (label for label in labels if label != trpo[0]):
            cells = [
                f"{seconds[env, label].mean() / seconds[env, trpo[0]].mean():.2f}"
                if (env, label) in seconds and (env, trpo[0]) in seconds
                else "—"
                for env in envs
            ]
            lines.append(f"| {label} / {trpo[0]} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def grid_section(
    env: str, base: str, points: dict[str, dict[str, Any]], metrics: dict[str, Any], out: Path
) -> list[str]:
    """A grid's points ranked by AUC, and for a grid over one or two settings a heatmap of the final return
    and of the AUC (means over seeds), ``out/<env>-<base>-grid.png``."""
    ranked = sorted(points, key=lambda label: -float(np.mean(metrics[label]["auc"])))
    keys = list(next(iter(points.values())))
    lines = [f"Grid of `{base}` over {', '.join(keys)} ({len(points)} points), best AUC first:", ""]
    lines += ["| " + " | ".join([*keys, "seeds", "final eval return", "AUC"]) + " |", "|" + "---|" * (len(keys) + 3)]
    for label in ranked:
        m = metrics[label]
        lines.append(
            "| "
            + " | ".join(
                [*(str(points[label][k]) for k in keys), str(m["seeds"]), _returns(m["final"]), _returns(m["auc"])]
            )
            + " |"
        )
    lines.append("")
    if len(keys) <= 2:
        figure = out / f"{env}-{base}-grid.png"
        _heatmaps(points, keys, metrics, figure, f"{env}: {base}")
        lines += [f"![{base} grid]({figure.name})", ""]
    return lines


def _heatmaps(
    points: dict[str, dict[str, Any]], keys: list[str], metrics: dict[str, Any], path: Path, title: str
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted({p[keys[0]] for p in points.values()}, key=str)
    cols = sorted({p[keys[1]] for p in points.values()}, key=str) if len(keys) == 2 else [None]
    fig, axes = plt.subplots(1, 2, figsize=(5 + 1.2 * len(cols), 1.5 + 0.6 * len(rows)), squeeze=False)
    for ax, (name, field) in zip(axes[0], [("final eval return", "final"), ("AUC (mean return)", "auc")]):
        grid = np.full((len(rows), len(cols)), np.nan)
        for label, point in points.items():
            values = metrics[label][field]
            if values:
                col = cols.index(point[keys[1]]) if len(keys) == 2 else 0
                grid[rows.index(point[keys[0]]), col] = float(np.mean(values))
        image = ax.imshow(grid, cmap="viridis", aspect="auto")
        for (i, j), value in np.ndenumerate(grid):
            if not np.isnan(value):
                ax.text(j, i, f"{value:.0f}", ha="center", va="center", color="white", fontsize=9)
        ax.set_yticks(range(len(rows)), [str(r) for r in rows])
        ax.set_ylabel(keys[0])
        ax.set_xticks(range(len(cols)), [str(c) for c in cols] if len(keys) == 2 else [""])
        ax.set_xlabel(keys[1] if len(keys) == 2 else "")
        ax.set_title(name)
        fig.colorbar(image, ax=ax)
    fig.suptitle(title)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


def summary_section(metrics: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    """Every task's algorithms in one table, as rl-baselines3-zoo's benchmark gives them: the final
    deterministic return and the AUC (mean ± std over seeds), the seeds, the steps, the seconds per 1M
    steps and the machines they were timed on; the task's sections below hold the rest."""
    lines = [
        "## Summary",
        "",
        "| task | algorithm | final eval return | AUC (mean return) | seeds | env steps | s / 1M steps | timed on |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for env in sorted(metrics):
        for label, m in sorted(metrics[env].items()):
            lines.append(
                f"| {env} | {label} | {_returns(m['final'])} | {_returns(m['auc'])} | {m['seeds']} | "
                f"{min(m['steps']):,} | {_pm(m['time_per_million'], 0)} | {'; '.join(m['machines'])} |"
            )
    return [*lines, ""]


def build_report(
    root: str | Path,
    out: str | Path,
    budgets: list[int] | None = None,
    thresholds: dict[str, float] | None = None,
    episodes: int = 10,
    command: str | None = None,
    cells: Collection[tuple[str, str, int]] | None = None,
    title: str | None = None,
    envs: Collection[str] = (),
) -> Path:
    """Write ``out/report.md``, ``out/metrics.json`` and ``out/<env>.png``; return the Markdown path.

    ``cells`` (env, label, seed), if given, are the runs reported (a spec's cells: a sweep directory may
    hold the runs of several specs); ``title`` names the report (default: the directory's name); ``envs``
    the env ids whose modules the evaluations may import (:func:`evaluate_run`)."""
    from .plot import plot_runs

    root, out = Path(root), Path(out)
    check_writable_directory(out, "report directory")  # a file in the way is refused before any evaluation
    runs = find_runs(root)
    if cells is not None:  # a run's directory is its env id's directory name (namespaced ids: no "/")
        wanted = {(env_directory(env), label, seed) for env, label, seed in cells}
        runs = [r for r in runs if (r.path.parent.parent.name, r.path.parent.name, _seed(r)) in wanted]
    if not runs:
        raise ConfigError(f"no runs under {root}: expected {root}/<env>/<label>/seed-<s>/config.json")
    for run in runs:  # every config.json of the right types before anything is evaluated or written
        read_run_config(run)
    budgets = budgets or [250_000, 500_000, 1_000_000]
    thresholds = {env_directory(env): value for env, value in (thresholds or {}).items()}
    progress = {run.path: run.read_progress() for run in runs}  # read once, for every table
    groups: dict[str, dict[str, list[RunDirectory]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        if progress[run.path].empty:
            continue
        groups[run.path.parent.parent.name][run.path.parent.name].append(run)
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)  # of a report killed while it was being written
    lines = [f"# Results: {title or root.name}", ""]
    if command:
        lines += [f"Produced by `{command}`.", ""]
    lines += [
        f"Runs found: {len(runs)}. Final evaluation: {episodes} deterministic episodes per seed, after "
        f"the last iteration. Returns at budgets, AUC and steps to threshold use the training return: the "
        f"mean return of the episodes finished in each batch (5-iteration running mean for the threshold). "
        f"Mean ± std over seeds.",
        "",
    ]
    metrics: dict[str, Any] = {}
    summary_at = len(lines)  # where the summary of every task goes, once the tasks' metrics are known
    for env in sorted(groups):
        plot_runs([r.path for rs in groups[env].values() for r in rs], out / f"{env}.png")
        lines += [f"## {env}", "", f"![{env}]({env}.png)", ""]
        header = [
            "algorithm",
            "seeds",
            "env steps",
            "final eval return",
            *[f"return @ {b // 1000}k" for b in budgets],
            "AUC (mean return)",
            f"steps to {thresholds.get(env, '—')}",
            "s / iteration",
            "s / 1M steps",
        ]
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        metrics[env] = {}
        for label in sorted(groups[env]):
            runs_here = groups[env][label]
            m = group_metrics(
                runs_here, [progress[r.path] for r in runs_here], budgets, thresholds.get(env), episodes, envs
            )
            metrics[env][label] = m
            reached = (
                f"{int(np.median(m['reached'])):,} ({len(m['reached'])}/{m['seeds']})"
                if m["reached"]
                else ("not reached" if env in thresholds else "—")
            )
            row = [
                label,
                f"{m['complete']}/{m['seeds']}",
                f"{min(m['steps']):,}",
                _returns(m["final"]),
                *[_returns(m["at_budget"].get(b, [])) for b in budgets],
                _returns(m["auc"]),
                reached,
                _pm(m["time_per_iteration"], 2),
                _pm(m["time_per_million"], 0),
            ]
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
        found = {label: step_metrics([progress[r.path] for r in groups[env][label]]) for label in sorted(groups[env])}
        steps = {label: m for label, m in found.items() if m is not None}
        if steps:
            lines += [
                "What the policy steps did (per iteration, mean ± std over seeds; QNTRM's inner steps by kind):",
                "",
                "| algorithm | KL per iteration | entropy at the end | QN steps | dogleg steps | gradient steps "
                "| inner iterations with a BFGS update | steps shortened by the final KL check "
                "| negative-curvature steps |",
                "|---|---|---|---|---|---|---|---|---|",
            ]
            for label, m in steps.items():
                metrics[env][label]["policy_steps"] = m
                lines.append(
                    f"| {label} | {_pm(m['kl'], 4)} | {_pm(m['entropy_end'], 2)} | {_pm(m['qn'], 2)} | "
                    f"{_pm(m['dogleg'], 2)} | {_pm(m['gd'], 2)} | {_pm(m['bfgs'], 2)} | {_pm(m['shortened'], 2)} | "
                    f"{_pm(m['negative'], 2)} |"
                )
            lines.append("")
        grids: dict[str, dict[str, dict[str, Any]]] = defaultdict(dict)
        for label in metrics[env]:
            base, point = parse_grid_label(label)
            if point:
                grids[base][label] = point
        for base, points in grids.items():
            lines += grid_section(env, base, points, metrics[env], out)
    lines += time_section(groups, progress)
    if len(groups) > 1:
        lines[summary_at:summary_at] = summary_section(metrics)
    if len(groups) > 1:  # the paper's Figure 2: a panel per task, in two columns
        every = [r for labels in groups.values() for rs in labels.values() for r in rs]
        batches = {read_run_config(r).get("hyperparameters", {}).get("batch_size") for r in every}
        x = "iteration" if len(batches) == 1 and None not in batches else "env_steps"
        plot_runs([r.path for r in every], out / "curves.png", x=x, columns=2)
        axis = f"iterations of {batches.pop():,} steps" if x == "iteration" else "environment steps"
        lines += ["## Every task", "", f"Average batch return against {axis}, mean ± std over seeds.", ""]
        lines += ["![every task](curves.png)", ""]
    atomic_write_json(out / "metrics.json", metrics)
    report = out / "report.md"
    atomic_write_text(report, "\n".join(lines) + "\n")
    return report
