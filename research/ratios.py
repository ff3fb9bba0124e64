"""What one policy step does to the importance ratios r = π_θ/π_old of its batch, for TRPO and QNTRPO variants.

    python research/ratios.py --env Walker2d-v5 --iterations 60 --batches 3 --out docs/results/ratios

A QNTRPO agent with experiments/1m.yaml's settings trains for ``--iterations``; then, on each of ``--batches``
further batches, every variant below takes its step from the same θ_old on the same batch (and the same
Fisher sub-sample), and the agent goes on with its own step. Per variant, averaged over the batches:

* surrogate gain L(θ) − L(θ_old) of the plain surrogate L = mean(r·Â);
* the share of that gain carried by the 10 samples that gain most, Σ_top10 (r_i − 1)Â_i / Σ_i (r_i − 1)Â_i;
* mean, 99th percentile and largest KL(π_old ‖ π_θ) over the batch's states, and the largest ratio;
* the change of the policy's mean entropy;
* for QNTRPO, how many of QNTRM's inner steps were quasi-Newton, dogleg and scaled-gradient steps, along how
  many the surrogate curved up (sᵀy > 0, the only pairs an undamped BFGS can take) and how many pairs B took.

A solver that improves L by moving the policy a lot at a few samples, while the mean KL stays inside the
trust region, shows a large gain with a large top-10 share and a large maximum ratio.
Writes ``OUT/ratios.md`` and ``OUT/ratios.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from qntrpo.algos.qntrpo import QNTRPO, QNTRPOConfig, qntrpo_step
from qntrpo.algos.trpo import TRPOConfig, trpo_step
from qntrpo.engine.objective import SurrogateProblem
from qntrpo.engine.steps import PolicyStep
from qntrpo.io import atomic_write_json, atomic_write_text
from qntrpo.settings.config import CommonConfig
from qntrpo.settings.presets import resolve

SETTINGS = {"batch_size": 5000, "fisher_fraction": 0.2, "fisher_precision": "float32", "final_kl_limit": 0.05}
Variant = tuple[str, dict[str, Any]]  # (solver, settings that differ from the agent's)


def variants(check: float, radius: float) -> dict[str, Variant]:
    """The steps compared, for an agent whose final KL check is at ``check`` and whose inner radius is
    ``radius`` (TRPO's δ at the same KL; QNTRPO's δ̄ larger, to show whether the check binds)."""
    c = f"{check:g}"
    table: dict[str, Variant] = {"TRPO (δ = 0.01)": ("trpo", {"max_kl": 0.01})} if check != 0.01 else {}
    table |= {
        f"TRPO (δ = {c}, the KL of QNTRPO's checked steps)": ("trpo", {"max_kl": check}),
        f"TRPO (δ = {1.5 * check:g}, the matched-KL control)": ("trpo", {"max_kl": 1.5 * check}),
        "QNTRPO, paper (no final check)": ("qntrpo", {"final_kl_limit": None}),
        f"QNTRPO, final KL check {c}": ("qntrpo", {}),
        f"QNTRPO, final KL check {c}, δ̄ = {2 * radius:g}": ("qntrpo", {"max_radius": 2 * radius}),
        f"QNTRPO, final KL check {c}, δ̄ = {4 * radius:g}": ("qntrpo", {"max_radius": 4 * radius}),
    }
    if check != 0.01:
        table["QNTRPO, final KL check 0.01"] = ("qntrpo", {"final_kl_limit": 0.01})
    # The rows of retired options (B₀ = the Fisher, the entropy bonus, the cosine curvature test) are those of
    # this script at qntrpo 2d34c5c, which still has them (qntrpo.settings.retired.RETIRED).
    table |= {
        f"QNTRPO, final KL check {c}, Powell-damped BFGS": ("qntrpo", {"curvature_test": "powell"}),
        f"QNTRPO, final KL check {c}, Powell-damped BFGS, scaled B₀": (
            "qntrpo",
            {"curvature_test": "powell", "scale_initial_hessian": True},
        ),
        f"QNTRPO, final KL check {c}, inner KL guard {c}": ("qntrpo", {"inner_kl_limit": check}),
        f"QNTRPO, final KL check {c}, inner KL guard {c}, guard stop": (
            "qntrpo",
            {"inner_kl_limit": check, "guard_stop": True},
        ),
        f"QNTRPO, final KL check {c}, ratio guard c = 4": ("qntrpo", {"ratio_limit": 4.0}),
        f"QNTRPO, final KL check {c}, ratio guard c = 2": ("qntrpo", {"ratio_limit": 2.0}),
        f"QNTRPO, final KL check {c}, ratio guard c = 2, inner KL guard {c}": (
            "qntrpo",
            {"ratio_limit": 2.0, "inner_kl_limit": check},
        ),
    }
    # The ratio-guard configuration (experiments/ratio-guard-1m.yaml) with the BFGS models of bfgs-1m.yaml kept.
    ratio_guard: dict[str, Any] = {"inner_kl_limit": check, "guard_stop": True, "ratio_limit": 20.0}
    models: dict[str, dict[str, Any]] = {
        "": {},
        ", Powell-damped BFGS, scaled B₀": {"curvature_test": "powell", "scale_initial_hessian": True},
    }
    for suffix, model in models.items():
        name = f"QNTRPO, final KL check {c}, inner KL guard {c}, guard stop, ratio guard c = 20{suffix}"
        table[name] = ("qntrpo", {**ratio_guard, **model})
    # Each QNTRPO row sets its own guards, whatever the agent runs with (--set).
    unguarded = {"inner_kl_limit": None, "ratio_limit": None, "guard_stop": False}
    return {
        name: (solver, {**unguarded, **changes} if solver == "qntrpo" else changes)
        for name, (solver, changes) in table.items()
    }


TOP = 10
INNER_COLUMNS = ("steps_qn", "steps_dogleg", "steps_gd", "curvature_positive", "bfgs_updates")


def step_statistics(problem: SurrogateProblem, theta: torch.Tensor) -> dict[str, float]:
    """How the step θ_old → θ moves the ratios, KLs and entropy of ``problem``'s batch."""
    dist = problem.dist
    with torch.no_grad():
        new = problem._dist_params(theta, problem.obs)
        kl = dist.kl(problem.old_params, new)
        ratio = torch.exp(dist.log_prob(new, problem.actions) - problem.old_log_prob)
        gain = (ratio - 1.0) * problem.advantages
        entropy_change = dist.entropy(new).mean() - dist.entropy(problem.old_params).mean()
    return {
        "surrogate_gain": float(gain.mean()),
        "top10_share": float(torch.topk(gain, TOP).values.sum() / gain.sum()),
        "kl_mean": float(kl.mean()),
        "kl_p99": float(torch.quantile(kl, 0.99)),
        "kl_max": float(kl.max()),
        "ratio_max": float(ratio.max()),
        "entropy_change": float(entropy_change),
    }


