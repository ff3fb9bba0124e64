"""How fast QNTRPO's policy steps narrow the policy, by the number of inner steps QNTRM accepted in them.

    python research/narrowing.py runs/parity --label qntrpo-zoo-innerkl --out docs/results/narrowing

Reads the ``progress.csv`` of every seed of ``DIR/<env>/<label>/`` and, per task and third of the run (by
iteration), groups the iterations by their accepted inner steps (``inner_accepted``, the lowest and
highest counts pooled) and reports for each group the number of iterations, the mean change of the
policy's entropy per action dimension over the iteration and the mean KL of the step. If the inner steps
after the first narrow σ around a mean that has already moved (``docs/design.md``), iterations with more
accepted inner steps narrow it faster, at the same or a lower KL. The comparison is within a third of the
run, so that the training phase does not stand in for the count. ``--compare LABEL`` adds, for that label
and the main one, the distribution of the entropy change per iteration over the whole run (mean, 10th and
90th percentiles): a TRPO's, for instance. Writes ``OUT/narrowing.md`` and ``OUT/narrowing.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import pandas as pd

from qntrpo.errors import ConfigError
from qntrpo.io import atomic_write_json, atomic_write_text
from qntrpo.policy.envs import inspect_env

PHASES = 3


def _changes(sweep: Path, env: str, label: str, act_dim: int) -> tuple[pd.DataFrame, int]:
    """Every iteration but the first of every seed of ``sweep/env/label``, with its ``entropy_change`` per
    action dimension, and the number of seeds."""
    seeds = sorted((sweep / env / label).glob("seed-*/progress.csv"))
    if not seeds:
        raise ConfigError(f"no runs in {sweep / env / label}: is {label} one of the sweep's labels?")
    frames = []
    for path in seeds:
        progress = pd.read_csv(path)
        progress["entropy_change"] = progress["entropy"].diff() / act_dim
        frames.append(progress.iloc[1:])
    return pd.concat(frames), len(seeds)


def _distribution(changes: pd.Series, seeds: int) -> dict[str, float]:
    quantiles = changes.quantile([0.1, 0.9])
    return {"seeds": seeds, "mean": float(changes.mean()), "q10": float(quantiles[0.1]), "q90": float(quantiles[0.9])}


def narrowing(
    sweep: Path, env: str, label: str, compare: tuple[str, ...] = (), lowest: int = 5, highest: int = 8
) -> dict[str, Any]:
    """The tables of the module docstring for one task: rows (phase, accepted, iterations, ΔH per action
    dimension, KL) over all seeds of ``sweep/env/label``, and the distribution of ΔH for it and ``compare``."""
    act_dim = inspect_env(env).act_dim
    data, n_seeds = _changes(sweep, env, label, act_dim)
    if "inner_accepted" not in data:
        raise ConfigError(f"{sweep / env / label} has no inner_accepted column: {label} is not a QNTRPO run")
    distributions = {label: _distribution(data["entropy_change"], n_seeds)}
    for other in compare:
        changes, seeds = _changes(sweep, env, other, act_dim)
        distributions[other] = _distribution(changes["entropy_change"], seeds)
    last = int(data["iteration"].max())
    data["phase"] = ((data["iteration"] - 1) * PHASES // last).clip(upper=PHASES - 1)
    data["accepted"] = data["inner_accepted"].clip(lowest, highest)
    rows = []
    for (phase, accepted), group in data.groupby(["phase", "accepted"]):
        start, end = int(phase) * last // PHASES + 1, (int(phase) + 1) * last // PHASES
        rows.append(
            {
                "iterations": f"{start}-{end}",
                "accepted": int(accepted),
                "n": len(group),
                "entropy_change": float(group["entropy_change"].mean()),
                "kl": float(group["kl"].mean()),
            }
        )
    return {
        "env": env,
        "label": label,
        "seeds": n_seeds,
        "act_dim": act_dim,
        "lowest": lowest,
        "highest": highest,
        "rows": rows,
        "distributions": distributions,
    }


def markdown(tables: list[dict[str, Any]], command: str) -> str:
    lines = [f"# Entropy change per policy step by accepted inner steps\n\n    {command}\n"]
    for table in tables:
        lo, hi = table["lowest"], table["highest"]
        lines += [
            f"## {table['env']}, {table['label']} ({table['seeds']} seeds, {table['act_dim']} action dimensions)\n",
            f"Accepted inner steps ≤ {lo} and ≥ {hi} are pooled; ΔH is the entropy's change over the iteration per "
            "action dimension, KL the step's actual KL.\n",
            "| iterations | accepted inner steps | iterations in the group | mean ΔH per action dim | mean KL |",
            "|---|---|---|---|---|",
        ]
        for row in table["rows"]:
            accepted = {lo: f"≤ {lo}", hi: f"≥ {hi}"}.get(row["accepted"], str(row["accepted"]))
            lines.append(
                f"| {row['iterations']} | {accepted} | {row['n']} | {row['entropy_change']:+.4f} | {row['kl']:.4f} |"
            )
        lines += [
            "\nΔH per action dimension and iteration over the whole run:\n",
            "| label | seeds | mean | 10th percentile | 90th percentile |",
            "|---|---|---|---|---|",
        ]
        for name, d in table["distributions"].items():
            lines.append(f"| {name} | {d['seeds']} | {d['mean']:+.4f} | {d['q10']:+.4f} | {d['q90']:+.4f} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python research/narrowing.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", type=Path, help="sweep directory (DIR/<env>/<label>/seed-<s>/)")
    parser.add_argument("--label", required=True, help="the QNTRPO label to read")
    parser.add_argument("--compare", action="append", default=[], help="another label to set beside it (repeatable)")
    parser.add_argument("--env", action="append", help="task (repeatable; default: every task that has the label)")
    parser.add_argument("--out", required=True, type=Path, help="directory for narrowing.md and narrowing.json")
    args = parser.parse_args(argv)
    envs = args.env or sorted(p.parent.name for p in args.sweep.glob(f"*/{args.label}") if p.is_dir())
    try:
        if not envs:
            raise ConfigError(f"no task in {args.sweep} has runs labelled {args.label}")
        tables = [narrowing(args.sweep, env, args.label, tuple(args.compare)) for env in envs]
    except ConfigError as exc:
        print(f"narrowing: error: {exc}", file=sys.stderr)
        return 2
    command = "python research/narrowing.py " + " ".join(sys.argv[1:] if argv is None else argv)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out / "narrowing.json", {"command": command, "tables": tables})
    text = markdown(tables, command)
    atomic_write_text(args.out / "narrowing.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
