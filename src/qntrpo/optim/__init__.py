"""Trust-region optimisation on flat vectors, with no knowledge of reinforcement learning.

* :func:`minimize_trust_region` — one trust-region loop in a metric, taking a :class:`Model` and a
  :class:`Subproblem` as objects;
* :func:`minimize_qntrm` — the Quasi-Newton Trust Region Method (the paper's Algorithm 2): the loop with
  the BFGS model and the dogleg;
* :class:`DoglegSubproblem` — its dogleg step in a metric given by a product (Algorithm 1), whose kind is
  one of :data:`QN`, :data:`GD` and :data:`DOGLEG`;
* :class:`CompactBFGS` — the BFGS model in compact, limited-memory form;
* :class:`StructuredModel` — B = λM + S, the metric scaled by TRPO's λ plus an SR1 correction, and
  :class:`SteihaugCG`, the Steihaug–Toint CG subproblem in the metric, which follows negative curvature
  to the boundary;
* :func:`conjugate_gradient` — CG for symmetric positive definite products.
"""

from .bfgs import CompactBFGS, OperatorHessian, ScaledIdentity
from .cg import CGResult, MatVec, conjugate_gradient
from .dogleg import DOGLEG, GD, QN, DoglegStep, DoglegSubproblem
from .qntrm import QNTRMOptions, QNTRMResult, minimize_qntrm
from .structured import SteihaugCG, SteihaugStep, StructuredModel, trpo_scale
from .trust_region import (
    IterationRecord,
    Model,
    OptionError,
    Subproblem,
    TrustRegionOptions,
    TrustRegionResult,
    minimize_trust_region,
)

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
    "Model",
    "OperatorHessian",
    "OptionError",
    "QNTRMOptions",
    "QNTRMResult",
    "ScaledIdentity",
    "SteihaugCG",
    "SteihaugStep",
    "StructuredModel",
    "Subproblem",
    "TrustRegionOptions",
    "TrustRegionResult",
    "conjugate_gradient",
    "minimize_qntrm",
    "minimize_trust_region",
    "trpo_scale",
]
