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

import gtsam
import numba
import numpy as np

from .blocks6 import mul, mul_t, upper_inverse, upper_solve, upper_transpose_solve
from .prior import Chain


@dataclass(frozen=True)
class SquareRootBlocks:
    """The 6x6 blocks of the Bayes net ``R x = rhs`` in chain positions.

    Conditional k: ``R[k] d_k + S_next[k] d_{k+1} + S_T[k] theta = rhs_k``; ``R[N]`` is the
    pose's own block. ``S_next[k]`` is 0 where position k is the last of its feature.
    """

    R: np.ndarray
    S_next: np.ndarray
    S_T: np.ndarray


@numba.njit(cache=True)
def _scatter(rows: np.ndarray, cols: np.ndarray, values: np.ndarray, R: np.ndarray,
             S_next: np.ndarray, S_T: np.ndarray) -> None:
    n = S_T.shape[0]
    for e in range(rows.size):
        r = int(rows[e]) - 1
        c = int(cols[e]) - 1
        cond, key = r // 6, c // 6
        if key > n:
            continue  # the right-hand side column
        if key == cond:
            R[cond, r % 6, c % 6] = values[e]
        elif key == n:
            S_T[cond, r % 6, c % 6] = values[e]
        elif key == cond + 1:
            S_next[cond, r % 6, c % 6] = values[e]


def square_root_blocks(bayes_net: gtsam.GaussianBayesNet, n_points: int) -> SquareRootBlocks:
    """Read every conditional's blocks at once from the Bayes net's sparse Jacobian.

    Conditional k has frontal key k and parents ``k + 1`` (same feature) and N (theta);
    GTSAM lists entries 1-based and leaves out those below 1e-12 (they stay 0 here).
    """
    graph = gtsam.GaussianFactorGraph()
    graph.push_back(bayes_net)
    rows, cols, values = graph.sparseJacobian_()
    R = np.zeros((n_points + 1, 6, 6))
    S_next = np.zeros((n_points, 6, 6))
    S_T = np.zeros((n_points, 6, 6))
    _scatter(rows, cols, values, R, S_next, S_T)
    return SquareRootBlocks(R=R, S_next=S_next, S_T=S_T)


@numba.njit(cache=True, fastmath={"reassoc", "contract"})
def _backward_sweep(R: np.ndarray, S_next: np.ndarray, S_T: np.ndarray, linked: np.ndarray,
                    cov_TT: np.ndarray, cov_dd: np.ndarray, cov_dT: np.ndarray,
                    cov_dn: np.ndarray) -> None:
    n = S_T.shape[0]
    R_inv = np.empty((6, 6))
    G_n = np.empty((6, 6))
    G_T = np.empty((6, 6))
    dd = np.empty((6, 6))
    upper_inverse(R[n], R_inv)
    mul_t(cov_TT, R_inv, R_inv)
    for k in range(n - 1, -1, -1):
        upper_inverse(R[k], R_inv)
        G_T[:] = 0.0
        mul(G_T, R_inv, S_T[k], -1.0)
        dd[:] = 0.0
        mul_t(dd, R_inv, R_inv)
        if linked[k]:
            G_n[:] = 0.0
            mul(G_n, R_inv, S_next[k], -1.0)
            mul(cov_dn[k], G_n, cov_dd[k + 1], 1.0)
            mul_t(cov_dn[k], G_T, cov_dT[k + 1])
            mul(cov_dT[k], G_n, cov_dT[k + 1], 1.0)
            mul_t(dd, cov_dn[k], G_n)
        mul(cov_dT[k], G_T, cov_TT, 1.0)
        mul_t(dd, cov_dT[k], G_T)
        for i in range(6):
            for j in range(6):
                cov_dd[k, i, j] = 0.5 * (dd[i, j] + dd[j, i])


@numba.njit(cache=True)
def _information_solve(R: np.ndarray, S_next: np.ndarray, S_T: np.ndarray, v: np.ndarray,
                       x: np.ndarray) -> None:
    n = S_T.shape[0]
    y = np.empty((n + 1, 6))
    rhs = np.empty(6)
    # R^T y = v, in elimination order: block row k of R^T holds R_k^T and S_next_{k-1}^T,
    # the pose's row every S_T_k^T.
    for k in range(n):
        rhs[:] = v[k]
        if k > 0:
            for i in range(6):
                for m in range(6):
                    rhs[i] -= S_next[k - 1, m, i] * y[k - 1, m]
        upper_transpose_solve(R[k], rhs, y[k])
    rhs[:] = v[n]
    for k in range(n):
        for i in range(6):
            for m in range(6):
                rhs[i] -= S_T[k, m, i] * y[k, m]
    upper_transpose_solve(R[n], rhs, y[n])
    # R x = y, backwards.
    upper_solve(R[n], y[n], x[n])
    for k in range(n - 1, -1, -1):
        rhs[:] = y[k]
        for i in range(6):
            for m in range(6):
                rhs[i] -= S_T[k, i, m] * x[n, m]
                if k + 1 < n:
                    rhs[i] -= S_next[k, i, m] * x[k + 1, m]
        upper_solve(R[k], rhs, x[k])


def information_solve(blocks: SquareRootBlocks, chain: Chain, v_theta: np.ndarray,
                      v_deviations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``H^-1 v`` with ``H = R^T R`` the information of a factorised graph (its Bayes net's
    blocks): one forward and one backward block substitution, compiled with numba.

    ``v_theta`` (6,), ``v_deviations`` (N, 6) in point order; returns the same layout.
    """
    n = chain.order.size
    v = np.empty((n + 1, 6))
    v[chain.key] = v_deviations
    v[n] = v_theta
    x = np.empty((n + 1, 6))
    _information_solve(blocks.R, blocks.S_next, blocks.S_T, v, x)
    return x[n], x[:n][chain.key]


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


def joint_blocks(blocks: SquareRootBlocks, chain: Chain) -> JointBlocks:
    """Selected inverse of the square-root information of one solve."""
    n = chain.order.size
    cov_TT = np.zeros((6, 6))
    cov_dd = np.zeros((n, 6, 6))
    cov_dT = np.zeros((n, 6, 6))
    cov_dn = np.zeros((n, 6, 6))
    linked = chain.next_point[chain.order] >= 0
    _backward_sweep(blocks.R, blocks.S_next, blocks.S_T, linked, cov_TT, cov_dd, cov_dT, cov_dn)
    key = chain.key
    return JointBlocks(T=0.5 * (cov_TT + cov_TT.T), dd=cov_dd[key], dT=cov_dT[key],
                       d_next=cov_dn[key])


def correction_covariance(C: np.ndarray, cov_T: np.ndarray, cov_dT: np.ndarray,
                          cov_dd: np.ndarray) -> np.ndarray:
    """Covariance (..., 6, 6) of ``y = c(theta, p) + d`` linearised, ``C`` = dc/dtheta (..., 6, 6).

    ``cov_T`` (6, 6) of theta, ``cov_dT`` (..., 6, 6) = cov(d, theta), ``cov_dd`` (..., 6, 6).
    """
    cross = C @ np.swapaxes(cov_dT, -1, -2)
    cov = C @ cov_T @ np.swapaxes(C, -1, -2) + cross + np.swapaxes(cross, -1, -2) + cov_dd
    return 0.5 * (cov + np.swapaxes(cov, -1, -2))
