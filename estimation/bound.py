"""The Bayesian Cramer-Rao bound, from a dense information matrix (independent of GTSAM).

For the linear-Gaussian model (no robust loss, ``c(theta, p)`` linearised at ``theta0``)
the posterior covariance is the Bayesian Cramer-Rao bound. It is assembled here directly
from the model equations, not through the chain factors or GTSAM: the deviation prior is
the inverse of the dense OU kernel ``sigma_c^2 exp(-|s_i - s_j| / L)`` of each feature, the
measurement information is ``H^T C^-1 H`` with ``H = P blockdiag(R, R)^T [dc/dtheta, I]``
(``R = R_wobj_train``), and the inverse is dense numpy. Memory and time are O(N^2) /
O(N^3): meant for N up to a few hundred.

Variable order of the dense system: ``[theta (6), d_0 (6), ..., d_{N-1} (6)]``.
"""

from __future__ import annotations

import numpy as np

from .model import pose_correction, pose_correction_jacobian, theta_from_pose
from .prior import ou_correlation
from .problem import EstimationProblem


def dense_information(problem: EstimationProblem,
                      theta0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Information matrix and vector ``(Lambda, eta)`` linearised at ``theta0`` (6,).

    The linear-Gaussian posterior mean is ``solve(Lambda, eta)`` and its covariance
    ``inv(Lambda)`` (variable order in the module docstring).
    """
    n = problem.n_points
    dim = 6 * (n + 1)
    info = np.zeros((dim, dim))
    eta = np.zeros(dim)
    info[:6, :6] = np.diag(problem.placement_sigma**-2.0)
    for f in np.unique(problem.feature):
        idx = np.flatnonzero(problem.feature == f)
        kernel_inv = np.linalg.inv(ou_correlation(problem.arclength[idx], problem.arclength[idx],
                                                  float(problem.length_of(f))))
        for c in range(6):
            cols = 6 + 6 * idx + c
            info[np.ix_(cols, cols)] += kernel_inv / problem.deviation_sigma[c] ** 2
    C = pose_correction_jacobian(theta0, problem.p_wobj)
    offset = pose_correction(theta0, problem.p_wobj) - C @ theta0
    for i in np.flatnonzero(problem.measured.any(axis=1)):
        dofs = np.flatnonzero(problem.measured[i])
        cols = np.r_[0:6, 6 + 6 * i:12 + 6 * i]
        to_train = np.kron(np.eye(2), problem.R_wobj_train[i].T)
        H = (to_train @ np.hstack([C[i], np.eye(6)]))[dofs]
        offset_i = (to_train @ offset[i])[dofs]
        noise_inv = np.linalg.inv(problem.cov[i][np.ix_(dofs, dofs)])
        info[np.ix_(cols, cols)] += H.T @ noise_inv @ H
        eta[cols] += H.T @ noise_inv @ (problem.dx[i, dofs] - offset_i)
    return info, eta


def dense_correction_covariance(problem: EstimationProblem, theta0: np.ndarray,
                                cov_full: np.ndarray) -> np.ndarray:
    """Per-point covariance (N, 6, 6) of ``c(theta, p_i) + d_i`` from a dense covariance."""
    n = problem.n_points
    C = pose_correction_jacobian(theta0, problem.p_wobj)
    out = np.empty((n, 6, 6))
    for i in range(n):
        cols = np.r_[0:6, 6 + 6 * i:12 + 6 * i]
        Psi = np.hstack([C[i], np.eye(6)])
        out[i] = Psi @ cov_full[np.ix_(cols, cols)] @ Psi.T
    return out


def bound(problem: EstimationProblem, T: np.ndarray | None = None) -> np.ndarray:
    """Bayesian Cramer-Rao bound (N, 6, 6) of the corrections ``c(T, p_i) + d_i``.

    Linearised at the pose correction ``T`` (4, 4), default the prior mean (identity).
    Depends only on the geometry, masks, noise and priors, not on the measured values.
    """
    theta0 = np.zeros(6) if T is None else theta_from_pose(T)
    info, _ = dense_information(problem, theta0)
    return dense_correction_covariance(problem, theta0, np.linalg.inv(info))
