"""One run's sampling on local worker processes against Ray actors, side by side in one run.

    python -m bench.ray_sampler [--envs Hopper-v5,Humanoid-v5] [--segments 4]

Both samplers step the same 8 envs (batch 15000, as the paper's) with 2 workers: ``ParallelSampler``'s
forked processes and pipes, and ``RaySampler``'s 2 actors on a one-node Ray cluster this script starts
(``ray.init(num_cpus=2)``). Segments alternate between the two, so that the machine's drift falls on
both; the first segment of each (start-up) is not counted. Also the bytes each actor moves per
iteration: the pickled behaviour policy and observation statistics out, the pickled segment back, which
is what decides how the Ray sampler scales across machines.

Writes ``bench/results/ray-sampler.{json,md}``; needs the ``ray`` extra.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import platform
import tempfile
import time
from pathlib import Path

import torch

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
        "local": ParallelSampler(env_id, ENVS, 0, WORKERS, info.action_low, info.action_high),
        "ray": RaySampler(env_id, ENVS, 0, WORKERS, info.action_low, info.action_high),
    }
    seconds = {name: 0.0 for name in samplers}
    segment = None
    for k in range(segments + 1):
        for name, sampler in samplers.items():
            started = time.perf_counter()
            segment = sampler.collect(policy, normalizer, steps)
            if k > 0:  # the first segment of each starts the workers' envs
                seconds[name] += time.perf_counter() - started
    for sampler in samplers.values():
        sampler.close()
    assert segment is not None
    per_actor_steps = steps * ENVS // WORKERS
    segment_bytes = len(pickle.dumps(segment)) / WORKERS
    out_bytes = len(pickle.dumps((policy, normalizer)))
    counted = segments * steps * ENVS
    return {
        "local_steps_per_s": counted / seconds["local"],
        "ray_steps_per_s": counted / seconds["ray"],
        "ray_over_local": seconds["local"] / seconds["ray"],
        "bytes_out_per_actor": out_bytes,
        "bytes_back_per_actor": segment_bytes,
        "bytes_back_per_step": segment_bytes / per_actor_steps,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.ray_sampler", description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default="Hopper-v5,Humanoid-v5")
    parser.add_argument("--segments", type=int, default=4, help="timed segments per sampler and env")
    args = parser.parse_args(argv)
    import ray

    base = tempfile.mkdtemp(prefix="/tmp/qrb")  # short: Ray's unix sockets have a path limit
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=WORKERS, include_dashboard=False, log_to_driver=False, _temp_dir=base)
    results = {env: measure(env, args.segments) for env in args.envs.split(",")}
    ray.shutdown()
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Ray {ray.__version__}"
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "ray-sampler.json").write_text(json.dumps({"machine": machine, "results": results}, indent=2))
    lines = [
        "# Sampling one run: local worker processes against Ray actors",
        "",
        f"`python -m bench.ray_sampler --envs {args.envs} --segments {args.segments}` on {machine}: batch "
        f"{BATCH} over {ENVS} envs, {WORKERS} workers each, {args.segments} timed segments per sampler "
        "alternating between the two.",
        "",
        "| env | local steps/s | Ray steps/s | Ray / local | out per actor (kB) | back per actor (MB) "
        "| back per step (B) |",
        "|---|---|---|---|---|---|---|",
    ]
    for env, r in results.items():
        lines.append(
            f"| {env} | {r['local_steps_per_s']:.0f} | {r['ray_steps_per_s']:.0f} | {r['ray_over_local']:.2f} | "
            f"{r['bytes_out_per_actor'] / 1e3:.0f} | {r['bytes_back_per_actor'] / 1e6:.1f} | "
            f"{r['bytes_back_per_step']:.0f} |"
        )
    (RESULTS / "ray-sampler.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
