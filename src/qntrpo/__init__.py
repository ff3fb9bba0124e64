"""qntrpo: Quasi-Newton Trust Region Policy Optimization and TRPO for Gymnasium environments."""

__version__ = "0.1.0"
