"""Trust-region optimisation on flat vectors, with no knowledge of reinforcement learning.

* :func:`minimize_qntrm` — the Quasi-Newton Trust Region Method (the paper's Algorithm 2);
* :class:`DoglegSubproblem` — its dogleg step in a metric given by a product (Algorithm 1), whose kind is
  one of :data:`QN`, :data:`GD` and :data:`DOGLEG`;
* :class:`CompactBFGS` — the BFGS model in compact, limited-memory form;
* :func:`conjugate_gradient` — CG for symmetric positive definite products.
"""

from .bfgs import CompactBFGS, OperatorHessian, ScaledIdentity
from .cg import CGResult, MatVec, conjugate_gradient
from .dogleg import DOGLEG, GD, QN, DoglegStep, DoglegSubproblem
from .qntrm import IterationRecord, OptionError, QNTRMOptions, QNTRMResult, minimize_qntrm

__all__ = [
    "DOGLEG",
    "GD",
    "QN",
    "CGResult",
    "CompactBFGS",
    "DoglegStep",
    "DoglegSubproblem",
    "IterationRecord",
    "MatVec",
    "OperatorHessian",
    "OptionError",
    "QNTRMOptions",
    "QNTRMResult",
    "ScaledIdentity",
    "conjugate_gradient",
    "minimize_qntrm",
]
