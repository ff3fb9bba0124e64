"""Why QNTRPO's quasi-Newton step does no work: what the surrogate's curvature looks like inside the inner loop.

    python research/curvature.py --env Hopper-v5 --iterations 40 --out docs/results/curvature/Hopper-v5

Trains QNTRPO with the library's defaults (seed 0) and, at every iteration, measures the inner loop it ran,
on a twin of the iteration's problem (the same batch and θ_old, its own counters and caches), so the
training is the defaults' exactly. Per inner iteration k, at the iterate θ_k with the step s_k to the trial
point and y_k the change of ∇f (f = −L):

* ``sty`` sᵀy and ``sFs`` sᵀF(θ_k)s (the undamped Fisher): ``sty_over_sFs`` is the surrogate's curvature along
  the step in the Fisher's unit, the λ a model B = λF would need there;
* ``sHs`` sᵀ∇²f(θ_k)s, a Hessian-vector product of f at θ_k: the curvature at the iterate itself, where sᵀy
  is its average along the step;
* ``predicted`` and ``actual``, the model's change and f's, and the loop's record (branch, accepted, reason).

Per iteration, for the defaults' step, TRPO's and the structured model's (:func:`structured_step`, the
step of docs/results/curvature-screen) from the same θ_old: the share of each step's second-order KL
½ΔᵀFΔ that lies in the policy's log-std rows (the Fisher of a diagonal Gaussian has no mean–log-std
block, so the shares add up), and the entropy after it. At TRPO's step (the natural gradient scaled to
KL δ = 0.01, then TRPO's line search): the quantiles of |log r| over the batch, the share of samples
beyond log 20 (the ratio guard's c = 20), and the action dimension. Writes ``inner.csv``, ``outer.csv``
and ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import pandas as pd
import torch

import qntrpo.algos.qntrpo as qntrpo_module
from qntrpo.algos.qntrpo import QNTRPO, QNTRPOConfig, _backtrack_to_kl, _guard, _land, _stop_at_guard
from qntrpo.algos.trpo import TRPOConfig, trpo_step
from qntrpo.io import atomic_write_json, atomic_write_text
from qntrpo.optim import SteihaugCG, StructuredModel, minimize_trust_region, trpo_scale

RATIO_LIMIT = 20.0


def surrogate_hvp(problem: Any, theta: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """∇²f(θ)·v by double back-propagation through the surrogate."""
    theta = theta.detach().requires_grad_(True)
    (grad,) = torch.autograd.grad(problem._loss(theta), theta, create_graph=True)
    (hv,) = torch.autograd.grad(grad @ v, theta)
    return hv.detach()


def structured_step(problem: Any, cfg: QNTRPOConfig) -> tuple[torch.Tensor, float]:
    """The structured step of docs/results/curvature-screen, as QNTRPO took it there (commit fcf9f36,
    ``quadratic_model="structured"``, since retired): the trust-region loop with B = λF + S
    (:class:`~qntrpo.optim.StructuredModel`, λ for the inner KL guard's bound) and Steihaug–Toint CG, the
    defaults' inner KL guard and guard stop without the ratio guard, then the final KL check. Returns the
    new θ and its KL."""
    opts = cfg.qntrm_options()
    theta0 = problem.theta_old
    assert cfg.inner_kl_limit is not None
    f0, g0 = problem.loss_and_grad(theta0)
    fisher = problem.fisher_at(theta0)
    scale, _ = trpo_scale(g0, lambda v: fisher(v) + opts.damping * v, cfg.inner_kl_limit, opts.cg_max_iter)
    if not math.isfinite(scale):
        return theta0, 0.0
    guard = _guard(problem, cfg.inner_kl_limit, None)
    model, subproblem = StructuredModel(scale), SteihaugCG(max_iter=opts.cg_max_iter, tol=opts.cg_tol)
    stop = _stop_at_guard if cfg.guard_stop else None
    result = minimize_trust_region(
        problem.loss_and_grad, theta0, problem.fisher_at, model, subproblem, opts, stop, guard
    )
    theta, f = result.x, result.fun
    if guard is not None and guard.refused is not None and result.status == "callback":
        theta, f, _ = _land(problem, theta, f, guard)
    kl = problem.kl(theta) if not torch.equal(theta, theta0) else 0.0
    if cfg.final_kl_limit is not None and kl > cfg.final_kl_limit:
        theta, f, kl, _ = _backtrack_to_kl(problem, theta0, theta - theta0, f0, cfg.final_kl_limit, kl)
    return theta, kl


def log_std_share(problem: Any, theta: torch.Tensor) -> float:
    """The share of the step θ − θ_old's ½ΔᵀFΔ in the log-std rows (NaN for a policy without them)."""
    rows = problem.flat.rows("log_std")
    step = theta - problem.theta_old
    if rows.numel() == 0 or not bool(step.any()):
        return math.nan
    fisher = problem.fisher_at(problem.theta_old)
    on_std = torch.zeros_like(step)
    on_std[rows] = step[rows]
    whole = float(step @ fisher(step))
    return float(on_std @ fisher(on_std)) / whole if whole > 0 else math.nan


class Instrumented(QNTRPO):
    """QNTRPO with its defaults, recording the inner loop of every policy step (the module docstring)."""

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.inner: list[dict[str, Any]] = []
        self.outer: list[dict[str, Any]] = []

    def policy_step(self, problem: Any) -> Any:
        trials: list[torch.Tensor] = []
        results: list[Any] = []
        solve, evaluate = qntrpo_module.minimize_qntrm, problem.loss_and_grad

        def recording_solve(*args: Any, **kwargs: Any) -> Any:
            result = solve(*args, **kwargs)
            results.append(result)
            return result

        def recording_evaluate(theta: torch.Tensor) -> tuple[float, torch.Tensor]:
            trials.append(theta.detach().clone())
            return evaluate(theta)

        qntrpo_module.minimize_qntrm = recording_solve  # type: ignore[assignment]
        problem.loss_and_grad = recording_evaluate
        try:
            step = super().policy_step(problem)
        finally:
            qntrpo_module.minimize_qntrm = solve  # type: ignore[assignment]
            del problem.loss_and_grad
        self._measure(problem.twin(), trials, results[0], step)
        return step

    def _measure(self, twin: Any, trials: list[torch.Tensor], result: Any, step: Any) -> None:
        iteration = self.iteration + 1
        x = trials[0]
        for k, record in enumerate(result.history):
            s = trials[k + 1] - x
            f_s = float(s @ twin.fisher_at(x)(s))
            h_s = float(s @ surrogate_hvp(twin, x, s))
            self.inner.append(
                {
                    "iteration": iteration,
                    "k": k,
                    "kind": record.kind,
                    "accepted": record.accepted,
                    "reason": record.reason,
                    "on_boundary": record.on_boundary,
                    "radius": record.radius,
                    "nu": record.nu,
                    "sty": record.curvature,
                    "sFs": f_s,
                    "sty_over_sFs": record.curvature / f_s if f_s > 0 else math.nan,
                    "sHs": h_s,
                    "sHs_over_sFs": h_s / f_s if f_s > 0 else math.nan,
                    "predicted": record.predicted_change,
                    "actual": record.actual_change,
                    "kl_trial": twin.kl(trials[k + 1]),
                }
            )
            if record.accepted:
                x = trials[k + 1]
        trpo = trpo_step(twin, TRPOConfig().trpo_options())
        cfg = self.config
        structured, structured_kl = structured_step(twin, cfg)
        shares = {
            name: log_std_share(twin, step_theta)
            for name, step_theta in (("qntrpo", step.theta), ("trpo", trpo.theta), ("structured", structured))
        }
        log_ratio = twin.log_ratio(trpo.theta).abs().double()
        qs = torch.quantile(log_ratio, torch.tensor([0.5, 0.99, 0.999], dtype=torch.float64))
        self.outer.append(
            {
                "iteration": iteration,
                "action_dim": self.env_info.act_dim,
                "qntrpo_kl": step.kl,
                "qntrpo_inner": result.nit,
                "qntrpo_reason": step.reason,
                "trpo_kl": trpo.kl,
                "trpo_abs_log_ratio_q50": float(qs[0]),
                "trpo_abs_log_ratio_q99": float(qs[1]),
                "trpo_abs_log_ratio_q999": float(qs[2]),
                "trpo_abs_log_ratio_max": float(log_ratio.max()),
                "trpo_share_beyond_ratio_limit": float((log_ratio > math.log(RATIO_LIMIT)).double().mean()),
                "structured_kl": structured_kl,
                **{f"{name}_log_std_share": share for name, share in shares.items()},
                "entropy_before": twin.entropy(twin.theta_old),
                "qntrpo_entropy_after": twin.entropy(step.theta),
                "trpo_entropy_after": twin.entropy(trpo.theta),
                "structured_entropy_after": twin.entropy(structured),
            }
        )


def summarise(inner: pd.DataFrame, outer: pd.DataFrame) -> dict[str, Any]:
    """The numbers the study's reading quotes: shares and medians over every inner iteration of the run."""
    finite = inner[inner["sty"].notna()]
    tested = inner[inner["nu"] > -math.inf]
    return {
        "iterations": len(outer),
        "inner_iterations": len(inner),
        "share_sty_positive": float((finite["sty"] > 0).mean()),
        "share_sHs_positive": float((inner["sHs"] > 0).mean()),
        "median_sty_over_sFs": float(finite["sty_over_sFs"].median()),
        "median_sHs_over_sFs": float(inner["sHs_over_sFs"].median()),
        "q10_q90_sty_over_sFs": [float(finite["sty_over_sFs"].quantile(q)) for q in (0.1, 0.9)],
        "share_kind": {k: float(v) for k, v in inner["kind"].value_counts(normalize=True).items()},
        "share_reason": {
            k or "ratio test": float(v) for k, v in inner["reason"].fillna("").value_counts(normalize=True).items()
        },
        "nu_q10_q50_q90_when_tested": [float(tested["nu"].quantile(q)) for q in (0.1, 0.5, 0.9)],
        "action_dim": int(outer["action_dim"].iloc[0]),
        "mean_qntrpo_kl": float(outer["qntrpo_kl"].mean()),
        "mean_trpo_kl": float(outer["trpo_kl"].mean()),
        "median_trpo_abs_log_ratio_q99": float(outer["trpo_abs_log_ratio_q99"].median()),
        "median_trpo_abs_log_ratio_max": float(outer["trpo_abs_log_ratio_max"].median()),
        "share_trpo_steps_beyond_ratio_limit": float((outer["trpo_abs_log_ratio_max"] > math.log(RATIO_LIMIT)).mean()),
        **{
            f"median_{name}_log_std_share": float(outer[f"{name}_log_std_share"].median())
            for name in ("qntrpo", "trpo", "structured")
            if f"{name}_log_std_share" in outer
        },
        **{
            f"mean_{name}_entropy_change": float((outer[f"{name}_entropy_after"] - outer["entropy_before"]).mean())
            for name in ("qntrpo", "trpo", "structured")
            if f"{name}_entropy_after" in outer
        },
        "qntrpo_steps_ended_by": {
            k: int(v) for k, v in outer["qntrpo_reason"].fillna("").str.split(";").str[0].value_counts().items()
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", required=True)
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--summarise", action="store_true", help="only summarise the CSVs already in --out")
    args = parser.parse_args()
    if args.summarise:
        inner, outer = pd.read_csv(args.out / "inner.csv"), pd.read_csv(args.out / "outer.csv")
    else:
        agent = Instrumented(args.env, seed=args.seed, n_workers=1)
        agent.learn(args.iterations * agent.config.batch_size)
        agent.close()
        inner, outer = pd.DataFrame(agent.inner), pd.DataFrame(agent.outer)
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out / "inner.csv", inner.to_csv(index=False))
        atomic_write_text(args.out / "outer.csv", outer.to_csv(index=False))
    summary = {"env": args.env, "seed": args.seed, **summarise(inner, outer)}
    atomic_write_json(args.out / "summary.json", summary)
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
