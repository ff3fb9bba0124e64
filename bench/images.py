"""QNTRPO's cost at the size of an image policy: parameters, peak memory and time per iteration on MinAtar.

    python -m bench.images [--env MinAtar/Breakout-v1] [--iterations 5] [--repeats 2] [--lines L1,L2,...]
                           [--name images]

Five lines (``--lines`` chooses among them), each with its convolutional policy (16 3×3 filters, then two tanh
layers of 64, an encoder each for the actor and the critic) and the library's defaults (2 envs × 1024 steps,
20 critic epochs of minibatch 128, the KL at 0.01): our QNTRPO and TRPO (the engine, sampling in its own
process, the critic fit after the policy step, so that every line has one core), sb3-contrib's TRPO and
``qntrpo.integrations.sb3.QNTRPO`` (the line ``qntrpo.sb3.QNTRPO``) with ``CnnPolicy`` and
:func:`qntrpo.integrations.sb3.image_policy_kwargs`; and our QNTRPO with its Fisher products' J·v traced once
per point (``torch.func.linearize``, so that each product runs the tangent pass alone; the steps are the same
bit for bit) instead of the library's ``torch.func.jvp``, which runs the network afresh beside it: the
speed-up that tracing buys, and the memory it costs. Each measurement is a fresh process that builds the line,
trains one warm-up iteration, then ``--iterations`` iterations timed; the lines alternate, ``--repeats``
times. Memory is the process's resident set: after the warm-up, and its peak over the timed iterations
(``VmHWM``, reset after the warm-up), so the second minus the first is what the iterations add. One torch
thread.

Writes ``bench/results/NAME.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from qntrpo.engine.objective import SurrogateProblem

LINES = ("qntrpo", "trpo", "sb3-contrib TRPO", "qntrpo.sb3.QNTRPO", "qntrpo (J·v traced)")


def _memory_kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"/proc/self/status has no {field}")


def _reset_peak() -> None:
    Path("/proc/self/clear_refs").write_text("5")  # Linux: VmHWM starts again from the current VmRSS


def _traced_fisher(self: SurrogateProblem, theta: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
    """``SurrogateProblem.fisher_autodiff`` with J·v from ``torch.func.linearize``: traced once at θ."""
    from torch.func import linearize, vjp

    dtype = self.fisher_dtype
    point, obs = theta.detach().to(dtype), self.fisher_obs.to(dtype)

    def params_of(t: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return self._dist_params(t, obs)

    outputs, pullback = vjp(params_of, point)[:2]
    params = tuple(p.detach() for p in outputs)
    with warnings.catch_warnings():  # torch.fx's constant folding inside linearize, harmless
        warnings.filterwarnings("ignore", "Attempted to insert a get_attr Node", UserWarning)
        tangent_of = linearize(params_of, point)[1]

    def product(v: torch.Tensor) -> torch.Tensor:
        self.n_fvp += 1
        (out,) = pullback(self.dist.fisher_weight(params, tangent_of(v.to(dtype)), obs.shape[0]))
        return out.to(theta.dtype)

    return product


def measure(line: str, env_id: str, iterations: int) -> dict[str, float]:
    """One line in this process: its parameter counts, seconds per iteration and resident memory."""
    torch.set_num_threads(1)
    if line in ("qntrpo", "trpo", "qntrpo (J·v traced)"):
        from qntrpo.algos import ALGORITHMS
        from qntrpo.engine.objective import SurrogateProblem

        if line == "qntrpo (J·v traced)":
            SurrogateProblem.fisher_autodiff = _traced_fisher
        agent = ALGORITHMS[line.split(" ")[0]](env_id, seed=0, n_workers=1, critic_thread=False)
        actor = sum(p.numel() for p in agent.policy.parameters())
        critic = sum(p.numel() for p in agent.value.parameters())
        agent.train_iteration()  # warm-up
        built = _memory_kib("VmRSS")
        _reset_peak()
        started = time.perf_counter()
        for _ in range(iterations):
            agent.train_iteration()
        seconds = time.perf_counter() - started
        agent.close()
    else:
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import VecNormalize

        from qntrpo.integrations.peer import peer_class, policy_for
        from qntrpo.settings.presets import zoo_hyperparameters

        policy, kwargs, normalized = policy_for(env_id)
        params = zoo_hyperparameters(env_id)
        n_envs = params.pop("n_envs")
        env = VecNormalize(make_vec_env(env_id, n_envs=n_envs, seed=0), norm_obs=normalized, gamma=params["gamma"])
        algo = "sb3-trpo" if line == "sb3-contrib TRPO" else "sb3-qntrpo"
        model = peer_class(algo)(policy, env, seed=0, device="cpu", policy_kwargs=kwargs, **params)
        named = list(model.policy.named_parameters())
        critic = sum(p.numel() for name, p in named if "value" in name or "vf_" in name)
        actor = sum(p.numel() for _, p in named) - critic
        batch = n_envs * params["n_steps"]
        model.learn(batch)  # warm-up
        built = _memory_kib("VmRSS")
        _reset_peak()
        started = time.perf_counter()
        model.learn(batch * iterations, reset_num_timesteps=False)
        seconds = time.perf_counter() - started
        env.close()
    peak = _memory_kib("VmHWM")
    return {
        "actor_parameters": actor,
        "critic_parameters": critic,
        "per_iteration": seconds / iterations,
        "rss_mib": built / 1024,
        "peak_mib": peak / 1024,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.images", description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="MinAtar/Breakout-v1")
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("bench/results"))
    parser.add_argument("--lines", default=",".join(LINES), help="the lines to measure, our TRPO among them")
    parser.add_argument("--name", default="images", help="writes OUT/NAME.{md,json}")
    parser.add_argument("--line", choices=LINES, help=argparse.SUPPRESS)  # one measurement, in a child process
    args = parser.parse_args(argv)
    if args.line is not None:
        print(json.dumps(measure(args.line, args.env, args.iterations)))
        return 0
    from qntrpo.engine.agent import machine

    chosen = [line for line in LINES if line in args.lines.split(",")]
    if "trpo" not in chosen or len(chosen) != len(args.lines.split(",")):
        parser.error(f"--lines: a comma-separated choice of {', '.join(LINES)}, trpo among them")
    runs: dict[str, list[dict[str, float]]] = {line: [] for line in chosen}
    for _ in range(args.repeats):
        for line in chosen:
            cmd = [sys.executable, "-m", "bench.images", "--line", line, "--env", args.env]
            child = subprocess.run([*cmd, "--iterations", str(args.iterations)], capture_output=True, text=True)
            if child.returncode != 0:
                raise SystemExit(f"{line} failed:\n{child.stderr}")
            runs[line].append(json.loads(child.stdout.strip().splitlines()[-1]))
    medians = {line: {key: statistics.median(r[key] for r in rs) for key in rs[0]} for line, rs in runs.items()}
    trpo = medians["trpo"]["per_iteration"]
    command = f"python -m bench.images --env {args.env} --iterations {args.iterations} --repeats {args.repeats}"
    if chosen != list(LINES):
        command += f" --lines '{args.lines}'"
    if args.name != "images":
        command += f" --name {args.name}"
    lines = [
        f"# QNTRPO at the size of an image policy ({args.env})",
        "",
        f"`{command}` on {machine()} (Python {platform.python_version()}, torch {torch.__version__}).",
        "",
        "The library's defaults and the convolutional policy of every line (16 3×3 filters, two tanh layers of "
        "64; an encoder each for the actor and the critic); seconds per iteration of 2048 steps, medians over "
        "the repeats, and their ratio to our TRPO's; the process's resident memory after a warm-up iteration and "
        "its peak over the timed ones.",
        "",
        "| line | actor parameters | critic parameters | s / iteration | ratio to our TRPO | resident MiB | "
        "peak MiB | peak − resident MiB |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for line in chosen:
        m = medians[line]
        lines.append(
            f"| {line} | {m['actor_parameters']:,.0f} | {m['critic_parameters']:,.0f} | {m['per_iteration']:.2f} | "
            f"{m['per_iteration'] / trpo:.2f} | {m['rss_mib']:.0f} | {m['peak_mib']:.0f} | "
            f"{m['peak_mib'] - m['rss_mib']:.0f} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{args.name}.md").write_text("\n".join(lines) + "\n")
    record = {"env": args.env, "iterations": args.iterations, "machine": machine(), "runs": runs, "medians": medians}
    (args.out / f"{args.name}.json").write_text(json.dumps(record, indent=2) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
