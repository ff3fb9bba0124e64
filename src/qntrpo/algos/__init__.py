"""The algorithms, one module each: its settings, its policy step, its optimizer class and its
``progress.csv`` columns (:mod:`qntrpo.algos.trpo`, :mod:`qntrpo.algos.qntrpo`, :mod:`qntrpo.algos.npg`).

:data:`REGISTRY` is the one list of them that the command line, specs, progress files, plots, reports and
export iterate over; adding an algorithm is a module and its line here. It fills the tables by which the
layers below look an algorithm up by its name: the engine's (:data:`ALGORITHMS`: a checkpoint's class, a
progress row's columns) and the settings' (:data:`CONFIGS`: a key's owner, a preset's fields).
"""

from __future__ import annotations

from ..engine.agent import ALGORITHMS, PolicyOptimizer
from ..engine.progress import COLUMNS
from ..settings.config import CONFIGS
from . import npg, qntrpo, trpo
from .registry import Algorithm, Peer

# The Stable-Baselines3 peers: sb3-contrib's TRPO, and the same with QNTRPO's step (qntrpo.integrations.sb3).
PEERS: dict[str, Peer] = {
    p.name: p
    for p in (Peer("sb3-trpo", "sb3-contrib TRPO", "tab:green"), Peer("sb3-qntrpo", "QNTRPO in SB3", "tab:orange"))
}

REGISTRY: dict[str, Algorithm] = {}


def register(algorithm: Algorithm) -> None:
    """Add ``algorithm`` to :data:`REGISTRY` and to the engine's and the settings' tables, as each built-in
    one is: the command line, specs, checkpoints and progress files then take it by its name."""
    if algorithm.name in REGISTRY or algorithm.name in PEERS:
        raise ValueError(f"an algorithm named {algorithm.name!r} is registered already")
    REGISTRY[algorithm.name] = algorithm
    CONFIGS[algorithm.name] = algorithm.config
    ALGORITHMS[algorithm.name] = algorithm.optimizer


for _algorithm in (trpo.ALGORITHM, qntrpo.ALGORITHM, npg.ALGORITHM):
    register(_algorithm)


def markdown_table() -> str:
    """The table of ``progress.csv``'s columns that docs/usage.md holds (a test keeps the two the same)."""
    lines = ["| column | algorithms | meaning |", "|---|---|---|"]
    lines += [f"| `{c.name}` | all | {c.description} |" for c in COLUMNS]
    for algorithm in REGISTRY.values():
        lines += [f"| `{c.name}` | {algorithm.title} | {c.description} |" for c in algorithm.columns]
    return "\n".join(lines) + "\n"


__all__ = [
    "ALGORITHMS",
    "CONFIGS",
    "PEERS",
    "REGISTRY",
    "Algorithm",
    "Peer",
    "PolicyOptimizer",
    "markdown_table",
    "register",
]
