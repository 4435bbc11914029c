"""GTSAM's eliminated Bayes net as 6x6 blocks, and substitutions with them.

The chain ordering (:mod:`estimation.graph`) makes the Bayes net, per chain position k
(a GTSAM variable holds two of them, :mod:`estimation.keys`), ``d_k | d_{k+1}, theta``:

    R_k d_k + S_next_k d_{k+1} + S_T_k theta = rhs_k,        R_T theta = rhs_T

(whitened, unit noise). All blocks are read from the Bayes net at once
(:func:`square_root_blocks`); the solution and ``H^-1 v`` (``H = R^T R``, the information of
the factorised graph) are block substitutions compiled with numba: a Python loop over the
conditionals, or GTSAM's ``optimize``/``backSubstitute`` with a ``VectorValues`` filled key
by key from Python, would cost more than the arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numba
import numpy as np

from pathcorr.errors import EstimationError

from .blocks6 import upper_solve, upper_transpose_solve
from .prior import Chain


@dataclass(frozen=True)
class SquareRootBlocks:
    """The 6x6 blocks of the Bayes net ``R x = rhs`` in chain positions.

    Conditional k: ``R[k] d_k + S_next[k] d_{k+1} + S_T[k] theta = rhs[k]``; ``R[N]``,
    ``rhs[N]`` are the pose's own. ``S_next[k]`` is 0 where position k is the last of its
    feature. Shapes: R (N + 1, 6, 6), S_next and S_T (N, 6, 6), rhs (N + 1, 6).
    """

    R: np.ndarray
    S_next: np.ndarray
    S_T: np.ndarray
    rhs: np.ndarray


@numba.njit(cache=True)
def _scatter(rows: np.ndarray, cols: np.ndarray, values: np.ndarray, R: np.ndarray,
             S_next: np.ndarray, S_T: np.ndarray, rhs: np.ndarray) -> int:
    """Scatter the entries into the blocks; returns the number outside the chain structure."""
    n = S_T.shape[0]
    stray = 0
    for e in range(rows.size):
        r = int(rows[e]) - 1
        c = int(cols[e]) - 1
        cond, key = r // 6, c // 6
        if key > n:
            rhs[cond, r % 6] = values[e]
        elif key == cond:
            R[cond, r % 6, c % 6] = values[e]
        elif key == n:
            S_T[cond, r % 6, c % 6] = values[e]
        elif key == cond + 1:
            S_next[cond, r % 6, c % 6] = values[e]
        else:
            stray += 1
    return stray


def square_root_blocks(bayes_net: gtsam.GaussianBayesNet, n_points: int) -> SquareRootBlocks:
    """Read every conditional's blocks at once from the Bayes net's sparse Jacobian.

    Rows and columns are per position (position k in rows and columns ``6k .. 6k + 5``,
    theta in ``6N .. 6N + 5``, the right-hand side last, :mod:`estimation.keys`); the rows of
    position k hold ``R_k`` and its parents ``k + 1`` (same feature) and theta. GTSAM lists
    entries 1-based and leaves out those below 1e-12 (they stay 0 here; the blocks that a
    factor across two variables or two features adds are exactly 0).
    """
    graph = gtsam.GaussianFactorGraph()
    graph.push_back(bayes_net)
    rows, cols, values = graph.sparseJacobian_()
    R = np.zeros((n_points + 1, 6, 6))
    S_next = np.zeros((n_points, 6, 6))
    S_T = np.zeros((n_points, 6, 6))
    rhs = np.zeros((n_points + 1, 6))
    stray = _scatter(rows, cols, values, R, S_next, S_T, rhs)
    if stray:
        raise EstimationError(f"GTSAM's Bayes net has {stray} entries outside the chain "
                              "structure d_k | d_k+1, theta: the graph has fill-in")
    return SquareRootBlocks(R=R, S_next=S_next, S_T=S_T, rhs=rhs)


@numba.njit(cache=True)
def _back_substitute(R: np.ndarray, S_next: np.ndarray, S_T: np.ndarray, y: np.ndarray,
                     x: np.ndarray) -> None:
    """``x = R^-1 y`` (both (N + 1, 6), chain positions then the pose), backwards."""
    n = S_T.shape[0]
    rhs = np.empty(6)
    upper_solve(R[n], y[n], x[n])
    for k in range(n - 1, -1, -1):
        rhs[:] = y[k]
        for i in range(6):
            for m in range(6):
                rhs[i] -= S_T[k, i, m] * x[n, m]
                if k + 1 < n:
                    rhs[i] -= S_next[k, i, m] * x[k + 1, m]
        upper_solve(R[k], rhs, x[k])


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
    _back_substitute(R, S_next, S_T, y, x)


def _point_order(x: np.ndarray, chain: Chain) -> tuple[np.ndarray, np.ndarray]:
    """``(theta (6,), deviations (N, 6) in point order)`` of a chain-position vector x."""
    n = chain.order.size
    return x[n], x[:n][chain.position]


def back_substitute(blocks: SquareRootBlocks, chain: Chain) -> tuple[np.ndarray, np.ndarray]:
    """The solution ``R^-1 rhs`` of the factorised graph: ``(theta (6,), deviations (N, 6))``,
    deviations in the problem's point order."""
    x = np.empty_like(blocks.rhs)
    _back_substitute(blocks.R, blocks.S_next, blocks.S_T, blocks.rhs, x)
    return _point_order(x, chain)


def information_solve(blocks: SquareRootBlocks, chain: Chain, v_theta: np.ndarray,
                      v_deviations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``H^-1 v`` with ``H = R^T R`` the information of a factorised graph (its Bayes net's
    blocks): one forward and one backward block substitution, compiled with numba.

    ``v_theta`` (6,), ``v_deviations`` (N, 6) in point order; returns the same layout.
    """
    n = chain.order.size
    v = np.empty((n + 1, 6))
    v[chain.position] = v_deviations
    v[n] = v_theta
    x = np.empty((n + 1, 6))
    _information_solve(blocks.R, blocks.S_next, blocks.S_T, v, x)
    return _point_order(x, chain)
