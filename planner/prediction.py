"""The prediction at a program's path points, with what does not change between runs kept.

Every run asks the estimate for the correction and covariance at the same path points
(:func:`planner.distribute.point_estimates`). Of that, the OU bridge coefficients of each
point between its neighbouring correction points (:func:`estimation.prior.bridge`) depend
only on the estimation problem's geometry (features, arclengths, correlation lengths: the
cell), and the pose Jacobian ``C = dc/dtheta`` at the points only on the covariances'
linearisation point (``theta = 0`` for every run solved on a shared factorisation,
:mod:`estimation.shared`). A :class:`PredictionCache` keeps both per program, keyed by
what they depend on, and predicts with :func:`estimation.predict.predict_on`: the same
arithmetic as :meth:`estimation.Estimate.predict` in the same order, so the result is the
same bit for bit (``tests/test_planner_prediction.py``). What remains per run is the
run's own data: the gathers of its deviations and joint covariance blocks and their
products, vectorised over the points.
"""

from __future__ import annotations

import threading

import numpy as np

from estimation.model import pose_correction_jacobian
from estimation.predict import _queries, predict_on
from estimation.prior import Bridge, bridge

KEPT = 4
"""Geometries and linearisation points a cache keeps (the oldest goes first)."""


class PredictionCache:
    """Prediction at fixed query points (``feature`` (Q,) int, ``arclength`` (Q,) m,
    ``p_wobj`` (Q, 3) m, work object) for many runs' estimates."""

    def __init__(self, feature: np.ndarray, arclength: np.ndarray, p_wobj: np.ndarray) -> None:
        self.feature, self.arclength, self.p_wobj = _queries(feature, arclength, p_wobj)
        self._bridges: dict[bytes, Bridge] = {}
        self._jacobians: dict[bytes, np.ndarray] = {}
        self._lock = threading.Lock()

    @staticmethod
    def _keep(cache: dict, key: bytes, build) -> object:
        if key not in cache:
            if len(cache) >= KEPT:
                cache.pop(next(iter(cache)))
            cache[key] = build()
        return cache[key]

    def predict(self, estimate: object) -> tuple[np.ndarray, np.ndarray]:
        """Mean (Q, 6) and covariance (Q, 6, 6) of the correction at the points: what
        ``estimate.predict(feature, arclength, p_wobj)`` gives. An estimate without the
        parts needed (``problem``, ``chain``, ``joint``, ...) is asked itself."""
        try:
            problem, chain, joint = estimate.problem, estimate.chain, estimate.joint
            theta, theta_lin, deviations = estimate.theta, estimate.linearisation_point, estimate.deviations
        except AttributeError:
            return estimate.predict(self.feature, self.arclength, self.p_wobj)
        geometry = b"".join(np.ascontiguousarray(a).tobytes() for a in (
            problem.feature, problem.arclength, problem.correlation_length, chain.order))
        lin = np.ascontiguousarray(theta_lin, dtype=float).tobytes()
        with self._lock:
            br = self._keep(self._bridges, geometry,
                            lambda: bridge(problem, chain, self.feature, self.arclength))
            C = self._keep(self._jacobians, lin, lambda: _frozen(
                pose_correction_jacobian(np.asarray(theta_lin, dtype=float), self.p_wobj)))
        return predict_on(problem, joint, theta, deviations, br, C, self.p_wobj)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a
