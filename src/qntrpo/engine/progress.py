"""The columns of ``progress.csv``: one row per iteration. :data:`COLUMNS` are every algorithm's; each
algorithm's own follow them: the fields of its step's diagnostics (its optimizer's ``details_class``), which
its entry in :data:`qntrpo.algos.REGISTRY` describes. The usage guide's list of columns (docs/usage.md) is
checked against :func:`qntrpo.algos.markdown_table` by a test.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any


@dataclass(frozen=True)
class Column:
    name: str
    description: str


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
)


def column_names(details: type[Any]) -> list[str]:
    """The columns of the ``progress.csv`` of an algorithm whose step's diagnostics are ``details`` (a
    dataclass, the optimizer's ``details_class``), in file order."""
    return [*(c.name for c in COLUMNS), *(f.name for f in fields(details))]
