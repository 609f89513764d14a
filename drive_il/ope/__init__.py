"""Off-policy evaluation: importance sampling family and doubly robust, pure numpy.

``estimate`` takes ragged per-episode arrays of rewards and of the behavior and target
probabilities of the logged actions; ``estimate_from_distributions`` takes full action
distributions and checks coverage; ``fit_fqe`` fits the Q that "dr" and "wdr" need.
:mod:`drive_il.ope.tabular` is a small MDP with exact values for tests and benchmarks.
"""

from drive_il.ope.estimators import (
    ESTIMATORS,
    OPEInputError,
    OPEResult,
    estimate,
    estimate_from_distributions,
    log_weights,
)
from drive_il.ope.fqe import FQEResult, fit_fqe

__all__ = [
    "ESTIMATORS",
    "FQEResult",
    "OPEInputError",
    "OPEResult",
    "estimate",
    "estimate_from_distributions",
    "fit_fqe",
    "log_weights",
]
