"""QNTRPO's inner solve with a residual stop: how far CG's tolerance can rise before the step changes.

    python -m bench.inner_solve [--env Hopper-v5] [--warmup 20] [--batches 10] [--tols 1e-10,1e-2,...]

A QNTRPO agent with the defaults trains ``--warmup`` iterations, then on each of the next ``--batches``
batches the policy step is solved again with CG's relative tolerance (``QNTRMOptions.cg_tol``, residual
‖F x − g‖ ≤ tol·‖g‖) at each of ``--tols``, the first being the defaults' (1e-10, which the 25-iteration
budget never reaches). The agent itself goes on with the defaults' step, so every tolerance is measured on
the same batches. Per tolerance: CG iterations and Fisher products per step, the seconds of the step, and
its agreement with the defaults' step — the distance between the two new parameter vectors relative to the
defaults' step length, and the KL and surrogate gain each reaches. One torch thread.

Writes ``bench/results/inner-solve.{json,md}``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import statistics
import time
from pathlib import Path

import torch

from qntrpo.algos import ALGORITHMS
from qntrpo.algos.qntrpo import qntrpo_step
from qntrpo.engine.agent import machine


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.inner_solve", description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--batches", type=int, default=10)
    parser.add_argument("--tols", default="1e-10,1e-3,1e-2,3e-2,1e-1")
    parser.add_argument("--out", type=Path, default=Path("bench/results"))
    args = parser.parse_args(argv)
    tols = [float(t) for t in args.tols.split(",")]
    torch.set_num_threads(1)
    agent = ALGORITHMS["qntrpo"](args.env, seed=0, n_workers=1, critic_thread=False)
    for _ in range(args.warmup):
        agent.train_iteration()
    config = agent.config
    rows: dict[float, list[dict[str, float]]] = {tol: [] for tol in tols}
    own_step = agent.policy_step

    def measured(problem):
        options = config.qntrm_options()
        steps = {}
        for tol in tols:
            twin = problem.twin()
            started = time.perf_counter()
            step = qntrpo_step(twin, dataclasses.replace(options, cg_tol=tol), **config.step_guards())
            seconds = time.perf_counter() - started
            steps[tol] = step
            rows[tol].append(
                {
                    "cg_iterations": step.cg_iterations,
                    "fisher_products": twin.n_fvp,
                    "seconds": seconds,
                    "kl": step.kl,
                    "gain": step.surrogate_after - step.surrogate_before,
                }
            )
        reference = steps[tols[0]].theta - problem.theta_old
        for tol in tols:
            change = float(torch.linalg.vector_norm(steps[tol].theta - steps[tols[0]].theta))
            rows[tol][-1]["relative_change"] = change / max(float(torch.linalg.vector_norm(reference)), 1e-30)
        return own_step(problem)  # the agent goes on with the defaults' step

    agent.policy_step = measured  # type: ignore[method-assign]
    for _ in range(args.batches):
        agent.train_iteration()
    agent.close()

    keys = ("cg_iterations", "fisher_products", "seconds", "relative_change", "kl", "gain")
    medians = {tol: {key: statistics.median(r[key] for r in rows[tol]) for key in keys} for tol in tols}
    worst = {tol: max(r["relative_change"] for r in rows[tol]) for tol in tols}
    base = medians[tols[0]]
    lines = [
        "# QNTRPO's inner solve with a residual stop",
        "",
        f"`python -m bench.inner_solve --env {args.env} --warmup {args.warmup} --batches {args.batches} --tols "
        f"{args.tols}` on {machine()} (Python {platform.python_version()}, torch {torch.__version__}).",
        "",
        f"The defaults' policy step on {args.batches} batches of a {args.env} run after {args.warmup} iterations, "
        "solved again at each CG tolerance; medians over the batches (the largest step change in brackets). "
        "The step change is ‖θ_tol − θ_default‖ / ‖θ_default − θ_old‖.",
        "",
        "| CG tolerance | CG iterations / step | Fisher products / step | step seconds | ratio | step change "
        "(largest) | KL | surrogate gain |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for tol in tols:
        m = medians[tol]
        lines.append(
            f"| {tol:g} | {m['cg_iterations']:.0f} | {m['fisher_products']:.0f} | {m['seconds']:.3f} | "
            f"{m['seconds'] / base['seconds']:.2f} | {m['relative_change']:.2e} ({worst[tol]:.2e}) | "
            f"{m['kl']:.5f} | {m['gain']:.5f} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "inner-solve.md").write_text("\n".join(lines) + "\n")
    record = {"env": args.env, "machine": machine(), "rows": {str(t): r for t, r in rows.items()}}
    (args.out / "inner-solve.json").write_text(json.dumps(record, indent=2) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
