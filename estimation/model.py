"""The measurement model: what the work-object pose correction does at a point, and the
whitened measurement rows of each point.

The work-object pose correction ``T = (R, t)`` is parametrised by its own correction vector
``theta = [t, r]`` (m, rad; ``R = exp(r)``, the project's linear-first order), i.e.
``T = correction_pose(theta)``. It maps a nominal point ``p`` (work-object frame) to where it
actually is, ``R p + t``; the correction it causes at ``p`` is

    c(theta, p) = [R p + t - p,  r]                                          (m, rad)

(rotation about the point itself, work-object axes). ``theta`` is the Gauss-Newton
variable of ``T``: a global chart, so there is no retraction and no GTSAM Pose3 tangent
(``[w, v]``) anywhere in the estimation.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from pathcorr.errors import EstimationError
from pathcorr.geometry import correction_between, correction_pose, exp_so3, skew

from .problem import EstimationProblem
from .seam import crossing_shift


def pose_from_theta(theta: np.ndarray) -> np.ndarray:
    """Pose correction ``T`` (4, 4) of its correction vector ``theta = [t, r]`` (6,)."""
    return correction_pose(theta)


def theta_from_pose(T: np.ndarray) -> np.ndarray:
    """Correction vector ``theta = [t, log R]`` (6,) of a pose correction ``T`` (4, 4)."""
    return correction_between(np.eye(4), T)


def pose_correction(theta: np.ndarray, p_wobj: np.ndarray) -> np.ndarray:
    """Correction (N, 6) that ``T(theta)`` causes at points ``p_wobj`` (N, 3) m, wobj axes."""
    p_wobj = np.asarray(p_wobj, dtype=float)
    R = exp_so3(theta[3:])
    out = np.empty(p_wobj.shape[:-1] + (6,))
    out[..., :3] = p_wobj @ R.T + theta[:3] - p_wobj
    out[..., 3:] = theta[3:]
    return out


def pose_correction_jacobian(theta: np.ndarray, p_wobj: np.ndarray) -> np.ndarray:
    """Jacobian (N, 6, 6) of :func:`pose_correction` with respect to ``theta``.

    ``d(R p)/dr = -[R p]x J_l(r)`` with ``J_l`` the left Jacobian of SO(3) (GTSAM's
    ``SO3.ExpmapDerivative`` is the right one, ``J_l(r) = J_r(-r)``).
    """
    p_wobj = np.asarray(p_wobj, dtype=float)
    R = exp_so3(theta[3:])
    J_left = gtsam.SO3.ExpmapDerivative(-np.asarray(theta[3:], dtype=float))
    out = np.zeros(p_wobj.shape[:-1] + (6, 6))
    out[..., :3, :3] = np.eye(3)
    out[..., 3:, 3:] = np.eye(3)
    out[..., :3, 3:] = -skew(p_wobj @ R.T) @ J_left
    return out


@dataclass(frozen=True)
class Measurements:
    """Whitened measurement rows of the measured points (M of them).

    For point ``index[m]`` with ``k = rows[m]`` trained DOFs, ``W[m, :k]`` is
    ``L^-1 P blockdiag(R, R)^T`` (``R = R_wobj_train``, ``P`` selects the trained DOFs,
    ``L L^T`` their noise covariance block) and ``z[m, :k] = L^-1 P dx``; rows ``k..5`` are
    zero. The whitened residual of a work-object correction ``y`` (6,) at the point is
    ``W[m] y - z[m]``.

    Attributes:
        index: (M,) point indices with at least one trained DOF and ``valid``.
        rows: (M,) number of trained DOFs.
        W: (M, 6, 6) whitening-selection matrices (1/m, 1/rad columns).
        z: (M, 6) whitened measured corrections (dimensionless).
    """

    index: np.ndarray
    rows: np.ndarray
    W: np.ndarray
    z: np.ndarray


@dataclass(frozen=True, eq=False)
class Whitening:
    """The measurement rows of one noise model: everything of :class:`Measurements` but ``z``.

    ``W_own`` (M, 6, 6) is ``L^-1 P`` in each point's own axes; ``key`` holds the arrays it
    was made from (measured DOFs, noise covariances, training frames).
    """

    index: np.ndarray
    rows: np.ndarray
    W_own: np.ndarray
    W: np.ndarray
    key: tuple[np.ndarray, np.ndarray, np.ndarray]

    def fits(self, problem: EstimationProblem) -> bool:
        """Whether ``problem`` has the noise model these rows were made from."""
        return all(np.array_equal(a, b) for a, b in zip(
            self.key, (problem.measured, problem.cov, problem.R_wobj_train), strict=True))


def whitening(problem: EstimationProblem) -> Whitening:
    """Whitening rows of every measured point of ``problem`` (grouped by trained-DOF pattern).

    In the point's own axes (``R_wobj_train``) the rows are ``L^-1 P``; ``W`` maps a
    work-object correction ``y`` through ``blockdiag(R, R)^T`` first.
    """
    measured = problem.measured
    index = np.flatnonzero(measured.any(axis=1))
    rows = measured[index].sum(axis=1)
    W_own = np.zeros((index.size, 6, 6))
    code = measured[index] @ (1 << np.arange(6))
    for pattern in np.unique(code):
        members = np.flatnonzero(code == pattern)
        dofs = np.flatnonzero(measured[index[members[0]]])
        block = problem.cov[index[members]][:, dofs][:, :, dofs]
        try:
            L = np.linalg.cholesky(block)
        except np.linalg.LinAlgError:
            bad = members[np.linalg.eigvalsh(block).min(axis=1) <= 0.0]
            point = int(index[bad[0]]) if bad.size else int(index[members[0]])
            raise EstimationError(f"EstimationProblem.cov: trained block of point {point} is "
                                  "not positive definite") from None
        k = np.arange(dofs.size)
        W_own[members[:, None, None], k[None, :, None], dofs[None, None, :]] = np.linalg.inv(L)
    R_train_wobj = np.swapaxes(problem.R_wobj_train[index], 1, 2)
    W = np.concatenate([W_own[:, :, :3] @ R_train_wobj, W_own[:, :, 3:] @ R_train_wobj], axis=2)
    return Whitening(index, rows, W_own, W, (measured, problem.cov, problem.R_wobj_train))


def whiten_measurements(problem: EstimationProblem, rows: Whitening | None = None,
                        corrections: np.ndarray | None = None) -> Measurements:
    """The whitened measurements of ``problem`` with the rows ``rows`` of its noise model
    (:func:`whitening` of ``problem`` when None).

    With ``corrections`` (N, 6) (an iterate's full corrections, work-object axes) the seam
    points' (``problem.seam_crossing``) crossing term at them is taken off the measurement
    (:mod:`estimation.seam`), so the rows stay linear in the correction: ``z = L^-1 P (dx - q)``.
    """
    rows = whitening(problem) if rows is None else rows
    return Measurements(index=rows.index, rows=rows.rows, W=rows.W,
                        z=whitened_z(problem, rows.W_own, rows.index, corrections))


def whitened_z(problem: EstimationProblem, W_own: np.ndarray, index: np.ndarray,
               corrections: np.ndarray | None = None) -> np.ndarray:
    """``z`` (M, 6) of the points ``index`` (M,) with their rows ``W_own`` (M, 6, 6):
    ``L^-1 P dx``, less the seam crossing term at ``corrections`` (N, 6) when given
    (:func:`whiten_measurements`)."""
    dx = problem.dx[index]
    if corrections is not None and problem.seam_crossing[index].any():
        dx = dx - crossing_shift(corrections[index], problem.R_wobj_train[index],
                                 problem.seam_crossing[index])
    return np.einsum("mij,mj->mi", W_own, dx)
