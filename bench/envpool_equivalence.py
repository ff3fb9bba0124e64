"""EnvPool's MuJoCo v5 tasks against Gymnasium's, before any speed is measured.

    python -m bench.envpool_equivalence [--episodes 20] [--resets 2000]

Two checks per task (``pip install 'qntrpo[envpool]'``):

1. *Dynamics.* Both environments reset without noise (``reset_noise_scale=0``, so both start in the
   model's initial state) and then take the same random actions (uniform in ±0.3 of the bounds, a fixed
   seed per episode), one episode after another, each until either ends: the largest difference in
   observation and reward over all steps, and whether termination and truncation (at 1000 steps) come at
   the same step.
2. *Reset distribution.* ``resets`` initial observations of each with the default noise: the largest
   difference of their means and of their standard deviations, per coordinate, in units of Gymnasium's
   standard deviation (two samples of the same distribution differ by about ``3/sqrt(resets)``).

Writes ``bench/results/envpool-equivalence.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import gymnasium as gym
import numpy as np

TASKS = ("Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "Humanoid-v5")
RESULTS = Path(__file__).parent / "results"


def dynamics(task: str, episodes: int) -> dict[str, float | int | bool]:
    import envpool

    reference = gym.make(task, reset_noise_scale=0.0)
    pool = envpool.make_gymnasium(task, num_envs=1, reset_noise_scale=0.0, seed=0)
    d_obs = d_reward = 0.0
    steps, same_end, truncations = 0, True, 0
    for episode in range(episodes):
        rng = np.random.default_rng(episode)
        obs_g, _ = reference.reset(seed=episode)
        obs_e, _ = pool.reset()
        d_obs = max(d_obs, float(np.abs(obs_g - obs_e[0]).max()))
        while True:
            action = (rng.uniform(-1, 1, reference.action_space.shape) * 0.3).astype(np.float32)
            obs_g, r_g, term_g, trunc_g, _ = reference.step(action)
            obs_e, r_e, term_e, trunc_e, _ = pool.step(action[None])
            steps += 1
            d_obs = max(d_obs, float(np.abs(obs_g - obs_e[0]).max()))
            d_reward = max(d_reward, abs(float(r_g) - float(r_e[0])))
            if term_g or trunc_g or term_e[0] or trunc_e[0]:
                same_end &= bool(term_g) == bool(term_e[0]) and bool(trunc_g) == bool(trunc_e[0])
                truncations += int(trunc_g)
                break
    reference.close()
    pool.close()
    return {"steps": steps, "max_obs_diff": d_obs, "max_reward_diff": d_reward, "same_end": same_end,
            "truncated_episodes": truncations}  # fmt: skip


def resets(task: str, count: int) -> dict[str, float]:
    import envpool

    reference = gym.make(task)
    first = np.array([reference.reset(seed=i)[0] for i in range(count)])
    pool = envpool.make_gymnasium(task, num_envs=count, seed=1)
    second = np.asarray(pool.reset()[0])
    reference.close()
    pool.close()
    scale = first.std(axis=0)
    moving = scale > 1e-12  # coordinates that the reset noise moves at all
    return {
        "max_mean_diff_in_std": float((np.abs(first.mean(0) - second.mean(0))[moving] / scale[moving]).max()),
        "max_std_ratio_minus_1": float(np.abs(second.std(0)[moving] / scale[moving] - 1).max()),
        "constant_coordinates_equal": bool(np.allclose(first[0, ~moving], second[0, ~moving])),
        "expected_noise": 3 / np.sqrt(count),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.envpool_equivalence", description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--resets", type=int, default=2000)
    args = parser.parse_args(argv)
    try:
        import envpool
    except ImportError:
        parser.error("EnvPool is not installed: pip install 'qntrpo[envpool]'")
    result = {
        "machine": platform.platform(),
        "envpool": envpool.__version__,
        "gymnasium": gym.__version__,
        "episodes": args.episodes,
        "resets": args.resets,
        "tasks": {task: {**dynamics(task, args.episodes), **resets(task, args.resets)} for task in TASKS},
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "envpool-equivalence.json").write_text(json.dumps(result, indent=2) + "\n")
    lines = [
        "# EnvPool against Gymnasium: the MuJoCo v5 tasks",
        "",
        f"`python -m bench.envpool_equivalence --episodes {args.episodes} --resets {args.resets}`; EnvPool "
        f"{result['envpool']}, Gymnasium {result['gymnasium']}, {result['machine']}.",
        "",
        "Dynamics: both reset without noise, then the same random actions until either episode ends. Resets:",
        f"{args.resets} initial observations of each, their means and standard deviations per coordinate.",
        "",
        "| task | steps | max Δobs | max Δreward | same end | truncated | Δmean / std | std ratio − 1 | noise level |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task, r in result["tasks"].items():
        lines.append(
            f"| {task} | {r['steps']} | {r['max_obs_diff']:.2g} | {r['max_reward_diff']:.2g} | "
            f"{'yes' if r['same_end'] else '**no**'} | {r['truncated_episodes']} | "
            f"{r['max_mean_diff_in_std']:.3f} | {r['max_std_ratio_minus_1']:.3f} | {r['expected_noise']:.3f} |"
        )
    (RESULTS / "envpool-equivalence.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