def variant_step(
    config: QNTRPOConfig,
    problem: SurrogateProblem,
    solver: str,
    changes: dict[str, Any],
    trpo_settings: dict[str, Any] | None = None,
) -> PolicyStep:
    """The step of one variant: ``config`` with ``changes``, by TRPO (with the config's shared settings,
    then ``trpo_settings`` for TRPO's own, e.g. a preset's line search) or by QNTRPO, on a twin of
    ``problem``."""
    if solver == "trpo":
        shared = {name: getattr(config, name) for name in CommonConfig.field_names()}
        trpo = TRPOConfig(**{**shared, **(trpo_settings or {}), **changes})
        return trpo_step(problem.twin(), trpo.trpo_options())
    variant = dataclasses.replace(config, **changes)
    return qntrpo_step(problem.twin(), variant.qntrm_options(), **variant.step_guards())


class ComparingQNTRPO(QNTRPO):
    """A QNTRPO agent that, while ``compare`` is on, steps every variant from θ_old on each batch before
    taking its own step, and records what each did."""

    compare = False

    def __init__(self, *args: Any, trpo_settings: dict[str, Any] | None = None, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.trpo_settings = trpo_settings or {}
        self.variants = variants(self.config.final_kl_limit or 0.05, self.config.max_radius)
        self.rows: dict[str, list[dict[str, float]]] = {name: [] for name in self.variants}

    def policy_step(self, problem: SurrogateProblem) -> PolicyStep:
        if self.compare:
            for name, (solver, changes) in self.variants.items():
                step = variant_step(self.config, problem, solver, changes, self.trpo_settings)
                details = step.details
                kinds = {kind: float(getattr(details, kind, np.nan)) for kind in INNER_COLUMNS}
                self.rows[name].append({**step_statistics(problem, step.theta), **kinds})
        return super().policy_step(problem)

    def summary(self) -> dict[str, dict[str, float]]:
        return {name: {key: float(np.mean([r[key] for r in rs])) for key in rs[0]} for name, rs in self.rows.items()}


def markdown(result: dict[str, Any], command: str) -> str:
    lines = [
        f"# Importance ratios after one policy step: {result['env']}",
        "",
        f"Produced by `{command}`.",
        "",
        f"A QNTRPO agent ({result['described']}) trained for {result['iterations']} iterations; then each "
        f"variant stepped from the same θ_old on the same batch, for {result['batches']} batches of "
        f"{result['settings']['batch_size']} steps. Means over the batches. The KL columns are the KL of the "
        "whole action (summed over its dimensions), whatever the steps bound: with kl_per_action_dim, δ and "
        "the final check bound the mean per action dimension.",
        "",
        "| step | surrogate gain | top-10 share of the gain | KL mean | KL p99 | KL max | largest ratio | "
        "entropy change | inner steps QN / dogleg / gradient | inner steps with sᵀy > 0 | BFGS updates |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in result["variants"].items():
        if np.isnan(s["steps_qn"]):
            kinds = "— | — | —"
        else:
            kinds = f"{s['steps_qn']:.1f} / {s['steps_dogleg']:.1f} / {s['steps_gd']:.1f} | "
            kinds += f"{s['curvature_positive']:.1f} | {s['bfgs_updates']:.1f}"
        lines.append(
            f"| {name} | {s['surrogate_gain']:.4f} | {s['top10_share']:.2f} | {s['kl_mean']:.4f} | "
            f"{s['kl_p99']:.3f} | {s['kl_max']:.2f} | {s['ratio_max']:.1f} | {s['entropy_change']:+.4f} | {kinds} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python research/ratios.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="Walker2d-v5")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=50, help="QNTRPO iterations before the comparison")
    parser.add_argument("--batches", type=int, default=5, help="batches on which the steps are compared")
    parser.add_argument("--out", required=True, help="directory for ratios.md and ratios.json")
    parser.add_argument(
        "--preset",
        default=None,
        help="train the agent with a preset (and TRPO's rows with its TRPO settings); none = paper with SETTINGS",
    )
    parser.add_argument(
        "--final-kl-limit", type=float, default=None, help="the agent's final KL check (default 0.05, as SETTINGS)"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="another setting of the agent, e.g. inner_kl_limit=0.01 (repeatable; the rows set their own guards)",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    check: dict[str, Any] = {} if args.final_kl_limit is None else {"final_kl_limit": args.final_kl_limit}
    for item in args.set:
        key, _, value = item.partition("=")
        check[key.strip()] = yaml.safe_load(value)
    # Without a preset the agent is the paper's engine with SETTINGS, as it was when the defaults were the paper's.
    preset = args.preset or "paper"
    if args.preset is None:
        settings = resolve(preset, "qntrpo", args.env, {**SETTINGS, **check})
        described = ", ".join(f"{k} {v}" for k, v in {**SETTINGS, **check}.items())
    else:
        settings = resolve(preset, "qntrpo", args.env, {"final_kl_limit": 0.05, **check})
        described = f"preset {preset}, final_kl_limit {settings['final_kl_limit']}"
        described += "".join(f", {item}" for item in args.set)
    own = set(TRPOConfig.field_names()) - set(CommonConfig.field_names())
    trpo_settings = {k: v for k, v in resolve(preset, "trpo", args.env, {}).items() if k in own and k != "max_kl"}
    agent = ComparingQNTRPO(args.env, seed=args.seed, trpo_settings=trpo_settings, **settings)
    for _ in range(args.iterations):
        agent.train_iteration()
    agent.compare = True
    for _ in range(args.batches):
        agent.train_iteration()
    result = {
        "env": args.env,
        "seed": args.seed,
        "iterations": args.iterations,
        "batches": args.batches,
        "settings": settings,
        "described": described,
        "trpo_settings": trpo_settings,
        "variants": agent.summary(),
    }
    agent.close()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = "python research/ratios.py " + " ".join(sys.argv[1:] if argv is None else argv)
    atomic_write_json(out / "ratios.json", result)
    atomic_write_text(out / "ratios.md", markdown(result, command))
    print(markdown(result, command))
    return 0


if __name__ == "__main__":
    sys.exit(main())
