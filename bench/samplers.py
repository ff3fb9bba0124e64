"""One run's sampling three ways, side by side in one run: local worker processes, Ray actors, EnvPool.

    python -m bench.samplers [--envs Hopper-v5,Walker2d-v5,HalfCheetah-v5,Humanoid-v5] [--segments 4]

Each sampler steps the same 8 envs (batch 15000, as the paper's) with 2 workers: ``ParallelSampler``'s
forked processes and pipes, ``RaySampler``'s 2 actors on a one-node Ray cluster this script starts
(``ray.init(num_cpus=2)``), and ``EnvPoolSampler``'s pool with 2 threads. Segments alternate between
them, so that the machine's drift falls on all; the first segment of each (start-up) is not counted.
The physics-only rate is the local sampler's steps per second of time inside ``mujoco.mj_step``, for two
cores (its workers' physics time halved): the rate the envs would reach with no Python around the physics.
Also the bytes each Ray actor moves per iteration: the pickled behaviour policy and observation
statistics out, the pickled segment back, which is what decides how the Ray sampler scales across machines.

Writes ``bench/results/samplers.{json,md}``; needs the ``ray`` and ``envpool`` extras.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import tempfile
import time
from pathlib import Path

import torch

from qntrpo.rl.agent import machine as cpu_machine
from qntrpo.rl.envpool_sampler import EnvPoolSampler
from qntrpo.rl.envs import inspect_env
from qntrpo.rl.normalizers import RunningMeanStd
from qntrpo.rl.policies import GaussianPolicy
from qntrpo.rl.ray_sampler import RaySampler
from qntrpo.rl.sampler import BehaviourPolicy, ParallelSampler

RESULTS = Path(__file__).parent / "results"
BATCH, ENVS, WORKERS = 15000, 8, 2


def measure(env_id: str, segments: int) -> dict[str, float]:
    info = inspect_env(env_id)
    torch.manual_seed(0)
    policy = BehaviourPolicy.from_module(GaussianPolicy(info.obs_dim, info.act_dim, (64, 64)))
    normalizer = RunningMeanStd(info.obs_dim)
    steps = BATCH // ENVS
    samplers = {
        "local": ParallelSampler(env_id, ENVS, 0, WORKERS, info.action_low, info.action_high, time_physics=True),
        "ray": RaySampler(env_id, ENVS, 0, WORKERS, info.action_low, info.action_high),
        "envpool": EnvPoolSampler(env_id, ENVS, 0, WORKERS, info.action_low, info.action_high),
    }
    seconds = {name: 0.0 for name in samplers}
    physics = 0.0
    segment = None
    for k in range(segments + 1):
        for name, sampler in samplers.items():
            started = time.perf_counter()
            batch = sampler.collect(policy, normalizer, steps)
            if k > 0:  # the first segment of each starts the workers' envs
                seconds[name] += time.perf_counter() - started
                if name == "local":
                    physics += batch.physics_seconds
                    segment = batch
    for sampler in samplers.values():
        sampler.close()
    assert segment is not None
    per_actor_steps = steps * ENVS // WORKERS
    segment_bytes = len(pickle.dumps(segment)) / WORKERS
    out_bytes = len(pickle.dumps((policy, normalizer)))
    counted = segments * steps * ENVS
    rates = {f"{name}_steps_per_s": counted / seconds[name] for name in samplers}
    return {
        **rates,
        "physics_only_steps_per_s": counted / (physics / WORKERS),
        "bytes_out_per_actor": out_bytes,
        "bytes_back_per_actor": segment_bytes,
        "bytes_back_per_step": segment_bytes / per_actor_steps,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.samplers", description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default="Hopper-v5,Walker2d-v5,HalfCheetah-v5,Humanoid-v5")
    parser.add_argument("--segments", type=int, default=4, help="timed segments per sampler and env")
    args = parser.parse_args(argv)
    import ray

    base = tempfile.mkdtemp(prefix="/tmp/qrb")  # short: Ray's unix sockets have a path limit
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=WORKERS, include_dashboard=False, log_to_driver=False, _temp_dir=base)
    results = {env: measure(env, args.segments) for env in args.envs.split(",")}
    ray.shutdown()
    machine = f"{cpu_machine()}, Ray {ray.__version__}"
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "samplers.json").write_text(json.dumps({"machine": machine, "results": results}, indent=2))
    lines = [
        "# Sampling one run: local worker processes, Ray actors, EnvPool",
        "",
        f"`python -m bench.samplers --envs {args.envs} --segments {args.segments}` on {machine}: batch "
        f"{BATCH} over {ENVS} envs, {WORKERS} workers each, {args.segments} timed segments per sampler, "
        "alternating. Physics only: steps per second of time inside `mujoco.mj_step`, for two cores.",
        "",
        "| env | local steps/s | Ray steps/s | EnvPool steps/s | physics only, 2 cores | local / physics "
        "| EnvPool / physics | Ray out per actor (kB) | Ray back per actor (MB) | back per step (B) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for env, r in results.items():
        p = r["physics_only_steps_per_s"]
        lines.append(
            f"| {env} | {r['local_steps_per_s']:.0f} | {r['ray_steps_per_s']:.0f} | {r['envpool_steps_per_s']:.0f} "
            f"| {p:.0f} | {r['local_steps_per_s'] / p:.2f} | {r['envpool_steps_per_s'] / p:.2f} "
            f"| {r['bytes_out_per_actor'] / 1e3:.0f} | {r['bytes_back_per_actor'] / 1e6:.1f} "
            f"| {r['bytes_back_per_step']:.0f} |"
        )
    (RESULTS / "samplers.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
