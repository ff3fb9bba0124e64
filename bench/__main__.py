"""Benchmark: QNTRPO's cost against TRPO's, sampling against the physics engine, qntrpo against sb3-contrib.

    python -m bench [--name NAME] [--envs Hopper-v5 ...] [--iterations 3] [--skip peer,memory]

Everything is measured side by side in one run and reported as ratios, because a shared machine is noisy:

1. per env, a QNTRPO agent and a TRPO agent (same code, same settings, batch 15000) train alternately,
   iteration by iteration; the wall time per iteration and its split (sampling / advantages / value fit /
   policy step) give the QNTRPO/TRPO ratio. On every batch the QNTRPO agent collects, TRPO's step is
   also timed on the *same* batch, which gives the exact policy-step-only ratio, with the counts of
   Fisher-vector products, surrogate evaluations and CG iterations per step;
2. sampling: env steps per second during training against the physics-only rate of the same
   trajectories (time inside ``mujoco.mj_step``, recorded while sampling by :class:`bench.physics.PhysicsTimer`),
   and with 2 workers against 1;
3. end to end against sb3-contrib's TRPO (rl-zoo hyperparameters) on Hopper-v5, same env steps;
   and (``defaults``) whole processes with the settings a user gets: QNTRPO against TRPO with no flags,
   against sb3-contrib's TRPO with the rl-zoo settings (the same batch of 2 × 1024), and at the paper's
   batch of 15000 (``--preset paper``) against sb3-contrib's at that batch;
4. peak RSS of a Humanoid-v5 QNTRPO run at batch 15000 (main process and workers together).

Writes ``bench/results/NAME.json`` and ``bench/results/NAME.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .phases import phases
from .physics import PhysicsTimer

RESULTS = Path(__file__).resolve().parent / "results"
ENVS = ["Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "Humanoid-v5"]
# The paper's engine at its batch, the setting every part but ``defaults`` has measured since the first release.
SETTINGS = {
    "preset": "paper",
    "batch_size": 15000,
    "n_envs": 8,
    "n_workers": 2,
    "fisher_fraction": 0.1,
    "fisher_precision": "float32",
}
PARTS = ("solvers", "speedups", "envloop", "sampling", "peer", "defaults", "memory")


def machine() -> dict:
    import torch

    from qntrpo.engine.agent import cpu_model, versions

    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "torch_threads": torch.get_num_threads(),
        **versions(),
    }


def solvers(env_id: str, iterations: int) -> dict:
    """Whole iterations of QNTRPO and TRPO alternately, and both policy steps on QNTRPO's batches."""
    from qntrpo import QNTRPO, TRPO
    from qntrpo.algos.trpo import trpo_step

    t = TRPO(env_id, seed=0, **SETTINGS)
    trpo_options = t.config.trpo_options()

    class TimedQNTRPO(QNTRPO):
        """QNTRPO whose policy step also times TRPO's step on the same problem (the same Fisher sub-sample)."""

        def policy_step(self, problem):
            twin = problem.twin()
            started = time.perf_counter()
            trpo = trpo_step(twin, trpo_options)
            time_trpo = time.perf_counter() - started
            started = time.perf_counter()
            step = super().policy_step(problem)
            self.timed = {
                "qntrpo": {
                    "time": time.perf_counter() - started,
                    "fisher_products": problem.n_fvp,
                    "fun_evaluations": problem.n_fun,
                    "cg_iterations": step.cg_iterations,
                    "inner_accepted": step.details.inner_accepted,
                },
                "trpo": {
                    "time": time_trpo,
                    "fisher_products": twin.n_fvp,
                    "fun_evaluations": twin.n_fun,
                    "cg_iterations": trpo.cg_iterations,
                },
            }
            return step

    q = TimedQNTRPO(env_id, seed=0, **SETTINGS)
    rows = {"qntrpo": [], "trpo": []}
    steps = {"qntrpo": [], "trpo": []}
    with PhysicsTimer() as timer:  # on before the samplers fork their workers (at the first iteration)
        for i in range(iterations + 1):  # the first iteration of each warms up (process start, first L-BFGS)
            row_t = t.train_iteration().row("trpo")
            before = timer.seconds()  # TRPO's workers are idle while QNTRPO's sample: the time is theirs
            done = q.train_iteration()
            row_q = {**done.row("qntrpo"), "physics_seconds": timer.seconds() - before, "steps": done.batch.size}
            row_q["time_total"] -= q.timed["trpo"]["time"]  # the TRPO step timed inside it is not QNTRPO's cost
            row_q["time_policy"] = q.timed["qntrpo"]["time"]
            if i == 0:
                continue
            rows["qntrpo"].append(row_q)
            rows["trpo"].append(row_t)
            for algo in steps:
                steps[algo].append(q.timed[algo])
        q.close()
        t.close()

    def mean(rs, key):
        return float(np.mean([r[key] for r in rs]))

    phases = ["time_total", "time_sampling", "time_advantages", "time_value", "time_policy"]
    out = {algo: {k: mean(rows[algo], k) for k in phases} for algo in rows}
    for algo in steps:
        out[algo]["step"] = {k: mean(steps[algo], k) for k in steps[algo][0]}
    out["iteration_ratio"] = out["qntrpo"]["time_total"] / out["trpo"]["time_total"]
    out["policy_step_ratio"] = out["qntrpo"]["step"]["time"] / out["trpo"]["step"]["time"]
    workers = SETTINGS["n_workers"]
    sampling = mean(rows["qntrpo"], "time_sampling")
    physics = mean(rows["qntrpo"], "physics_seconds")
    batch_steps = mean(rows["qntrpo"], "steps")
    out["sampling"] = {
        "steps_per_s": batch_steps / sampling,
        "physics_only_steps_per_s_per_core": batch_steps / physics,
        "efficiency_per_core": (batch_steps / sampling) / (workers * batch_steps / physics),
    }
    return out


