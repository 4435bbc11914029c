"""Joint marginal covariances from GTSAM's eliminated Bayes net (selected inversion).

GTSAM's ``Marginals`` re-eliminates the graph and answers one key (set) per call: all
N point marginals cost more than the whole estimate and the neighbour-pair blocks that
prediction needs cost seconds (see docs/estimation.md). The Bayes net of the chain ordering is
``d_k | d_{k+1}, theta`` (Gaussian, ``R d_k + S_n d_{k+1} + S_T theta = rhs + e``), so
with ``G_n = -R^-1 S_n``, ``G_T = -R^-1 S_T``, ``Q = R^-1 R^-T`` the blocks follow by
one backward sweep from ``Sigma_TT = R_T^-1 R_T^-T``:

    Sigma_{k,k+1} = G_n Sigma_{k+1,k+1} + G_T Sigma_{T,k+1}
    Sigma_{k,T}   = G_n Sigma_{k+1,T}   + G_T Sigma_TT
    Sigma_{k,k}   = Q + Sigma_{k,k+1} G_n^T + Sigma_{k,T} G_T^T

(terms with ``G_n`` vanish at the end of a feature). The sweep (with the triangular
inverses) is compiled with numba: a Python loop over 6x6 blocks would cost more than the
GTSAM solve.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .bayes_net import SquareRootBlocks
from .blocks6 import mul, mul_t, mul_t_upper, upper_gram, upper_inverse, upper_mul
from .prior import Chain


@numba.njit(cache=True)
def _mirror(upper: np.ndarray, out: np.ndarray) -> None:
    """``out`` = the symmetric 6x6 block whose upper triangle is ``upper``'s."""
    for i in range(6):
        for j in range(i, 6):
            out[i, j] = out[j, i] = upper[i, j]


@numba.njit(cache=True, fastmath={"reassoc", "contract"})
def _correction_upper(B: np.ndarray, cov_TT: np.ndarray, cov_dT: np.ndarray, cov_dd: np.ndarray,
                      U: np.ndarray, out: np.ndarray) -> None:
    """Upper triangle of ``cov(C theta + d)`` for ``C = [[I, B], [0, I]]`` (B 3x3): with
    ``C = I + E``, ``U = C Sigma_TT + Sigma_dT`` and ``cov = U + U E^T + Sigma_Td +
    E Sigma_Td + Sigma_dd``; ``U`` is scratch."""
    for i in range(6):
        for j in range(6):
            acc = cov_TT[i, j] + cov_dT[i, j]
            if i < 3:
                for m in range(3):
                    acc += B[i, m] * cov_TT[3 + m, j]
            U[i, j] = acc
    for i in range(6):
        for j in range(i, 6):
            acc = U[i, j] + cov_dT[j, i] + cov_dd[i, j]
            if j < 3:
                for m in range(3):
                    acc += U[i, 3 + m] * B[j, m]
            if i < 3:
                for m in range(3):
                    acc += B[i, m] * cov_dT[j, 3 + m]
            out[i, j] = acc


