"""Off-policy evaluation: importance sampling family and doubly robust.

Pure numpy, on arrays:

- :mod:`~drive_il.ope.estimators`: ``estimate`` takes ragged per-episode arrays of rewards and
  of the behavior and target probabilities of the logged actions; ``estimate_from_distributions``
  takes full action distributions and checks coverage.
- :mod:`~drive_il.ope.fqe`: ``fit_fqe`` fits the Q that "dr" and "wdr" need, ``fqe_values``
  cross-fits it over folds of episodes.
- :mod:`~drive_il.ope.ranking`: policy selection across candidates (Spearman, regret@k,
  normalized absolute error: the DOPE metrics).
- :mod:`~drive_il.ope.tabular`: a small MDP with exact values for tests and benchmarks.
- :mod:`~drive_il.ope.mixture`: the estimators for episodes of several loggers (each episode by
  its own logger, or the balance heuristic); :mod:`~drive_il.ope.bounds`: high-confidence lower
  bounds (Thomas et al. 2015, empirical Bernstein, Student-t, BCa bootstrap);
  :mod:`~drive_il.ope.model_based`: a nearest-neighbour model of the logged dynamics, solved
  under the target; :mod:`~drive_il.ope.classes`: equivalent actions.

On logged driving episodes, one module a step: :mod:`~drive_il.ope.logs` (log a noisy expert
with its full action distributions), :mod:`~drive_il.ope.targets` (the targets' distributions at
the logged states, re-simulating for planners), :mod:`~drive_il.ope.fqe_features` (FQE feature
maps), :mod:`~drive_il.ope.offline` (every estimator's value, interval and diagnostics);
:mod:`~drive_il.ope.loggers` logs several loggers with every logger's distribution at every
step, and :mod:`~drive_il.ope.pool` is the episode process pool of logging and re-simulation.
"""

from drive_il.ope.estimators import (
    ESTIMATORS,
    CoverageError,
    OPEInputError,
    OPEResult,
    estimate,
    estimate_from_distributions,
    log_weights,
)
from drive_il.ope.fqe import FQEResult, fit_fqe, fqe_values

__all__ = [
    "ESTIMATORS",
    "CoverageError",
    "FQEResult",
    "OPEInputError",
    "OPEResult",
    "estimate",
    "estimate_from_distributions",
    "fit_fqe",
    "fqe_values",
    "log_weights",
]