SPEEDUP_VARIANTS = [  # (name, analytic Fisher, Fisher dtype, Fisher fraction), each one speed-up further
    ("autograd (torch.func jvp + vjp), float64, full batch", False, "float64", 1.0),
    ("analytic Gauss-Newton, float64, full batch", True, "float64", 1.0),
    ("analytic, float32, full batch", True, "float32", 1.0),
    ("analytic, float32, 1/5 of the batch", True, "float32", 0.2),
    ("analytic, float32, 1/10 of the batch", True, "float32", 0.1),
]


def speedups(env_id: str, repeats: int) -> dict:
    """Before and after each speed-up of the Fisher-vector product: the QNTRPO and TRPO policy steps on one
    and the same batch, timed under each variant (the median of ``repeats`` solves)."""
    import torch

    from qntrpo import QNTRPO, TRPOConfig
    from qntrpo.algos.qntrpo import qntrpo_step
    from qntrpo.algos.trpo import trpo_step
    from qntrpo.engine.objective import SurrogateProblem
    from qntrpo.settings.presets import resolve

    out: dict = {}

    def time_variants(agent: QNTRPO, problem: SurrogateProblem) -> None:
        engine = {"cg_damping": agent.config.cg_damping, "cg_iterations": agent.config.cg_iterations}
        trpo_options = TRPOConfig.from_dict(resolve("paper", "trpo", env_id, engine)).trpo_options()
        for name, analytic, dtype, fraction in SPEEDUP_VARIANTS:
            times = {"qntrpo": [], "trpo": []}
            for _ in range(repeats):
                for algo in times:
                    p = SurrogateProblem(
                        agent.policy,
                        problem.obs,
                        problem.actions,
                        problem.advantages,
                        fraction,
                        torch.Generator().manual_seed(0),
                        analytic=analytic,
                        fisher_dtype=getattr(torch, dtype),
                    )
                    started = time.perf_counter()
                    if algo == "qntrpo":
                        qntrpo_step(p, agent.config.qntrm_options())
                    else:
                        trpo_step(p, trpo_options)
                    times[algo].append(time.perf_counter() - started)
            out[name] = {algo: float(np.median(t)) for algo, t in times.items()}

    class Probe(QNTRPO):
        """Times every variant on its second batch, from the policy that has moved once and a fitted V."""

        def policy_step(self, problem):
            if self.iteration == 1:
                time_variants(self, problem)
            return super().policy_step(problem)

    agent = Probe(env_id, seed=0, **SETTINGS)
    for _ in range(2):
        agent.train_iteration()
    agent.close()
    return out


