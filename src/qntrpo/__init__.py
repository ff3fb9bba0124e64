"""qntrpo: Quasi-Newton Trust Region Policy Optimization and TRPO for Gymnasium environments.

``from qntrpo import QNTRPO, TRPO`` is the public API. The names are imported on first use, so that a
process that only needs part of the package (a sampling worker, say) does not import torch.
"""

__version__ = "0.1.0"

_EXPORTS = {
    "QNTRPO": "qntrpo.rl.agent",
    "TRPO": "qntrpo.rl.agent",
    "PolicyOptimizer": "qntrpo.rl.agent",
    "ConfigError": "qntrpo.errors",
    "QNTRPOConfig": "qntrpo.rl.config",
    "TRPOConfig": "qntrpo.rl.config",
}
__all__ = [*_EXPORTS, "__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'qntrpo' has no attribute {name!r}")
