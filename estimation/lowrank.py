"""Low-rank updates of one shared factorisation: other robust weights, failed points.

A :class:`estimation.shared.SharedFactorisation` is GTSAM's Bayes net ``H0 = R^T R`` of a
program's graph with every trained point measured at weight 1, linearised at ``theta = 0``.
A run that weights point ``m`` by ``w_m`` (0: its feature failed, no factor) has the
information ``H = H0 + U D U^T`` with ``U = [A_m^T]`` the points' unit-weight rows (k_m
columns each, on ``theta`` and ``d_m`` only) and ``D = diag(w_m - 1)`` (weights only drop, so
``D < 0``). Woodbury with ``Z = H0^-1 U`` and ``F = diag(1 / (1 - w_m)) - U^T Z``:

    H^-1 = H0^-1 + Z F^-1 Z^T

``F`` is positive definite (the eigenvalues of ``U^T H0^-1 U`` are the hat values, below 1),
factorised by Cholesky ``F = L L^T``; with ``Y = Z L^-T`` the posterior covariance is
``Sigma0 + Y Y^T``, so each joint block and each correction covariance moves by a product of
two (6, r) blocks of ``Y``. ``Z`` is computed once per point and shared factorisation (it does
not depend on the run or the weight), by block substitution on the Bayes net (numba).

Conditioning: a point whose own measurement pins it has hat values near 1 and, when it
drops out, ``F = I - U^T Z`` is small, formed by cancellation; :data:`MAX_CONDITION` bounds
the amplification of that round-off (beyond it the caller solves the run on its own,
:mod:`estimation.shared`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .bayes_net import SquareRootBlocks, _information_solve
from .marginals import JointBlocks

MAX_CONDITION = 1e8
"""Largest amplification of round-off accepted in the capacitance ``F``,
``max(1 / (1 - w)) |F^-1|`` bounded from above by ``|L^-1|_F^2``: the update then stays
within ~1e-8 relative of the run's own solve (a point measured 1e5 times more precisely than
its priors, dropping out, needs ~1e10: that run is solved on its own)."""


@numba.njit(cache=True)
def _solve_columns(R: np.ndarray, S_next: np.ndarray, S_T: np.ndarray, V: np.ndarray,
                   X: np.ndarray) -> None:
    """``X[j] = H^-1 V[j]`` for every column j (each (N + 1, 6), chain positions)."""
    for j in range(V.shape[0]):
        _information_solve(R, S_next, S_T, V[j], X[j])


def solve_columns(blocks: SquareRootBlocks, V: np.ndarray) -> np.ndarray:
    """``H0^-1`` applied to each of the columns ``V`` (c, N + 1, 6) in chain positions."""
    V = np.ascontiguousarray(V, dtype=float)
    X = np.empty_like(V)
    _solve_columns(blocks.R, blocks.S_next, blocks.S_T, V, X)
    return X


@dataclass(frozen=True)
class PointColumns:
    """The unit-weight rows of one measured point as columns of ``U`` and their ``Z = H0^-1 U``.

    ``A_T`` (k, 6) its rows on theta, ``A_d`` (k, 6) on its deviation at chain position
    ``position``; ``Z`` (k, N + 1, 6) in chain positions.
    """

    position: int
    A_T: np.ndarray
    A_d: np.ndarray
    Z: np.ndarray


def point_columns(blocks: SquareRootBlocks, position: int, A_T: np.ndarray,
                  A_d: np.ndarray) -> PointColumns:
    """:class:`PointColumns` of a point at chain ``position`` with the rows ``A_T``, ``A_d`` (k, 6)."""
    n = blocks.S_T.shape[0]
    U = np.zeros((A_T.shape[0], n + 1, 6))
    U[:, n] = A_T
    U[:, position] = A_d
    return PointColumns(position, A_T, A_d, solve_columns(blocks, U))


@numba.njit(cache=True)
def _cholesky(F: np.ndarray, L: np.ndarray) -> bool:
    """``F = L L^T`` (lower ``L``, written in place); False if ``F`` is not positive definite
    (LAPACK's call costs more than the arithmetic at this size)."""
    r = F.shape[0]
    for j in range(r):
        acc = F[j, j]
        for m in range(j):
            acc -= L[j, m] * L[j, m]
        if not acc > 0.0:
            return False
        L[j, j] = np.sqrt(acc)
        for i in range(j + 1, r):
            acc = F[i, j]
            for m in range(j):
                acc -= L[i, m] * L[j, m]
            L[i, j] = acc / L[j, j]
    return True


@numba.njit(cache=True)
def _inverse_norm2(L: np.ndarray) -> float:
    """``|L^-1|_F^2`` of a lower-triangular ``L`` (r, r), by forward substitution."""
    r = L.shape[0]
    x = np.empty(r)
    total = 0.0
    for j in range(r):
        for i in range(r):
            acc = 1.0 if i == j else 0.0
            for m in range(j, i):
                acc -= L[i, m] * x[m]
            x[i] = acc / L[i, i] if i >= j else 0.0
            total += x[i] * x[i]
    return total


@numba.njit(cache=True)
def _lower_solve(L: np.ndarray, Z: np.ndarray, Y: np.ndarray) -> None:
    """``Y = L^-1 Z`` for lower-triangular ``L`` (r, r), ``Z`` (r, c): forward substitution
    (a BLAS call of this size costs more than the arithmetic on a busy machine)."""
    r, c = Z.shape
    for i in range(r):
        for j in range(c):
            Y[i, j] = Z[i, j]
        for m in range(i):
            f = L[i, m]
            for j in range(c):
                Y[i, j] -= f * Y[m, j]
        f = 1.0 / L[i, i]
        for j in range(c):
            Y[i, j] *= f


@dataclass(frozen=True)
class Update:
    """``H0 + U D U^T`` of a set of points and weights, ready to solve and to give covariances.

    ``Z`` (r, N + 1, 6) and ``Y = Z L^-T`` (r, N + 1, 6); ``L`` (r, r) the Cholesky factor of ``F``;
    ``condition`` the bound of the round-off amplification (:data:`MAX_CONDITION`).
    """

    Z: np.ndarray
    Y: np.ndarray
    L: np.ndarray
    condition: float


def update(columns: list[PointColumns], weights: np.ndarray) -> Update | None:
    """The update of the points ``columns`` to ``weights`` (each in [0, 1)); None if ``F`` is
    not positive definite or its round-off amplification may exceed :data:`MAX_CONDITION`."""
    n = columns[0].Z.shape[1] - 1
    Z = np.concatenate([c.Z for c in columns])
    # U^T Z: the columns of U are non-zero on theta and on their own point only.
    UtZ = np.concatenate([np.einsum("ij,rj->ir", c.A_T, Z[:, n])
                          + np.einsum("ij,rj->ir", c.A_d, Z[:, c.position]) for c in columns])
    scale = np.concatenate([np.full(c.A_T.shape[0], 1.0 / (1.0 - w))
                            for c, w in zip(columns, weights, strict=True)])
    F = np.diag(scale) - 0.5 * (UtZ + UtZ.T)
    L = np.zeros_like(F)
    if not _cholesky(F, L):
        return None
    # F = diag(scale) - U^T Z forms a small F from terms of size up to max(scale): round-off
    # of ~eps max(scale) in F is amplified by |F^-1| <= |L^-1|_F^2 (an upper bound).
    amplification = float(scale.max() * _inverse_norm2(L))
    if not amplification <= MAX_CONDITION:
        return None
    # Y = Z L^-T: solve L Y^T = Z^T, columns first.
    Y = np.empty_like(Z)
    _lower_solve(L, Z.reshape(Z.shape[0], -1), Y.reshape(Z.shape[0], -1))
    return Update(Z=Z, Y=Y, L=L, condition=amplification)


def solve(blocks: SquareRootBlocks, change: Update | None, v: np.ndarray) -> np.ndarray:
    """``H^-1 v`` for ``v`` (N + 1, 6) in chain positions: ``H0^-1 v + Y (Y^T v)``."""
    x = solve_columns(blocks, v[None])[0]
    if change is not None:
        Y = change.Y.reshape(change.Y.shape[0], -1)
        x += (Y.T @ (Y @ v.ravel())).reshape(v.shape)
    return x


@numba.njit(cache=True)
def _add_blocks(Y: np.ndarray, order: np.ndarray, next_point: np.ndarray, B: np.ndarray,
                T: np.ndarray, dd: np.ndarray, dT: np.ndarray, d_next: np.ndarray, cov: np.ndarray,
                joint: bool) -> None:
    """Add ``Y_a Y_b^T`` to every block (in place; the joint blocks only if ``joint``): ``Y``
    (r, N + 1, 6) in chain positions, the blocks in point order (``order[k]`` the point at
    position k)."""
    r, n = Y.shape[0], order.size
    Yy = np.empty((6, r))
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for c in range(r):
                acc += Y[c, n, i] * Y[c, n, j]
            T[i, j] += acc
    for k in range(n):
        p = order[k]
        q = next_point[p]
        for i in range(6):
            for c in range(r):
                v = Y[c, k, i] + Y[c, n, i]
                if i < 3:
                    for m in range(3):
                        v += B[p, i, m] * Y[c, n, 3 + m]
                Yy[i, c] = v
        if not joint:
            for i in range(6):
                for j in range(i, 6):
                    a_y = 0.0
                    for c in range(r):
                        a_y += Yy[i, c] * Yy[j, c]
                    cov[p, i, j] += a_y
                    if j > i:
                        cov[p, j, i] += a_y
            continue
        for i in range(6):
            for j in range(6):
                a_dd = 0.0
                a_dT = 0.0
                a_y = 0.0
                a_n = 0.0
                for c in range(r):
                    a_dd += Y[c, k, i] * Y[c, k, j]
                    a_dT += Y[c, k, i] * Y[c, n, j]
                    a_y += Yy[i, c] * Yy[j, c]
                    if q >= 0:
                        a_n += Y[c, k, i] * Y[c, k + 1, j]
                dd[p, i, j] += a_dd
                dT[p, i, j] += a_dT
                cov[p, i, j] += a_y
                if q >= 0:
                    d_next[p, i, j] += a_n


def covariances(joint: JointBlocks, cov: np.ndarray, change: Update | None, order: np.ndarray,
                next_point: np.ndarray, B: np.ndarray,
                blocks: bool = True) -> tuple[JointBlocks | None, np.ndarray]:
    """The joint blocks and correction covariances (problem's point order) of ``H`` from those
    of ``H0`` (``joint``, ``cov``): each block plus ``Y_a Y_b^T`` (numba, one pass); without
    ``blocks`` only the correction covariances (the joint blocks returned are None).

    ``order``, ``next_point`` as in :class:`estimation.prior.Chain` (the next point on a
    feature is at the next chain position); ``B`` (N, 3, 3) the upper-right block of each
    point's pose-correction Jacobian at ``theta = 0``.
    """
    if change is None:
        return (joint if blocks else None), cov
    out = [joint.T.copy(), joint.dd.copy(), joint.dT.copy(), joint.d_next.copy()] if blocks else \
        [np.empty((6, 6)), np.empty((0, 6, 6)), np.empty((0, 6, 6)), np.empty((0, 6, 6))]
    out.append(cov.copy())
    _add_blocks(change.Y, order, next_point, np.ascontiguousarray(B), *out, blocks)
    return (JointBlocks(T=out[0], dd=out[1], dT=out[2], d_next=out[3]) if blocks else None), out[4]
