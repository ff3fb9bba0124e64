"""The columns of ``progress.csv``: one row per iteration, the same schema for TRPO and QNTRPO where they
share a column. The README's list of columns is checked against this table by a test.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Column:
    name: str
    description: str
    algos: tuple[str, ...] = ("trpo", "qntrpo")


COLUMNS: tuple[Column, ...] = (
    Column("iteration", "iterations done, counting this one"),
    Column("env_steps", "environment steps collected so far"),
    Column("episodes", "episodes finished in the batch"),
    Column("dropped_episodes", "episodes left out of the batch for a non-finite reward or observation"),
    Column("dropped_reason", "why they were left out"),
    Column("return_mean", "mean return of the finished episodes (the environment's own reward)"),
    Column("return_median", "median return of the finished episodes"),
    Column("length_mean", "mean length of the finished episodes"),
    Column("length_median", "median length of the finished episodes"),
    Column("time_total", "wall time of the iteration (s)"),
    Column("time_sampling", "of which sampling (s)"),
    Column("time_advantages", "advantages and the normalisers' update (s)"),
    Column("time_value", "the value fit (s)"),
    Column("time_policy", "the policy step (s)"),
    Column("time_env", "the part of sampling spent stepping environments, summed over workers (s)"),
    Column("entropy", "mean policy entropy over the batch after the step"),
    Column("value_loss_before", "mean squared error of V on the batch's targets before the fit"),
    Column("value_loss", "the same after the fit"),
    Column("fun_evaluations", "surrogate evaluations in the policy step"),
    Column("fisher_products", "Fisher-vector products in the policy step"),
    Column("surrogate_before", "surrogate L at θ_old"),
    Column("surrogate_after", "surrogate L after the step"),
    Column("kl", "actual mean KL(π_old ‖ π_new) over the batch (per action dimension with kl_per_action_dim)"),
    Column("step_accepted", "whether the parameters moved"),
    Column("step_reason", "why a step was rejected, shortened or skipped (no usable sample); empty if none"),
    Column("cg_iterations", "conjugate-gradient iterations of the step"),
    Column("line_search_steps", "line-search fractions tried", ("trpo",)),
    Column("step_fraction", "fraction of the full step taken (0 if none)", ("trpo",)),
    Column("inner_iterations", "QNTRM iterations", ("qntrpo",)),
    Column("inner_accepted", "accepted inner steps", ("qntrpo",)),
    Column("inner_rejected", "rejected inner steps", ("qntrpo",)),
    Column("inner_guarded", "of which rejected by inner_kl_limit or ratio_limit", ("qntrpo",)),
    Column("bfgs_updates", "inner iterations whose (s, y) pair entered the BFGS model", ("qntrpo",)),
    Column("curvature_positive", "inner steps along which the surrogate curved up, sᵀy > 0", ("qntrpo",)),
    Column("steps_qn", "inner steps that were the full quasi-Newton step", ("qntrpo",)),
    Column("steps_gd", "inner steps that were the scaled gradient step", ("qntrpo",)),
    Column("steps_dogleg", "inner steps on the dogleg segment", ("qntrpo",)),
    Column("final_radius", "trust-region radius δ after the last inner iteration", ("qntrpo",)),
    Column("solver_status", "why QNTRM stopped: max_iter, gtol or nonfinite_start", ("qntrpo",)),
)


def column_names(algo: str) -> list[str]:
    """The columns of ``algo``'s ``progress.csv``, in file order."""
    return [c.name for c in COLUMNS if algo in c.algos]


def markdown_table() -> str:
    """The README's table of columns (the README holds this text; a test keeps the two the same)."""
    lines = ["| column | algorithms | meaning |", "|---|---|---|"]
    for c in COLUMNS:
        algos = "both" if len(c.algos) == 2 else {"trpo": "TRPO", "qntrpo": "QNTRPO"}[c.algos[0]]
        lines.append(f"| `{c.name}` | {algos} | {c.description} |")
    return "\n".join(lines) + "\n"
