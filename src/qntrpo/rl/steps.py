"""The two policy-step solvers. Everything else in training is shared; this is the paper's one difference.

* :func:`trpo_step` — Schulman et al. (2015): the natural-gradient direction x = (F + λI)⁻¹(−∇f) by CG,
  scaled so that ½xᵀ(F + λI)x = δ_KL, then a backtracking line search that accepts the first fraction with
  a positive improvement at least ``accept_ratio`` of the linear prediction and a KL within
  ``kl_tolerance · max_kl``; if none qualifies the parameters stay at θ_old.
* :func:`qntrpo_step` — K iterations of QNTRM (:func:`qntrpo.optim.minimize_qntrm`) on f from θ_old, with
  the metric F(θ_k) of the current inner iterate; optionally, a final check of the actual KL.

Both return the new flat parameters and a flat dict of diagnostics for the progress log. A step whose
surrogate, gradient or KL is not finite is rejected: θ_old is kept and the reason logged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..optim import QNTRMOptions, conjugate_gradient, minimize_qntrm
from .objective import SurrogateProblem


@dataclass(frozen=True)
class TRPOStepOptions:
    """TRPO's step: KL bound ``max_kl`` (δ), damping λ of F + λI, ``cg_max_iter`` CG iterations, and a line
    search of ``line_search_steps`` fractions shrinking by ``line_search_shrink``, accepting a fraction whose
    improvement is positive, at least ``accept_ratio`` × the linear prediction, with KL ≤ ``kl_tolerance`` · δ."""

    max_kl: float = 0.01
    damping: float = 0.1
    cg_max_iter: int = 10
    line_search_steps: int = 10
    line_search_shrink: float = 0.5
    accept_ratio: float = 0.1
    kl_tolerance: float = 1.5


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def trpo_step(problem: SurrogateProblem, opts: TRPOStepOptions) -> tuple[torch.Tensor, dict]:
    theta0 = problem.theta_old
    f0, grad = problem.loss_and_grad(theta0)
    info: dict = {"surrogate_before": -f0, "step_reason": ""}
    if not (_finite(f0) and bool(torch.isfinite(grad).all())):
        info.update(surrogate_after=-f0, kl=0.0, step_accepted=False, step_reason="non-finite surrogate or gradient")
        return theta0, info
    fisher = problem.fisher_at(theta0)

    def metric(v: torch.Tensor) -> torch.Tensor:
        return fisher(v) + opts.damping * v

    cg = conjugate_gradient(metric, -grad, max_iter=opts.cg_max_iter)
    direction = cg.x
    quad = float(direction @ metric(direction))
    info["cg_iterations"] = cg.iterations
    if not (quad > 0 and _finite(quad)):
        info.update(surrogate_after=-f0, kl=0.0, step_accepted=False, step_reason="non-positive or non-finite curvature")
        return theta0, info
    full_step = math.sqrt(2.0 * opts.max_kl / quad) * direction
    expected = -float(grad @ full_step)  # predicted improvement of L for the full step
    fraction = 1.0
    for n in range(1, opts.line_search_steps + 1):
        theta = theta0 + fraction * full_step
        f, kl = problem.loss(theta), problem.kl(theta)
        improvement = f0 - f
        if _finite(f, kl) and kl <= opts.kl_tolerance * opts.max_kl and improvement > 0 \
                and improvement >= opts.accept_ratio * expected * fraction:
            info.update(surrogate_after=-f, kl=kl, step_accepted=True, line_search_steps=n, step_fraction=fraction)
            return theta, info
        fraction *= opts.line_search_shrink
    info.update(surrogate_after=-f0, kl=0.0, step_accepted=False, line_search_steps=opts.line_search_steps,
                step_fraction=0.0, step_reason="line search found no acceptable step")
    return theta0, info


def qntrpo_step(problem: SurrogateProblem, opts: QNTRMOptions,
                final_kl_limit: float | None = None) -> tuple[torch.Tensor, dict]:
    theta0 = problem.theta_old
    result = minimize_qntrm(problem.loss_and_grad, theta0, problem.fisher_at, opts)
    kinds = result.kind_counts()
    f0 = result.history[0].f if result.history else result.fun
    info: dict = {
        "surrogate_before": -f0, "step_reason": "",
        "inner_iterations": result.nit, "inner_accepted": result.n_accepted,
        "inner_rejected": result.nit - result.n_accepted, "bfgs_updates": result.n_bfgs_updates,
        "steps_qn": kinds["QN"], "steps_gd": kinds["GD"], "steps_dogleg": kinds["DOGLEG"],
        "final_radius": result.radius, "cg_iterations": result.n_cg_iterations, "solver_status": result.status,
    }
    reasons = sorted({r.reason for r in result.history if r.reason})
    if result.status == "nonfinite_start":
        reasons.append("non-finite surrogate or gradient at θ_old")
    theta, f = result.x, result.fun
    kl = problem.kl(theta) if result.n_accepted else 0.0
    if not _finite(kl):
        reasons.append("non-finite KL")
        theta, f, kl = theta0, f0, 0.0
    elif final_kl_limit is not None and kl > final_kl_limit:
        theta, f, kl, fraction = _backtrack_to_kl(problem, theta0, theta - theta0, f0, final_kl_limit, kl)
        reasons.append(f"final KL check: step scaled by {fraction:.3g}")
    info.update(surrogate_after=-f, kl=kl, step_accepted=bool(result.n_accepted) and not torch.equal(theta, theta0),
                step_reason="; ".join(reasons))
    return theta, info


def _backtrack_to_kl(problem: SurrogateProblem, theta0: torch.Tensor, step: torch.Tensor, f0: float,
                     limit: float, kl: float, steps: int = 10) -> tuple[torch.Tensor, float, float, float]:
    """Shorten the step until the actual KL is within ``limit`` and f still decreases; else keep θ_old.

    The KL grows about quadratically along the step, so the first trial is 0.95·√(limit / KL); later
    trials halve it.
    """
    fraction = 0.95 * math.sqrt(limit / kl)
    for _ in range(steps):
        theta = theta0 + fraction * step
        f, new_kl = problem.loss(theta), problem.kl(theta)
        if _finite(f, new_kl) and new_kl <= limit and f < f0:
            return theta, f, new_kl, fraction
        fraction *= 0.5
    return theta0, f0, 0.0, 0.0
