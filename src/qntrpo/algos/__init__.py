"""The algorithms, one module each: its settings, its policy step, its optimizer class and its
``progress.csv`` columns (:mod:`qntrpo.algos.trpo`, :mod:`qntrpo.algos.qntrpo`, :mod:`qntrpo.algos.npg`).

:data:`REGISTRY` is the one list of them that the command line, specs, progress files, plots, reports and
export iterate over; adding an algorithm is a module and its line here.
"""

from __future__ import annotations

from ..rl.agent import PolicyOptimizer
from ..rl.config import CommonConfig
from . import npg, qntrpo, trpo
from .registry import Algorithm

REGISTRY: dict[str, Algorithm] = {a.name: a for a in (trpo.ALGORITHM, qntrpo.ALGORITHM, npg.ALGORITHM)}
CONFIGS: dict[str, type[CommonConfig]] = {name: a.config for name, a in REGISTRY.items()}
ALGORITHMS: dict[str, type[PolicyOptimizer]] = {name: a.optimizer for name, a in REGISTRY.items()}

__all__ = ["ALGORITHMS", "CONFIGS", "REGISTRY", "Algorithm"]