def env_loop(env_id: str, steps: int) -> dict:
    """Env steps per second of gymnasium's SyncVectorEnv (SAME_STEP autoreset) and of qntrpo's plain
    same-step loop (EnvGroup, env checker off), 8 envs, the same random actions, one process."""
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    from qntrpo.policy.envs import inspect_env
    from qntrpo.policy.normalizers import RunningMeanStd
    from qntrpo.sampling.gymnasium_sampler import EnvGroup

    info = inspect_env(env_id)
    actions = np.random.default_rng(0).uniform(info.action_low, info.action_high, (steps, 8, info.act_dim))
    vector = SyncVectorEnv([lambda: gym.make(env_id) for _ in range(8)], autoreset_mode=AutoresetMode.SAME_STEP)
    vector.reset(seed=list(range(8)))
    started = time.perf_counter()
    for t in range(steps):
        vector.step(actions[t])
    vector_rate = 8 * steps / (time.perf_counter() - started)
    vector.close()

    class Replay:  # the same actions, through EnvGroup's policy interface
        t = 0

        def act(self, obs, rngs):
            self.t += 1
            return actions[self.t - 1]

    group = EnvGroup(env_id, list(range(8)), 8, 0, info.action_low, info.action_high)
    started = time.perf_counter()
    group.collect(Replay(), RunningMeanStd(info.obs_dim), steps)
    loop_rate = 8 * steps / (time.perf_counter() - started)
    group.close()
    return {
        "sync_vector_env_steps_per_s": vector_rate,
        "plain_loop_steps_per_s": loop_rate,
        "speedup": loop_rate / vector_rate,
    }


def sampling_scaling(env_id: str, steps_per_env: int) -> dict:
    """Env steps per second of 1 worker (in process) and of 2 worker processes, same policy and seeds."""
    from qntrpo.policy.behaviour import BehaviourPolicy
    from qntrpo.policy.envs import inspect_env
    from qntrpo.policy.normalizers import RunningMeanStd
    from qntrpo.policy.policies import GaussianPolicy
    from qntrpo.sampling.gymnasium_sampler import ParallelSampler, Sampler

    info = inspect_env(env_id)
    policy = BehaviourPolicy.from_module(GaussianPolicy(info.obs_dim, info.act_dim))
    normalizer = RunningMeanStd(info.obs_dim)
    out = {}
    for workers in (1, 2):
        with PhysicsTimer() as timer:  # on before the workers fork: they inherit it
            sampler = (
                Sampler(env_id, 8, 0, info.action_low, info.action_high)
                if workers == 1
                else ParallelSampler(env_id, 8, 0, workers, info.action_low, info.action_high)
            )
            sampler.collect(policy, normalizer, 50)  # warm-up
            before = timer.seconds()
            started = time.perf_counter()
            batch = sampler.collect(policy, normalizer, steps_per_env)
            elapsed = time.perf_counter() - started
            physics = timer.seconds() - before  # summed over the workers
            sampler.close()
        out[f"{workers}_worker"] = {
            "steps_per_s": batch.size / elapsed,
            "physics_only_steps_per_s_per_core": batch.size / physics,
        }
    one = out["1_worker"]
    out["efficiency_1_worker"] = one["steps_per_s"] / one["physics_only_steps_per_s_per_core"]
    out["scaling_2_vs_1"] = out["2_worker"]["steps_per_s"] / one["steps_per_s"]
    return out


