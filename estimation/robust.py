"""Robust losses as iteratively reweighted least squares, one weight per point.

A wrong feature spoils all trained DOFs of its point at once, so the loss acts on the norm
``r`` of the point's whitened residual vector (as GTSAM's ``noiseModel.Robust`` does on a
factor). With threshold ``k`` (whitened units) the weights are

    huber:   w = 1 if r <= k else k / r
    cauchy:  w = 1 / (1 + (r / k)^2)

and the point's whitened rows are scaled by ``sqrt(w)`` in the next Gauss-Newton step.
"""

from __future__ import annotations

import numpy as np

from pathcorr.errors import EstimationError, unknown_choice

from .problem import ROBUST_LOSSES


def robust_weights(r: np.ndarray, loss: str, k: float) -> np.ndarray:
    """IRLS weights (M,) in (0, 1] of whitened residual norms ``r`` (M,) for ``loss``."""
    r = np.asarray(r, dtype=float)
    if loss == "none":
        return np.ones_like(r)
    if loss == "huber":
        return np.where(r <= k, 1.0, k / np.maximum(r, k))
    if loss == "cauchy":
        return 1.0 / (1.0 + (r / k) ** 2)
    raise EstimationError(unknown_choice("robust loss", loss, ROBUST_LOSSES))
