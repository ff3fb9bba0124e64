"""One run's sampling four ways, side by side in one run: local worker processes, Ray actors, EnvPool, and
an EnvPool in each local worker process.

    python -m bench.samplers [--envs Hopper-v5,Walker2d-v5,HalfCheetah-v5,Humanoid-v5] [--segments 4]
                             [--n-envs 8] [--batch 15000] [--name samplers]

Each sampler steps the same envs (by default 8 envs, batch 15000, as the paper's; ``--n-envs 2 --batch
2048`` is the defaults') with 2 workers: ``ParallelSampler``'s forked processes and pipes, ``RaySampler``'s
2 actors on a one-node Ray cluster this script starts (``ray.init(num_cpus=2)``), ``EnvPoolSampler``'s pool
with 2 threads, and ``ParallelSampler``'s processes each stepping its half of the envs in an EnvPool of one
thread (the policy and the bookkeeping on both cores, no environment Python; the transitions are the single
pool's). Segments alternate between them, so that the machine's drift falls on all; the first segment of
each (start-up) is not counted.
The physics-only rate is the local sampler's steps per second of time inside ``mujoco.mj_step``, for two
cores (its workers' physics time halved; :class:`bench.physics.PhysicsTimer`): the rate the envs would reach
with no Python around the physics.
Also the bytes each Ray actor moves per iteration: the pickled behaviour policy and observation
statistics out, the pickled segment back, which is what decides how the Ray sampler scales across machines.

Writes ``bench/results/samplers.{json,md}``; needs the ``ray`` and ``envpool`` extras.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import pickle
import tempfile
import time
from pathlib import Path

import torch

from qntrpo.engine.agent import machine as cpu_machine
from qntrpo.policy.behaviour import BehaviourPolicy
from qntrpo.policy.envs import inspect_env
from qntrpo.policy.normalizers import RunningMeanStd
from qntrpo.policy.policies import GaussianPolicy
from qntrpo.sampling.envpool_sampler import EnvPoolSampler
from qntrpo.sampling.gymnasium_sampler import ParallelSampler
from qntrpo.sampling.ray_sampler import RaySampler

from .physics import PhysicsTimer

RESULTS = Path(__file__).parent / "results"
WORKERS = 2


def measure(env_id: str, segments: int, n_envs: int, batch_size: int) -> dict[str, float]:
    info = inspect_env(env_id)
    torch.manual_seed(0)
    policy = BehaviourPolicy.from_module(GaussianPolicy(info.obs_dim, info.act_dim, (64, 64)))
    normalizer = RunningMeanStd(info.obs_dim)
    steps = batch_size // n_envs
    low, high = info.action_low, info.action_high
    pool_slice = functools.partial(EnvPoolSampler, env_id, n_envs, 0, 1, low, high)
    timer = PhysicsTimer()
    with timer:  # only the local workers step Gymnasium's MuJoCo envs forked from this process
        local = ParallelSampler(env_id, n_envs, 0, WORKERS, low, high)
    samplers = {  # the forked workers first, before this process holds an EnvPool's threads
        "local": local,
        "envpool_workers": ParallelSampler(env_id, n_envs, 0, WORKERS, low, high, group=pool_slice),
        "ray": RaySampler(env_id, n_envs, 0, WORKERS, low, high),
        "envpool": EnvPoolSampler(env_id, n_envs, 0, WORKERS, low, high),
    }
    seconds = {name: 0.0 for name in samplers}
    physics = 0.0
    segment = None
    for k in range(segments + 1):
        for name, sampler in samplers.items():
            before = timer.seconds()
            started = time.perf_counter()
            batch = sampler.collect(policy, normalizer, steps)
            if k > 0:  # the first segment of each starts the workers' envs
                seconds[name] += time.perf_counter() - started
                if name == "local":
                    physics += timer.seconds() - before
                    segment = batch
    for sampler in samplers.values():
        sampler.close()
    assert segment is not None
    per_actor_steps = steps * n_envs // WORKERS
    segment_bytes = len(pickle.dumps(segment)) / WORKERS
    out_bytes = len(pickle.dumps((policy, normalizer)))
    counted = segments * steps * n_envs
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
    parser.add_argument("--n-envs", type=int, default=8, help="envs of the run (2 with the defaults)")
    parser.add_argument("--batch", type=int, default=15000, help="steps per segment (2048 with the defaults)")
    parser.add_argument("--name", default="samplers", help="writes bench/results/NAME.{json,md}")
    args = parser.parse_args(argv)
    import ray

    base = tempfile.mkdtemp(prefix="/tmp/qrb")  # short: Ray's unix sockets have a path limit
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=WORKERS, include_dashboard=False, log_to_driver=False, _temp_dir=base)
    results = {env: measure(env, args.segments, args.n_envs, args.batch) for env in args.envs.split(",")}
    ray.shutdown()
    machine = f"{cpu_machine()}, Ray {ray.__version__}"
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps({"machine": machine, "results": results}, indent=2))
    command = f"python -m bench.samplers --envs {args.envs} --segments {args.segments}"
    if (args.n_envs, args.batch) != (8, 15000):
        command += f" --n-envs {args.n_envs} --batch {args.batch}"
    if args.name != "samplers":
        command += f" --name {args.name}"
    lines = [
        "# Sampling one run: local worker processes, Ray actors, EnvPool, EnvPool in each worker",
        "",
        f"`{command}` on {machine}: batch {args.batch} over {args.n_envs} envs, {WORKERS} workers each, "
        f"{args.segments} timed segments per sampler, alternating. Physics only: steps per second of time inside "
        "`mujoco.mj_step`, for two cores. EnvPool in each worker: the local workers, each with an EnvPool of "
        "one thread for its envs.",
        "",
        "| env | local steps/s | Ray steps/s | EnvPool steps/s | EnvPool in each worker steps/s | physics only, "
        "2 cores | local / physics | EnvPool / physics | EnvPool in each worker / physics | Ray out per actor "
        "(kB) | Ray back per actor (MB) | back per step (B) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for env, r in results.items():
        p = r["physics_only_steps_per_s"]
        lines.append(
            f"| {env} | {r['local_steps_per_s']:.0f} | {r['ray_steps_per_s']:.0f} | {r['envpool_steps_per_s']:.0f} "
            f"| {r['envpool_workers_steps_per_s']:.0f} | {p:.0f} | {r['local_steps_per_s'] / p:.2f} "
            f"| {r['envpool_steps_per_s'] / p:.2f} | {r['envpool_workers_steps_per_s'] / p:.2f} "
            f"| {r['bytes_out_per_actor'] / 1e3:.0f} | {r['bytes_back_per_actor'] / 1e6:.1f} "
            f"| {r['bytes_back_per_step']:.0f} |"
        )
    (RESULTS / f"{args.name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
