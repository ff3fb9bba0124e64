"""``qntrpo.integrations.sb3.QNTRPO`` (the line ``qntrpo.sb3.QNTRPO``) against sb3-contrib's TRPO, whole runs
side by side in one process.

    python -m bench.sb3_class [--env Hopper-v5] [--iterations 10] [--repeats 3]

Both with rl-baselines3-zoo's MuJoCo settings (``qntrpo.settings.presets.zoo_hyperparameters``: 2 envs ×
1024 steps, VecNormalize, 20 critic epochs of minibatch 128, CG 25 with damping 0.1), the SB3 class with
the library's default step. A third line is the SB3 class with its Fisher products by double
back-propagation, as before the analytic product of :func:`qntrpo.policy.fisher.mlp_fisher`, to measure what
that product saves. Each line trains one warm-up iteration, then ``--iterations`` iterations timed, the
lines alternating, ``--repeats`` times; the time of ``train()`` (policy step and critic epochs) is taken
apart from the whole ``learn``. One torch thread, as the sweep's runs have.

Writes ``bench/results/sb3-class.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from contextlib import contextmanager
from pathlib import Path

import torch

LINES = ("sb3-contrib TRPO", "qntrpo.sb3.QNTRPO", "qntrpo.sb3.QNTRPO, back-propagated Fisher")


@contextmanager
def _fisher_by_back_propagation(on: bool):
    import qntrpo.integrations.sb3 as module

    analytic = module._mlp_layout
    if on:
        module._mlp_layout = lambda policy, names: None  # every policy takes the double back-propagation
    try:
        yield
    finally:
        module._mlp_layout = analytic


def measure(line: str, env_id: str, iterations: int) -> dict[str, float]:
    from sb3_contrib import TRPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from qntrpo.integrations.sb3 import QNTRPO
    from qntrpo.settings.presets import zoo_hyperparameters

    params = zoo_hyperparameters(env_id)
    n_envs = params.pop("n_envs")
    env = VecNormalize(make_vec_env(env_id, n_envs=n_envs, seed=0), gamma=params["gamma"])
    cls = TRPO if line == LINES[0] else QNTRPO
    model = cls("MlpPolicy", env, seed=0, device="cpu", **params)
    spent: list[float] = []
    train = model.train

    def timed_train() -> None:
        started = time.perf_counter()
        train()
        spent.append(time.perf_counter() - started)

    model.train = timed_train  # type: ignore[method-assign]
    batch = n_envs * params["n_steps"]
    with _fisher_by_back_propagation(line == LINES[2]):
        model.learn(batch)  # warm-up
        spent.clear()
        started = time.perf_counter()
        model.learn(batch * iterations, reset_num_timesteps=False)
        wall = time.perf_counter() - started
    env.close()
    return {"per_iteration": wall / iterations, "train_per_iteration": sum(spent) / iterations}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.sb3_class", description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("bench/results"))
    args = parser.parse_args(argv)
    from qntrpo.engine.agent import machine

    torch.set_num_threads(1)
    runs: dict[str, list[dict[str, float]]] = {line: [] for line in LINES}
    for _ in range(args.repeats):
        for line in LINES:
            runs[line].append(measure(line, args.env, args.iterations))
    medians = {
        line: {key: statistics.median(r[key] for r in rs) for key in ("per_iteration", "train_per_iteration")}
        for line, rs in runs.items()
    }
    base = medians[LINES[0]]
    lines = [
        "# The SB3 class against sb3-contrib's TRPO",
        "",
        f"`python -m bench.sb3_class --env {args.env} --iterations {args.iterations} --repeats {args.repeats}` on "
        f"{machine()} (Python {platform.python_version()}, torch {torch.__version__}).",
        "",
        "rl-zoo's MuJoCo settings for every line; seconds per iteration of 2048 steps (the whole `learn`) and of "
        "`train()` (policy step and critic epochs), medians over the repeats; ratios to sb3-contrib's TRPO.",
        "",
        "| line | s / iteration | ratio | train() s / iteration | ratio |",
        "|---|---|---|---|---|",
    ]
    for line in LINES:
        m = medians[line]
        lines.append(
            f"| {line} | {m['per_iteration']:.3f} | {m['per_iteration'] / base['per_iteration']:.2f} | "
            f"{m['train_per_iteration']:.3f} | {m['train_per_iteration'] / base['train_per_iteration']:.2f} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sb3-class.md").write_text("\n".join(lines) + "\n")
    record = {"env": args.env, "iterations": args.iterations, "machine": machine(), "runs": runs, "medians": medians}
    (args.out / "sb3-class.json").write_text(json.dumps(record, indent=2) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
