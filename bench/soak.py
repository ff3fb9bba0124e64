"""Soak run: a long QNTRPO run with its memory, open files and processes recorded every iteration.

    python -m bench.soak [--env Humanoid-v5] [--steps 1000000] [--name soak]

Writes ``bench/results/NAME.json`` (one record per iteration) and ``NAME.md``: resident memory of the
training process and its sampling workers, open file descriptors and child processes, and whether any
of them grew after warm-up (the first 10% of the iterations).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from bench.__main__ import RESULTS, SETTINGS, machine


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.soak", description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="Humanoid-v5")
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--name", default="soak")
    args = parser.parse_args(argv)
    import psutil
    import torch

    from qntrpo import QNTRPO
    from qntrpo.io import atomic_write_json, atomic_write_text

    torch.set_num_threads(1)
    me = psutil.Process()
    records = []
    started = time.perf_counter()

    def record(row: dict) -> None:
        children = me.children(recursive=True)
        records.append(
            {
                "iteration": row["iteration"],
                "env_steps": row["env_steps"],
                "return_mean": row["return_mean"],
                "elapsed_s": time.perf_counter() - started,
                "rss_main_mb": me.memory_info().rss / 2**20,
                "rss_total_mb": (me.memory_info().rss + sum(c.memory_info().rss for c in children)) / 2**20,
                "open_files": me.num_fds(),
                "children": len(children),
            }
        )
        print(
            f"{row['iteration']:4d} {row['env_steps']:8d} return {row['return_mean']:8.1f} "
            f"rss {records[-1]['rss_total_mb']:7.0f} MB fds {records[-1]['open_files']} children {len(children)}",
            flush=True,
        )

    agent = QNTRPO(args.env, seed=0, **SETTINGS)
    agent.learn(args.steps, callback=record)
    agent.close()
    warm = max(1, len(records) // 10)
    after = records[warm:]
    summary = {
        "rss_total_mb_after_warmup": [min(r["rss_total_mb"] for r in after), max(r["rss_total_mb"] for r in after)],
        "rss_growth_after_warmup_mb": after[-1]["rss_total_mb"] - after[0]["rss_total_mb"],
        "open_files": sorted({r["open_files"] for r in records}),
        "children": sorted({r["children"] for r in records}),
        "steps_per_s": records[-1]["env_steps"] / records[-1]["elapsed_s"],
    }
    result = {
        "name": args.name,
        "command": "python -m bench.soak " + " ".join(argv or sys.argv[1:]),
        "env": args.env,
        "settings": SETTINGS,
        "machine": machine(),
        "summary": summary,
        "records": records,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    atomic_write_json(RESULTS / f"{args.name}.json", result)
    lo, hi = summary["rss_total_mb_after_warmup"]
    md = [
        f"# Soak run `{args.name}`",
        "",
        f"Command: `{result['command']}`  ",
        f"{args.env}, {records[-1]['env_steps']:,} env steps in {records[-1]['elapsed_s'] / 60:.1f} min "
        f"({summary['steps_per_s']:.0f} steps/s overall), settings {SETTINGS}.",
        "",
        f"* Resident memory (process + workers) after warm-up: {lo:.0f}–{hi:.0f} MB; change from the first to "
        f"the last iteration after warm-up: {summary['rss_growth_after_warmup_mb']:+.0f} MB.",
        f"* Open file descriptors seen: {summary['open_files']}; child processes seen: {summary['children']}.",
        f"* Batch return: {records[0]['return_mean']:.0f} at the first iteration, "
        f"{np.nanmean([r['return_mean'] for r in records[-5:]]):.0f} over the last five.",
    ]
    atomic_write_text(RESULTS / f"{args.name}.md", "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
