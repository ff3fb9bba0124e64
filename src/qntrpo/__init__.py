"""qntrpo: Quasi-Newton Trust Region Policy Optimization, TRPO and NPG for Gymnasium environments.

``from qntrpo import QNTRPO, TRPO, NPG`` is the public API. The names are imported on first use, so that a
process that only needs part of the package (a sampling worker, say) does not import torch.
"""

__version__ = "0.1.0"

_EXPORTS = {
    "QNTRPO": "qntrpo.algos.qntrpo",
    "TRPO": "qntrpo.algos.trpo",
    "NPG": "qntrpo.algos.npg",
    "PolicyOptimizer": "qntrpo.algos",  # the engine's class, with the algorithms its load dispatches to
    "ConfigError": "qntrpo.errors",
    "QNTRPOConfig": "qntrpo.algos.qntrpo",
    "TRPOConfig": "qntrpo.algos.trpo",
    "NPGConfig": "qntrpo.algos.npg",
}
__all__ = [*_EXPORTS, "__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'qntrpo' has no attribute {name!r}")
