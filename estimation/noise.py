"""Noise of a per-point correction, and the accuracy a robot can expect from a correction.

Units: m, rad, s; DOF order ``[x, y, z, rx, ry, rz]`` in the axes the point's DOFs are
trained in (work-object axes or its training frame, see ``EstimationProblem.R_wobj_train``).
"""

from __future__ import annotations

import numpy as np

from pathcorr.errors import EstimationError


def measurement_covariance(J: np.ndarray, sigma_s: np.ndarray, repeatability: float,
                           speed: float, jitter: float, direction: np.ndarray,
                           dof_idx: np.ndarray) -> np.ndarray:
    """Noise covariance (6, 6) of a per-point correction ``dx`` (paper eq. 8).

    ``J Sigma_s J^T`` (sensor noise through the pseudo-inverse) plus the measurement
    robot's repeatability (isotropic translation, 1-sigma ``repeatability`` m, on the
    trained translational DOFs) plus the trigger timing error: the sensor fires up to
    ``jitter`` (1-sigma, s) off the reported pose while the robot moves at ``speed``
    (m/s) along ``direction``, a displacement ``speed * jitter`` (m, 1-sigma) along the
    motion projected on the trained translational DOFs. Rotation of the robot's
    repeatability is not modelled. Untrained rows and columns are 0.

    Args:
        J: (k, m) pseudo-inverse of the sensitivity, trained DOFs (m or rad) per sensor
            value (the sensor's units).
        sigma_s: (m,) 1-sigma of each sensor value, or an (m, m) covariance.
        repeatability: m, 1-sigma translational repeatability of the measuring robot.
        speed: m/s, path speed at the trigger.
        jitter: s, 1-sigma trigger timing error.
        direction: (3,) unit motion direction, in the axes of the DOFs (work-object axes,
            or the point's training frame when ``J`` corrects in it).
        dof_idx: (k,) indices of the trained DOFs in ``[x, y, z, rx, ry, rz]`` (J's rows).
    """
    J = np.atleast_2d(np.asarray(J, dtype=float))
    dof_idx = np.asarray(dof_idx, dtype=np.int64)
    k, m = J.shape
    if dof_idx.shape != (k,) or np.any((dof_idx < 0) | (dof_idx > 5)) \
            or np.unique(dof_idx).size != k:
        raise EstimationError(f"measurement_covariance: dof_idx must be ({k},) distinct "
                              f"indices in 0..5 (one per row of J), got {dof_idx.tolist()}")
    sigma_s = np.asarray(sigma_s, dtype=float)
    if sigma_s.shape == (m,):
        cov_s = np.diag(sigma_s**2)
    elif sigma_s.shape == (m, m):
        if not np.allclose(sigma_s, sigma_s.T, rtol=1e-9, atol=0.0):
            raise EstimationError("measurement_covariance: sigma_s (m, m) must be symmetric")
        cov_s = sigma_s
    else:
        raise EstimationError(f"measurement_covariance: sigma_s must be ({m},) 1-sigmas or an "
                              f"({m}, {m}) covariance, got shape {sigma_s.shape}")
    direction = np.asarray(direction, dtype=float)
    if direction.shape != (3,) or abs(np.linalg.norm(direction) - 1.0) > 1e-6:
        raise EstimationError(f"measurement_covariance: direction must be a (3,) unit vector, "
                              f"got {direction.tolist()}")
    for name, value in (("repeatability", repeatability), ("speed", speed),
                        ("jitter", jitter)):
        if not (np.isfinite(value) and value >= 0.0):
            raise EstimationError(f"measurement_covariance: {name} must be finite and >= 0, "
                                  f"got {value!r}")
    cov_k = J @ cov_s @ J.T
    trans = dof_idx < 3
    u = direction[dof_idx[trans]]
    cov_k[np.ix_(trans, trans)] += (repeatability**2 * np.eye(int(trans.sum()))
                                    + (speed * jitter) ** 2 * np.outer(u, u))
    cov = np.zeros((6, 6))
    cov[np.ix_(dof_idx, dof_idx)] = 0.5 * (cov_k + cov_k.T)
    return cov


def predicted_sigma(cov: np.ndarray, robot_sigma: float) -> np.ndarray:
    """Predicted 1-sigma translation error (m) of a correction handed to a robot.

    ``sqrt(trace(cov[:3, :3]) / 3 + robot_sigma^2)``: the RMS over the three axes of the
    correction's own uncertainty plus the robot's isotropic 1-sigma ``robot_sigma`` (m) at
    the point (repeatability for the measuring robot, absolute accuracy for others).
    ``cov`` (..., 6, 6) gives (...).
    """
    cov = np.asarray(cov, dtype=float)
    if cov.shape[-2:] != (6, 6):
        raise EstimationError(f"predicted_sigma: cov must be (..., 6, 6), got {cov.shape}")
    if not (np.isfinite(robot_sigma) and robot_sigma >= 0.0):
        raise EstimationError(f"predicted_sigma: robot_sigma must be >= 0, got {robot_sigma!r}")
    return np.sqrt(np.trace(cov[..., :3, :3], axis1=-2, axis2=-1) / 3.0 + robot_sigma**2)
