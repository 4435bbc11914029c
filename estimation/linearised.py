"""The measurement rows linearised at a pose correction, and the model at an iterate.

What each Gauss-Newton step needs from :mod:`estimation.model`: the pose correction and its
Jacobian at the linearisation point (:class:`PoseLinearisation`), the whitened rows
linearised there (:func:`linearise_measurements`), the residuals and linearisation error at
an iterate (:func:`evaluate`) and the gradient that the factorised linear problem misses
(:func:`gradient_mismatch`). The per-point loops are compiled with numba: one pass each.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numba
import numpy as np

from pathcorr.geometry import exp_so3

from .model import Measurements, pose_correction, pose_correction_jacobian


@dataclass(frozen=True)
class PoseLinearisation:
    """The pose correction and its Jacobian at ``theta`` (6,), for all N points.

    ``c`` (N, 6) is :func:`pose_correction`, ``C`` (N, 6, 6) :func:`pose_correction_jacobian`;
    everything linearised at one ``theta`` (measurement rows, covariances, the linearisation
    error of later iterates) reads them from here instead of evaluating them again.
    """

    theta: np.ndarray
    c: np.ndarray
    C: np.ndarray


def linearise_pose(theta: np.ndarray, p_wobj: np.ndarray) -> PoseLinearisation:
    """:class:`PoseLinearisation` at ``theta`` (6,) of the points ``p_wobj`` (N, 3) m."""
    theta = np.array(theta, dtype=float)
    return PoseLinearisation(theta, pose_correction(theta, p_wobj), pose_correction_jacobian(theta, p_wobj))


@dataclass(frozen=True)
class LinearisedMeasurements:
    """Measurement rows linearised at ``theta0``, robust weights applied.

    Row block of point ``index[m]`` (first ``rows[m]`` rows meaningful):
    ``A_T[m] theta + A_d[m] d_i = b[m]`` in the least-squares sense, unit noise.
    """

    A_T: np.ndarray
    A_d: np.ndarray
    b: np.ndarray


@numba.njit(cache=True)
def _linearise(W: np.ndarray, z: np.ndarray, index: np.ndarray, C: np.ndarray, c: np.ndarray,
               theta0: np.ndarray, weights: np.ndarray, A_T: np.ndarray, A_d: np.ndarray,
               b: np.ndarray) -> None:
    offset = np.empty(6)
    for m in range(W.shape[0]):
        i = index[m]
        s = np.sqrt(weights[m])
        for r in range(6):
            acc = c[i, r]
            for j in range(6):
                acc -= C[i, r, j] * theta0[j]
            offset[r] = acc
        for r in range(6):
            acc = 0.0
            for j in range(6):
                A_d[m, r, j] = s * W[m, r, j]
                acc += W[m, r, j] * offset[j]
                t = 0.0
                for q in range(6):
                    t += W[m, r, q] * C[i, q, j]
                A_T[m, r, j] = s * t
            b[m, r] = s * (z[m, r] - acc)


def linearise_measurements(meas: Measurements, pose: PoseLinearisation,
                           weights: np.ndarray) -> LinearisedMeasurements:
    """Linearise the whitened measurement rows at ``pose.theta`` with per-point weights (M,).

    ``W (c(theta0) + C (theta - theta0) + d) - z`` with ``C`` the pose-correction Jacobian,
    each point's rows scaled by ``sqrt(weight)``: ``A_T = s W C``, ``A_d = s W``,
    ``b = s (z - W (c(theta0) - C theta0))`` (numba, one pass over the points).
    """
    m = meas.index.size
    A_T, A_d, b = np.empty((m, 6, 6)), np.empty((m, 6, 6)), np.empty((m, 6))
    _linearise(meas.W, meas.z, meas.index, pose.C, pose.c, pose.theta,
               np.ascontiguousarray(weights, dtype=float), A_T, A_d, b)
    return LinearisedMeasurements(A_T=A_T, A_d=A_d, b=b)


@dataclass(frozen=True)
class Evaluation:
    """The model at an iterate ``(theta, deviations)``.

    Attributes:
        c: (N, 6) :func:`pose_correction` at ``theta``.
        corrections: (N, 6) ``c + deviations``.
        residual: (M, 6) whitened residuals ``W corrections - z`` of the measured points.
        mismatch: max over the measured points of the whitened linearisation error
            ``|W (c - c(theta0) - C (theta - theta0))|`` of the rows linearised at ``theta0``.
    """

    c: np.ndarray
    corrections: np.ndarray
    residual: np.ndarray
    mismatch: float


@numba.njit(cache=True)
def _evaluate(R: np.ndarray, theta: np.ndarray, deviations: np.ndarray, p_wobj: np.ndarray,
              W: np.ndarray, z: np.ndarray, index: np.ndarray, c0: np.ndarray, C0: np.ndarray,
              theta0: np.ndarray, c: np.ndarray, corrections: np.ndarray,
              residual: np.ndarray) -> float:
    for i in range(p_wobj.shape[0]):
        for r in range(3):
            acc = theta[r] - p_wobj[i, r]
            for j in range(3):
                acc += R[r, j] * p_wobj[i, j]
            c[i, r] = acc
            c[i, r + 3] = theta[r + 3]
        for r in range(6):
            corrections[i, r] = c[i, r] + deviations[i, r]
    step = np.empty(6)
    for j in range(6):
        step[j] = theta[j] - theta0[j]
    error = np.empty(6)
    worst = 0.0
    for m in range(index.size):
        i = index[m]
        for r in range(6):
            acc = c[i, r] - c0[i, r]
            for j in range(6):
                acc -= C0[i, r, j] * step[j]
            error[r] = acc
        for r in range(6):
            res = -z[m, r]
            lin = 0.0
            for j in range(6):
                res += W[m, r, j] * corrections[i, j]
                lin += W[m, r, j] * error[j]
            residual[m, r] = res
            worst = max(worst, abs(lin))
    return worst


def evaluate(meas: Measurements, pose: PoseLinearisation, theta: np.ndarray,
             deviations: np.ndarray, p_wobj: np.ndarray) -> Evaluation:
    """:class:`Evaluation` at ``theta`` (6,), ``deviations`` (N, 6) of the points ``p_wobj``
    (N, 3) m, with the linearisation ``pose`` (numba, one pass)."""
    n = p_wobj.shape[0]
    c, corrections = np.empty((n, 6)), np.empty((n, 6))
    residual = np.empty((meas.index.size, 6))
    theta = np.ascontiguousarray(theta, dtype=float)
    mismatch = _evaluate(exp_so3(theta[3:]), theta, np.ascontiguousarray(deviations, dtype=float),
                         np.ascontiguousarray(p_wobj, dtype=float), meas.W, meas.z, meas.index,
                         pose.c, pose.C, pose.theta, c, corrections, residual)
    return Evaluation(c=c, corrections=corrections, residual=residual, mismatch=float(mismatch))


@numba.njit(cache=True)
def _gradient_mismatch(W: np.ndarray, index: np.ndarray, p_wobj: np.ndarray, R: np.ndarray,
                       J_left: np.ndarray, theta: np.ndarray, deviations: np.ndarray,
                       residual: np.ndarray, weights: np.ndarray, A_T: np.ndarray,
                       A_d: np.ndarray, b: np.ndarray, g_theta: np.ndarray,
                       g_d: np.ndarray) -> None:
    q = np.empty(3)
    B = np.empty((3, 3))
    r_true = np.empty(6)
    r_lin = np.empty(6)
    J = np.empty((6, 6))
    g_theta[:] = 0.0
    for m in range(index.size):
        i = index[m]
        s = np.sqrt(weights[m])
        for r in range(6):
            acc = -b[m, r]
            for j in range(6):
                acc += A_T[m, r, j] * theta[j] + A_d[m, r, j] * deviations[i, j]
            r_lin[r] = acc
            r_true[r] = s * residual[m, r]
        # C = [[I, B], [0, I]] with B = -[R p]x J_l (pose_correction_jacobian), J = s W C.
        for r in range(3):
            acc = 0.0
            for j in range(3):
                acc += R[r, j] * p_wobj[i, j]
            q[r] = acc
        for j in range(3):
            B[0, j] = q[2] * J_left[1, j] - q[1] * J_left[2, j]
            B[1, j] = q[0] * J_left[2, j] - q[2] * J_left[0, j]
            B[2, j] = q[1] * J_left[0, j] - q[0] * J_left[1, j]
        for r in range(6):
            for j in range(3):
                J[r, j] = s * W[m, r, j]
                acc = W[m, r, 3 + j]
                for k in range(3):
                    acc += W[m, r, k] * B[k, j]
                J[r, 3 + j] = s * acc
        for j in range(6):
            acc_T = 0.0
            acc_d = 0.0
            for r in range(6):
                acc_T += J[r, j] * r_true[r] - A_T[m, r, j] * r_lin[r]
                acc_d += A_d[m, r, j] * (r_true[r] - r_lin[r])
            g_theta[j] += acc_T
            g_d[m, j] = acc_d


def gradient_mismatch(meas: Measurements, lin: LinearisedMeasurements, p_wobj: np.ndarray,
                      theta: np.ndarray, deviations: np.ndarray, residual: np.ndarray,
                      weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gradient of the weighted measurement rows at ``(theta, deviations)`` minus the
    gradient of their linearisation ``lin`` (same weights): ``(g_theta (6,), g_d (M, 6))``.
    ``residual`` (M, 6) is :attr:`Evaluation.residual` at ``(theta, deviations)``.

    With ``s = sqrt(w)``, ``r = s residual`` and ``r_lin = A_T theta + A_d d - b``:
    ``g_theta = sum (s W C(theta))^T r - A_T^T r_lin``, ``g_d = A_d^T (r - r_lin)`` (numba,
    one pass; ``C`` is :func:`pose_correction_jacobian`). Prior and chain rows are linear, so
    this is all that separates the exact least-squares gradient from the one of the
    factorised linear problem.
    """
    theta = np.ascontiguousarray(theta, dtype=float)
    g_theta, g_d = np.empty(6), np.empty((meas.index.size, 6))
    _gradient_mismatch(meas.W, meas.index, np.ascontiguousarray(p_wobj, dtype=float),
                       exp_so3(theta[3:]), gtsam.SO3.ExpmapDerivative(-theta[3:]), theta,
                       np.ascontiguousarray(deviations, dtype=float),
                       np.ascontiguousarray(residual, dtype=float),
                       np.ascontiguousarray(weights, dtype=float), lin.A_T, lin.A_d, lin.b,
                       g_theta, g_d)
    return g_theta, g_d