def peer(steps: int) -> dict:
    """Wall time of sb3-contrib TRPO and of qntrpo QNTRPO for the same env steps on Hopper-v5."""
    with tempfile.TemporaryDirectory() as tmp:
        commands = {
            "sb3_trpo": [
                sys.executable,
                "-m",
                "qntrpo.integrations.peer",
                "--env",
                "Hopper-v5",
                "--total-steps",
                str(steps),
                "--out",
                f"{tmp}/sb3",
                "--eval-every",
                "1000000",
            ],
            "qntrpo": [
                sys.executable,
                "-m",
                "qntrpo.cli",
                "train",
                "--env",
                "Hopper-v5",
                "--algo",
                "qntrpo",
                "--total-steps",
                str(steps),
                "--out",
                f"{tmp}/q",
                "--no-progress",
                *[x for k, v in SETTINGS.items() for x in ("--" + k.replace("_", "-"), str(v))],
            ],
        }
        out = {"env_steps": steps, "commands": {k: " ".join(v[1:]) for k, v in commands.items()}}
        for name, command in commands.items():
            started = time.perf_counter()
            subprocess.run(command, check=True, capture_output=True, cwd=tmp)
            out[f"{name}_seconds"] = time.perf_counter() - started
    out["speedup"] = out["sb3_trpo_seconds"] / out["qntrpo_seconds"]
    return out


def defaults(env: str, steps: int, zoo_steps: int) -> dict:
    """Whole-process wall time with the settings a user gets: ``qntrpo train`` with no flags for QNTRPO and
    TRPO (the zoo engine, batch 2 × 1024) against sb3-contrib's TRPO with the rl-zoo settings, for
    ``zoo_steps``; and at the paper's batch (``--preset paper``, 15000) against sb3-contrib's at that batch
    (2 envs × 7500 steps), for ``steps``."""

    def qntrpo_train(algo: str, total: int, *flags: str) -> list[str]:
        return [
            sys.executable,
            "-m",
            "qntrpo.cli",
            "train",
            "--env",
            env,
            "--algo",
            algo,
            "--total-steps",
            str(total),
            "--out",
            algo,
            "--no-progress",
            *flags,
        ]

    def sb3_train(total: int, *flags: str) -> list[str]:
        return [
            sys.executable,
            "-m",
            "qntrpo.integrations.peer",
            "--env",
            env,
            "--total-steps",
            str(total),
            "--out",
            "sb3",
            "--eval-every",
            "1000000",
            *flags,
        ]

    paper = ("--preset", "paper", "--fisher-fraction", "0.2")
    commands = {
        "qntrpo": qntrpo_train("qntrpo", zoo_steps),
        "trpo": qntrpo_train("trpo", zoo_steps),
        "sb3_trpo_zoo": sb3_train(zoo_steps),
        "qntrpo_paper": qntrpo_train("qntrpo", steps, *paper),
        "sb3_trpo_same_batch": sb3_train(steps, "--n-steps", "7500"),
    }
    out: dict = {
        "env_steps": steps,
        "zoo_env_steps": zoo_steps,
        "commands": {k: " ".join(v[2:]) for k, v in commands.items()},
    }
    for name, command in commands.items():
        with tempfile.TemporaryDirectory() as tmp:
            started = time.perf_counter()
            subprocess.run(command, check=True, capture_output=True, cwd=tmp)
            out[f"{name}_seconds"] = time.perf_counter() - started
            if name in ("qntrpo", "trpo"):  # where the iterations' time went, as the run logged it
                out[f"{name}_phases"] = phases([Path(tmp) / name])
    out["qntrpo_over_trpo"] = out["qntrpo_seconds"] / out["trpo_seconds"]
    out["sb3_over_qntrpo"] = out["sb3_trpo_zoo_seconds"] / out["qntrpo_seconds"]
    out["sb3_over_trpo"] = out["sb3_trpo_zoo_seconds"] / out["trpo_seconds"]
    out["sb3_over_qntrpo_same_batch"] = out["sb3_trpo_same_batch_seconds"] / out["qntrpo_paper_seconds"]
    return out


def memory(steps: int) -> dict:
    """Peak resident memory of a Humanoid-v5 QNTRPO run (sum over the process and its workers)."""
    import psutil

    with tempfile.TemporaryDirectory() as tmp:
        command = [
            sys.executable,
            "-m",
            "qntrpo.cli",
            "train",
            "--env",
            "Humanoid-v5",
            "--algo",
            "qntrpo",
            "--total-steps",
            str(steps),
            "--out",
            f"{tmp}/h",
            "--no-progress",
            *[x for k, v in SETTINGS.items() for x in ("--" + k.replace("_", "-"), str(v))],
        ]
        proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp)
        root = psutil.Process(proc.pid)
        peak_total = peak_main = 0
        while proc.poll() is None:
            try:
                main = root.memory_info().rss
                total = main + sum(c.memory_info().rss for c in root.children(recursive=True))
            except psutil.NoSuchProcess:
                break
            peak_main, peak_total = max(peak_main, main), max(peak_total, total)
            time.sleep(0.1)
        if proc.wait() != 0:
            raise RuntimeError("the Humanoid-v5 memory run failed")
    return {
        "env_steps": steps,
        "peak_rss_main_mb": peak_main / 2**20,
        "peak_rss_total_mb": peak_total / 2**20,
        "command": " ".join(command[1:]),
    }