@numba.njit(cache=True, fastmath={"reassoc", "contract"})
def _backward_sweep(R: np.ndarray, S_next: np.ndarray, S_T: np.ndarray, linked: np.ndarray,
                    order: np.ndarray, B: np.ndarray, cov_TT: np.ndarray, cov_dd: np.ndarray,
                    cov_dT: np.ndarray, cov_dn: np.ndarray, cov_y: np.ndarray) -> None:
    """The sweep over chain positions k (blocks of ``R``, ``S_next``, ``S_T``); the blocks of
    position k are written to the point ``order[k]``, with its correction covariance
    (:func:`_correction_upper`, ``B`` in point order). Symmetric blocks are accumulated on
    their upper triangle and mirrored."""
    n = S_T.shape[0]
    R_inv = np.empty((6, 6))
    G_n = np.empty((6, 6))
    G_T = np.empty((6, 6))
    dd = np.empty((6, 6))
    upper_inverse(R[n], R_inv)
    upper_gram(dd, R_inv)
    _mirror(dd, cov_TT)
    for k in range(n - 1, -1, -1):
        p = order[k]
        upper_inverse(R[k], R_inv)
        upper_mul(G_T, R_inv, S_T[k], -1.0)
        upper_gram(dd, R_inv)
        if linked[k]:
            q = order[k + 1]
            upper_mul(G_n, R_inv, S_next[k], -1.0)
            mul(cov_dn[p], G_n, cov_dd[q], 1.0)
            mul_t(cov_dn[p], G_T, cov_dT[q])
            mul(cov_dT[p], G_n, cov_dT[q], 1.0)
            mul_t_upper(dd, cov_dn[p], G_n)
        mul(cov_dT[p], G_T, cov_TT, 1.0)
        mul_t_upper(dd, cov_dT[p], G_T)
        _mirror(dd, cov_dd[p])
        _correction_upper(B[p], cov_TT, cov_dT[p], cov_dd[p], G_T, dd)  # scratch reused
        _mirror(dd, cov_y[p])


@dataclass(frozen=True)
class JointBlocks:
    """The blocks of the joint posterior covariance that corrections and prediction need.

    Attributes (problem's point order; m, rad units of ``[x, y, z, rx, ry, rz]`` / ``[t, r]``):
        T: (6, 6) covariance of the pose correction vector ``theta``.
        dd: (N, 6, 6) covariance of each deviation ``d_i``.
        dT: (N, 6, 6) cross covariance ``cov(d_i, theta)``.
        d_next: (N, 6, 6) ``cov(d_i, d_next(i))`` with the next point on the feature
            (:attr:`Chain.next_point`), 0 for the last point of a feature.
    """

    T: np.ndarray
    dd: np.ndarray
    dT: np.ndarray
    d_next: np.ndarray


def posterior_covariances(blocks: SquareRootBlocks, chain: Chain,
                          C: np.ndarray) -> tuple[JointBlocks, np.ndarray]:
    """Selected inverse of the square-root information of one solve, and the correction
    covariance (N, 6, 6) of every point (:func:`correction_covariance`, in the same sweep).

    ``C`` (N, 6, 6) is the pose-correction Jacobian of the points (problem's point order) at
    the solve's linearisation point; it has the form ``[[I, B], [0, I]]``
    (:func:`estimation.model.pose_correction_jacobian`), of which only ``B`` is read.
    """
    n = chain.order.size
    cov_TT = np.empty((6, 6))
    cov_dd = np.empty((n, 6, 6))
    cov_dT = np.zeros((n, 6, 6))
    cov_dn = np.zeros((n, 6, 6))
    cov_y = np.empty((n, 6, 6))
    linked = chain.next_point[chain.order] >= 0
    _backward_sweep(blocks.R, blocks.S_next, blocks.S_T, linked, chain.order,
                    np.ascontiguousarray(C[:, :3, 3:], dtype=float), cov_TT, cov_dd, cov_dT, cov_dn,
                    cov_y)
    return JointBlocks(T=cov_TT, dd=cov_dd, dT=cov_dT, d_next=cov_dn), cov_y


def correction_covariance(C: np.ndarray, cov_T: np.ndarray, cov_dT: np.ndarray,
                          cov_dd: np.ndarray) -> np.ndarray:
    """Covariance (..., 6, 6) of ``y = c(theta, p) + d`` linearised, ``C`` = dc/dtheta (..., 6, 6).

    ``cov_T`` (6, 6) of theta, ``cov_dT`` (..., 6, 6) = cov(d, theta), ``cov_dd`` (..., 6, 6).
    """
    cross = C @ np.swapaxes(cov_dT, -1, -2)
    cov = C @ cov_T @ np.swapaxes(C, -1, -2) + cross + np.swapaxes(cross, -1, -2) + cov_dd
    return 0.5 * (cov + np.swapaxes(cov, -1, -2))
