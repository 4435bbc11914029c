"""Joint estimation of the work-object pose correction and the local deviations (GTSAM).

Build an :class:`EstimationProblem` from one measurement run, call :func:`estimate`, and
read corrections and covariances from the :class:`Estimate` (or :meth:`Estimate.predict`
them at points that were not measured). For many runs of one robot program, build the
program-only part once with :func:`prepare_prior` and pass it to :func:`estimate`.
The model is in docs/estimation.md.
"""

from .bound import bound
from .estimate import Estimate, estimate
from .graph import PriorGraph, prepare_prior
from .noise import measurement_covariance, predicted_sigma
from .problem import ROBUST_LOSSES, EstimationProblem, EstimationSettings

__all__ = [
    "ROBUST_LOSSES",
    "Estimate",
    "EstimationProblem",
    "EstimationSettings",
    "PriorGraph",
    "bound",
    "estimate",
    "measurement_covariance",
    "predicted_sigma",
    "prepare_prior",
]