PAPER_TABLE2 = {
    "Humanoid-v5": (9.68, 91.99),
    "HalfCheetah-v5": (3.19, 54.66),
    "Hopper-v5": (3.79, 30.02),
    "Walker2d-v5": (4.29, 37.98),
}


def markdown(results: dict) -> str:
    m = results["machine"]
    lines = [
        f"# Benchmark `{results['name']}`",
        "",
        f"Command: `{results['command']}`  ",
        f"Machine: {m['cpu']}, {m['cores']} cores; Python {m['python']}, "
        f"torch {m['torch']}, gymnasium {m['gymnasium']}, mujoco {m['mujoco']}, qntrpo {m['qntrpo']}  ",
        f"Settings: {', '.join(f'{k}={v}' for k, v in SETTINGS.items())}; {results['iterations']} timed "
        f"iterations per algorithm after one warm-up.",
        "",
    ]
    if "solvers" in results:
        lines += [
            "## 1. QNTRPO vs TRPO, same code and batch 15000",
            "",
            "| env | s/iter QNTRPO | s/iter TRPO | ratio (target ≤ 1.25) | policy step QNTRPO | policy step TRPO | "
            "step ratio | FVPs/step Q / T | f evals/step Q / T | CG its/step Q / T | paper's ratio (Table 2) |",
            "|" + "---|" * 11,
        ]
        for env, r in results["solvers"].items():
            q, t = r["qntrpo"], r["trpo"]
            paper = PAPER_TABLE2.get(env)
            lines.append(
                f"| {env} | {q['time_total']:.2f} | {t['time_total']:.2f} | **{r['iteration_ratio']:.2f}** | "
                f"{q['step']['time']:.3f} | {t['step']['time']:.3f} | {r['policy_step_ratio']:.1f} | "
                f"{q['step']['fisher_products']:.0f} / {t['step']['fisher_products']:.0f} | "
                f"{q['step']['fun_evaluations']:.0f} / {t['step']['fun_evaluations']:.0f} | "
                f"{q['step']['cg_iterations']:.0f} / {t['step']['cg_iterations']:.0f} | "
                f"{paper[1] / paper[0]:.1f} ({paper[1]:.1f} s / {paper[0]:.2f} s) |"
                if paper
                else "—"
            )
        lines += [
            "",
            "Time split per iteration (s): sampling / advantages / value fit / policy step",
            "",
            "| env | QNTRPO | TRPO |",
            "|---|---|---|",
        ]
        for env, r in results["solvers"].items():

            def split(x):
                return " / ".join(
                    f"{x[k]:.2f}" for k in ("time_sampling", "time_advantages", "time_value", "time_policy")
                )

            lines.append(f"| {env} | {split(r['qntrpo'])} | {split(r['trpo'])} |")
        lines += [
            "",
            "Sampling during training (2 workers): env steps/s and per-core efficiency against the "
            "time inside mujoco.mj_step of the same trajectories (target ≥ 0.70)",
            "",
            "| env | steps/s | physics-only steps/s per core | efficiency per core |",
            "|---|---|---|---|",
        ]
        for env, r in results["solvers"].items():
            s = r["sampling"]
            lines.append(
                f"| {env} | {s['steps_per_s']:.0f} | {s['physics_only_steps_per_s_per_core']:.0f} | "
                f"{s['efficiency_per_core']:.2f} |"
            )
    if "speedups" in results:
        for env, variants in results["speedups"].items():
            base = next(iter(variants.values()))
            lines += [
                "",
                f"## Speed-ups of the policy step, before and after, on one {env} batch of 15000",
                "",
                "| Fisher-vector product | QNTRPO step (s) | speed-up | TRPO step (s) | speed-up |",
                "|---|---|---|---|---|",
            ]
            for name, t in variants.items():
                lines.append(
                    f"| {name} | {t['qntrpo']:.3f} | {base['qntrpo'] / t['qntrpo']:.1f}x | {t['trpo']:.3f} | "
                    f"{base['trpo'] / t['trpo']:.1f}x |"
                )
    if "envloop" in results:
        lines += [
            "",
            "## Stepping envs: SyncVectorEnv (SAME_STEP) vs qntrpo's plain same-step loop, 8 envs, one process",
            "",
            "| env | SyncVectorEnv steps/s | plain loop steps/s | speed-up |",
            "|---|---|---|---|",
        ]
        for env, r in results["envloop"].items():
            lines.append(
                f"| {env} | {r['sync_vector_env_steps_per_s']:.0f} | {r['plain_loop_steps_per_s']:.0f} | "
                f"{r['speedup']:.2f}x |"
            )
    if "sampling" in results:
        lines += [
            "",
            "## 2. Sampling: 1 worker vs 2 workers (8 envs, same policy and seeds)",
            "",
            "| env | 1 worker steps/s | physics-only per core | efficiency (target ≥ 0.70) | 2 workers steps/s | "
            "scaling (target ≥ 1.6) |",
            "|---|---|---|---|---|---|",
        ]
        for env, r in results["sampling"].items():
            one, two = r["1_worker"], r["2_worker"]
            lines.append(
                f"| {env} | {one['steps_per_s']:.0f} | {one['physics_only_steps_per_s_per_core']:.0f} | "
                f"{r['efficiency_1_worker']:.2f} | {two['steps_per_s']:.0f} | {r['scaling_2_vs_1']:.2f} |"
            )
    if "peer" in results:
        p = results["peer"]
        lines += [
            "",
            "## 3. End to end against sb3-contrib TRPO (rl-zoo hyperparameters), Hopper-v5",
            "",
            f"{p['env_steps']} env steps: sb3-contrib TRPO {p['sb3_trpo_seconds']:.1f} s, qntrpo QNTRPO "
            f"{p['qntrpo_seconds']:.1f} s: **{p['speedup']:.1f}x** faster (target ≥ 4x).",
            f"Commands: `{p['commands']['sb3_trpo']}` and `{p['commands']['qntrpo']}`.",
        ]
    if "defaults" in results:
        first_env, first = next(iter(results["defaults"].items()))
        lines += [
            "",
            "## 3b. With the defaults a user gets (whole processes)",
            "",
            f"No flags, {first['zoo_env_steps']} env steps (batch 2 × 1024), against sb3-contrib's TRPO with the "
            f"rl-zoo settings (the same batch); and `--preset paper` (batch 15000), {first['env_steps']} env "
            "steps, against sb3-contrib's TRPO at that batch. Seconds, and the ratios (target: QNTRPO/TRPO ≤ "
            "1.10; sb3-contrib over ours ≥ 6x with its rl-zoo settings, ≥ 4x at the same batch).",
            "",
            "| env | QNTRPO | TRPO | sb3-contrib (zoo) | QNTRPO/TRPO | sb3/QNTRPO | sb3/TRPO "
            "| QNTRPO paper | sb3-contrib at 15000 | sb3/QNTRPO at 15000 |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for env, d in results["defaults"].items():
            lines.append(
                f"| {env} | {d['qntrpo_seconds']:.1f} | {d['trpo_seconds']:.1f} | {d['sb3_trpo_zoo_seconds']:.1f} "
                f"| **{d['qntrpo_over_trpo']:.2f}** | **{d['sb3_over_qntrpo']:.1f}x** | {d['sb3_over_trpo']:.1f}x "
                f"| {d['qntrpo_paper_seconds']:.1f} | {d['sb3_trpo_same_batch_seconds']:.1f} "
                f"| **{d['sb3_over_qntrpo_same_batch']:.1f}x** |"
            )
        lines.append("")
        lines.append(f"Commands ({first_env}): " + "; ".join(f"`{c}`" for c in first["commands"].values()) + ".")
        if "qntrpo_phases" in first:
            lines += [
                "",
                "Where the no-flag runs' iterations went (seconds per 1M env steps, from their progress.csv; "
                "`learner` is the wall time after the advantages: the value fit and the policy step, side by "
                "side with the critic thread, so about the longer of the two):",
                "",
                "| env | algorithm | total | sampling | advantages | value fit | policy step | learner "
                "| Fisher products per step |",
                "|---|---|---|---|---|---|---|---|---|",
            ]
            for env, d in results["defaults"].items():
                for algo in ("qntrpo", "trpo"):
                    r = d[f"{algo}_phases"]
                    lines.append(
                        f"| {env} | {algo} | {r['total']:.0f} | {r['sampling']:.0f} | {r['advantages']:.0f} | "
                        f"{r['value']:.0f} | {r['policy']:.0f} | {r['learner']:.0f} | "
                        f"{r.get('fisher_products_per_step', float('nan')):.1f} |"
                    )
    if "memory" in results:
        mm = results["memory"]
        lines += [
            "",
            "## 4. Memory, Humanoid-v5 QNTRPO at batch 15000",
            "",
            f"Peak RSS over {mm['env_steps']} env steps: **{mm['peak_rss_total_mb']:.0f} MB** for the main process "
            f"and its workers together ({mm['peak_rss_main_mb']:.0f} MB main process; target ≤ 1536 MB).",
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--name", default="local", help="results name (bench/results/NAME.json, .md)")
    parser.add_argument("--envs", nargs="+", default=ENVS)
    parser.add_argument("--iterations", type=int, default=3, help="timed iterations per algorithm and env")
    parser.add_argument("--skip", default="", help=f"comma-separated parts to skip: {', '.join(PARTS)}")
    parser.add_argument("--peer-steps", type=int, default=150000, help="env steps of the sb3-contrib comparison")
    parser.add_argument("--memory-steps", type=int, default=45000)
    parser.add_argument("--defaults-steps", type=int, default=60000, help="env steps of the runs with defaults")
    parser.add_argument("--zoo-steps", type=int, default=40960, help="env steps of the zoo-settings comparison")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from qntrpo.io import atomic_write_json, atomic_write_text

    skip = {s for s in args.skip.split(",") if s}
    RESULTS.mkdir(parents=True, exist_ok=True)

    def save() -> None:  # after every part, so that a failure later loses nothing measured
        atomic_write_json(RESULTS / f"{args.name}.json", results)
        atomic_write_text(RESULTS / f"{args.name}.md", markdown(results))

    results = {
        "name": args.name,
        "command": "python -m bench " + " ".join(argv if argv is not None else sys.argv[1:]),
        "machine": machine(),
        "settings": SETTINGS,
        "iterations": args.iterations,
    }
    if "solvers" not in skip:
        results["solvers"] = {}
        for env in args.envs:
            print(f"solvers: {env}", flush=True)
            results["solvers"][env] = solvers(env, args.iterations)
            save()
    if "speedups" not in skip:
        print("speedups: Hopper-v5", flush=True)
        results["speedups"] = {"Hopper-v5": speedups("Hopper-v5", 3)}
        save()
    if "envloop" not in skip:
        results["envloop"] = {}
        for env in args.envs:
            print(f"envloop: {env}", flush=True)
            results["envloop"][env] = env_loop(env, 3000)
        save()
    if "sampling" not in skip:
        results["sampling"] = {}
        for env in args.envs:
            print(f"sampling: {env}", flush=True)
            results["sampling"][env] = sampling_scaling(env, 1875)
            save()
    if "peer" not in skip:
        print("peer: Hopper-v5", flush=True)
        results["peer"] = peer(args.peer_steps)
        save()
    if "defaults" not in skip:
        results["defaults"] = {}
        for env in args.envs:
            print(f"defaults: {env}", flush=True)
            results["defaults"][env] = defaults(env, args.defaults_steps, args.zoo_steps)
            save()
    if "memory" not in skip:
        print("memory: Humanoid-v5", flush=True)
        results["memory"] = memory(args.memory_steps)
    save()
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
