"""The critic fit beside the policy step against one after the other, side by side in one run.

    python -m bench.critic_thread [--envs Hopper-v5,HalfCheetah-v5] [--iterations 8] [--repeats 3]

Per env and algorithm (QNTRPO and TRPO with the defaults), agents with ``critic_thread`` off and on train
``--iterations`` iterations each from the same seed, alternating, ``--repeats`` times, after one warm-up
iteration each. Sampling is in this process (``n_workers=1``) so that the two threads of the learner are
the only work on the machine. Both orders compute the same numbers (``tests/test_engine.py``); this
measures what the second thread saves: the seconds per iteration and the policy-step-plus-fit time, and
their ratio (thread / sequential).

Writes ``bench/results/critic-thread.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import torch

from qntrpo.algos import ALGORITHMS
from qntrpo.engine.agent import machine


def measure(env: str, algo: str, thread: bool, iterations: int) -> dict[str, float]:
    agent = ALGORITHMS[algo](env, seed=0, n_workers=1, critic_thread=thread)
    agent.train_iteration()  # warm-up: the first iteration builds the sampler and the thread
    started = time.perf_counter()
    rows = [agent.train_iteration().row(algo) for _ in range(iterations)]
    wall = time.perf_counter() - started
    agent.close()
    learner = sum(r["time_total"] - r["time_sampling"] - r["time_advantages"] for r in rows)
    return {"per_iteration": wall / iterations, "learner_per_iteration": learner / iterations}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.critic_thread", description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default="Hopper-v5,HalfCheetah-v5")
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("bench/results"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    results: dict[str, dict[str, dict[str, list[dict[str, float]]]]] = {}
    for env in args.envs.split(","):
        for algo in ("qntrpo", "trpo"):
            runs: dict[str, list[dict[str, float]]] = {"sequential": [], "thread": []}
            for _ in range(args.repeats):
                for mode, thread in (("sequential", False), ("thread", True)):
                    runs[mode].append(measure(env, algo, thread, args.iterations))
            results.setdefault(env, {})[algo] = runs
    lines = [
        "# The critic fit beside the policy step",
        "",
        f"`python -m bench.critic_thread --envs {args.envs} --iterations {args.iterations} --repeats "
        f"{args.repeats}` on {machine()} (Python {platform.python_version()}, torch {torch.__version__}).",
        "",
        "Seconds per iteration (sampling in this process) and of the learner's part (value fit and policy "
        "step), medians over the repeats; the ratio is thread / sequential.",
        "",
        "| task | algorithm | s / iteration, sequential | with the thread | ratio | learner s, sequential | "
        "with the thread | ratio |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for env, algos in results.items():
        for algo, runs in algos.items():
            med = {
                mode: {k: statistics.median(r[k] for r in rs) for k in ("per_iteration", "learner_per_iteration")}
                for mode, rs in runs.items()
            }
            s, t = med["sequential"], med["thread"]
            lines.append(
                f"| {env} | {algo} | {s['per_iteration']:.3f} | {t['per_iteration']:.3f} | "
                f"{t['per_iteration'] / s['per_iteration']:.2f} | {s['learner_per_iteration']:.3f} | "
                f"{t['learner_per_iteration']:.3f} | {t['learner_per_iteration'] / s['learner_per_iteration']:.2f} |"
            )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "critic-thread.json").write_text(json.dumps({"machine": machine(), "results": results}, indent=1))
    (args.out / "critic-thread.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
