"""Corrections at points that were not measured (e.g. an application robot's own points).

Given the two neighbouring estimated deviations ``d_l``, ``d_r`` on the query's feature,
the deviation at the query is ``d(s) = k_l d_l + k_r d_r + e`` (OU bridge,
:func:`estimation.prior.bridge`), with ``e`` independent of the data, so with the joint
posterior of ``(theta, d_l, d_r)``

    mean = c(theta, p) + k_l d_l + k_r d_r
    cov  = C S_TT C^T + C S_Td + S_dT C^T + S_dd,
    S_dd = k_l^2 S_ll + k_r^2 S_rr + k_l k_r (S_lr + S_rl) + q diag(sigma^2),
    S_dT = k_l S_lT + k_r S_rT,

exact for the linear-Gaussian model (``C = dc/dtheta`` at the covariances' linearisation
point).
"""

from __future__ import annotations

import numpy as np

from pathcorr.errors import EstimationError

from .marginals import JointBlocks, correction_covariance
from .model import pose_correction, pose_correction_jacobian
from .prior import Bridge, Chain, bridge
from .problem import EstimationProblem


def _queries(feature: np.ndarray, arclength: np.ndarray,
             p_wobj: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    feature = np.atleast_1d(np.asarray(feature))
    arclength = np.atleast_1d(np.asarray(arclength, dtype=float))
    p_wobj = np.atleast_2d(np.asarray(p_wobj, dtype=float))
    q = feature.shape[0]
    if feature.ndim != 1 or arclength.shape != (q,) or p_wobj.shape != (q, 3):
        raise EstimationError(f"predict: expected feature (Q,), arclength (Q,), p_wobj (Q, 3); "
                              f"got {feature.shape}, {arclength.shape}, {p_wobj.shape}")
    if not np.issubdtype(feature.dtype, np.integer):
        raise EstimationError(f"predict: feature must be integer indices, got {feature.dtype}")
    if not (np.all(np.isfinite(arclength)) and np.all(np.isfinite(p_wobj))):
        raise EstimationError("predict: arclength and p_wobj must be finite")
    return feature.astype(np.int64), arclength, p_wobj


def predict_corrections(problem: EstimationProblem, chain: Chain, joint: JointBlocks,
                        theta: np.ndarray, theta_lin: np.ndarray, deviations: np.ndarray,
                        feature: np.ndarray,
                        arclength: np.ndarray,
                        p_wobj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (Q, 6) and covariance (Q, 6, 6) of the correction at query points.

    ``feature`` (Q,) int, ``arclength`` (Q,) m, ``p_wobj`` (Q, 3) m work-object frame;
    ``theta``, ``deviations`` and ``joint`` are an estimate's (problem's point order),
    ``theta_lin`` the linearisation point of its covariances.
    """
    feature, arclength, p_wobj = _queries(feature, arclength, p_wobj)
    return predict_on(problem, joint, theta, deviations, bridge(problem, chain, feature, arclength),
                      pose_correction_jacobian(theta_lin, p_wobj), p_wobj)


def predict_on(problem: EstimationProblem, joint: JointBlocks, theta: np.ndarray, deviations: np.ndarray,
               br: Bridge, C: np.ndarray, p_wobj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`predict_corrections` with what depends only on the query points and the
    problem's geometry given: the bridge ``br`` (:func:`estimation.prior.bridge`) and the pose
    Jacobian ``C`` (Q, 6, 6) at the covariances' linearisation point (what a caller that
    predicts at the same points for many runs keeps: :mod:`planner.prediction`)."""
    left, right = np.maximum(br.left, 0), np.maximum(br.right, 0)
    k_l, k_r = br.k_left[:, None], br.k_right[:, None]
    mean_d = k_l * deviations[left] + k_r * deviations[right]
    cross_lr = joint.d_next[left] * (k_l * k_r)[:, :, None]
    cov_d = (k_l[:, :, None] ** 2 * joint.dd[left] + k_r[:, :, None] ** 2 * joint.dd[right]
             + cross_lr + np.swapaxes(cross_lr, 1, 2)
             + br.q[:, None, None] * np.diag(problem.deviation_sigma**2))
    cov_dT = k_l[:, :, None] * joint.dT[left] + k_r[:, :, None] * joint.dT[right]
    cov = correction_covariance(C, joint.T, cov_dT, cov_d)
    return pose_correction(theta, p_wobj) + mean_d, cov
