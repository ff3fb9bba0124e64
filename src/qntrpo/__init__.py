"""qntrpo: Quasi-Newton Trust Region Policy Optimization and TRPO for Gymnasium environments."""

__version__ = "0.1.0"

from .rl.agent import QNTRPO, TRPO, PolicyOptimizer  # noqa: E402
from .rl.config import ConfigError, QNTRPOConfig, TRPOConfig  # noqa: E402

__all__ = ["QNTRPO", "TRPO", "PolicyOptimizer", "ConfigError", "QNTRPOConfig", "TRPOConfig", "__version__"]
