"""Where whole training runs spent their time: seconds per 1M env steps by phase, from their progress.csv.

    python -m bench.phases ROOT [ROOT ...] [--labels trpo-zoo,sb3-trpo] [--name phases]

ROOT is a sweep's run tree (``ENV/LABEL/seed-N/progress.csv``, e.g. a committed archive unpacked with
``qntrpo unpack``). Per env and label, mean over seeds: the seconds per 1M env steps in total and in each
phase the run logged (sampling, advantages, value fit, policy step; an sb3-contrib run logs its rollout, and
the rest of its iteration is its train()), with the Fisher-vector products per policy step. ``learner`` is
an engine iteration's wall time after its advantages: the value fit and the policy step, one after the other,
or side by side where the run fit its critic in its own thread (``critic_thread``, the default since it
came), when it is about the longer of the two. The runs' conditions are theirs (a sweep runs two at a
time), so compare labels of one sweep, not across machines.

Writes ``bench/results/NAME.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd

RESULTS = Path(__file__).parent / "results"
PHASES = ("time_sampling", "time_advantages", "time_value", "time_policy")


def phases(run_dirs: list[Path]) -> dict[str, float]:
    """Seconds per 1M env steps by phase, and Fisher products per step, averaged over ``run_dirs``."""
    per_run = []
    for run in run_dirs:
        progress = pd.read_csv(run / "progress.csv")
        scale = 1e6 / float(progress["env_steps"].iloc[-1])
        row = {"total": float(progress["time_total"].sum()) * scale}
        for phase in PHASES:
            if phase in progress:
                row[phase.removeprefix("time_")] = float(progress[phase].sum()) * scale
        if "time_value" in progress:  # the engine's: the critic fit and the policy step, in sequence or beside
            row["learner"] = row["total"] - row["sampling"] - row.get("advantages", 0.0)
        else:  # an SB3 iteration: its rollout, then train() (policy step and critic)
            row["train"] = row["total"] - row["sampling"]
        if "fisher_products" in progress:
            row["fisher_products_per_step"] = float(progress["fisher_products"].mean())
        per_run.append(row)
    keys = [k for k in per_run[0] if all(k in r for r in per_run)]
    return {"seeds": len(per_run), **{k: sum(r[k] for r in per_run) / len(per_run) for k in keys}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.phases", description=__doc__.split("\n\n")[0])
    parser.add_argument("roots", nargs="+", type=Path)
    parser.add_argument("--labels", default=None, help="comma-separated labels to include (default: all)")
    parser.add_argument("--name", default="phases")
    args = parser.parse_args(argv)
    wanted = None if args.labels is None else args.labels.split(",")
    groups: dict[tuple[str, str], list[Path]] = {}
    for root in args.roots:
        for progress in sorted(root.glob("*/*/seed-*/progress.csv")):
            run = progress.parent
            env, label = run.parent.parent.name, run.parent.name
            if wanted is None or label in wanted:
                groups.setdefault((env, label), []).append(run)
    if not groups:
        parser.error(f"no ENV/LABEL/seed-N/progress.csv under {', '.join(map(str, args.roots))}")
    order = {label: i for i, label in enumerate(wanted or [])}
    keys = sorted(groups, key=lambda k: (k[0], order.get(k[1], len(order)), k[1]))
    results = {f"{env}/{label}": phases(groups[env, label]) for env, label in keys}
    command = "python -m bench.phases " + " ".join(map(str, args.roots))
    if wanted is not None:
        command += f" --labels {args.labels}"
    lines = [
        "# Where training runs spent their time",
        "",
        f"`{command}`: seconds per 1M env steps, mean over seeds, as the runs logged them in progress.csv "
        "(under their sweep's conditions). `learner` is an engine iteration's wall time after its advantages: "
        "the value fit and the policy step, in sequence, or side by side with the critic in its own thread. "
        "An sb3-contrib iteration logs its rollout; `train` is the rest (its policy step and critic fit).",
        "",
        "| env | label | seeds | total | sampling | advantages | value fit | policy step | learner | train | "
        "Fisher products per step |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def cell(r: dict[str, float], key: str, digits: int = 0) -> str:
        return f"{r[key]:.{digits}f}" if key in r else "—"

    for name, r in results.items():
        env, label = name.split("/")
        lines.append(
            f"| {env} | {label} | {r['seeds']} | {cell(r, 'total')} | {cell(r, 'sampling')} | "
            f"{cell(r, 'advantages')} | {cell(r, 'value')} | {cell(r, 'policy')} | {cell(r, 'learner')} | "
            f"{cell(r, 'train')} | "
            f"{cell(r, 'fisher_products_per_step', 1)} |"
        )
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps({"command": command, "results": results}, indent=2))
    (RESULTS / f"{args.name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
