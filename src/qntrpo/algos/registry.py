"""What an algorithm tells the rest of the library: the one entry in :data:`qntrpo.algos.REGISTRY` that the
command line, specs, ``progress.csv``, plots, reports and export read."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..engine.agent import PolicyOptimizer
    from ..engine.progress import Column
    from ..settings.config import CommonConfig


@dataclass(frozen=True)
class Algorithm:
    """One algorithm: its name (``--algo``, a spec's ``algo``, ``config.json``), its name in prose and plots,
    its optimizer class (whose ``config_class`` is its settings and ``details_class`` its step's
    diagnostics), the ``progress.csv`` columns of those diagnostics, in file order, and its plot colour."""

    name: str
    title: str
    optimizer: type[PolicyOptimizer]
    columns: tuple[Column, ...]
    color: str

    @property
    def config(self) -> type[CommonConfig]:
        return self.optimizer.config_class


@dataclass(frozen=True)
class Peer:
    """An algorithm run by another library beside ours on the same env steps (``qntrpo.integrations.peer``,
    a spec's ``algo``): its name, its name in prose and plots, and its plot colour. Its runs write run
    directories too; they are reported from their ``eval.json`` and resumed from the library's own files."""

    name: str
    title: str
    color: str
