"""6x6 block kernels compiled with numba: products, triangular inverses and solves, Cholesky.

The solves and the Cholesky factor also work on a block's leading ``n x n`` part (``n`` <= 6,
a point's trained DOFs).

The estimation's per-point work is on 6x6 blocks (square-root information, covariances,
whitened rows); a Python or numpy call per block costs more than the arithmetic, so the
sweeps that loop over blocks (:mod:`estimation.marginals`, :mod:`estimation.predictive`)
are compiled and share these kernels. Each writes into an output argument.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, fastmath={"reassoc", "contract"})
def mul(out: np.ndarray, a: np.ndarray, b: np.ndarray, scale: float) -> None:
    """``out += scale * a @ b`` for 6x6 blocks."""
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for m in range(6):
                acc += a[i, m] * b[m, j]
            out[i, j] += scale * acc


@numba.njit(cache=True, fastmath={"reassoc", "contract"})
def mul_t(out: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
    """``out += a @ b.T`` for 6x6 blocks."""
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for m in range(6):
                acc += a[i, m] * b[j, m]
            out[i, j] += acc


@numba.njit(cache=True, fastmath={"reassoc", "contract"})
def upper_mul(out: np.ndarray, U: np.ndarray, b: np.ndarray, scale: float) -> None:
    """``out = scale * U @ b`` for an upper-triangular 6x6 ``U`` (its zeros skipped)."""
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for m in range(i, 6):
                acc += U[i, m] * b[m, j]
            out[i, j] = scale * acc


@numba.njit(cache=True, fastmath={"reassoc", "contract"})
def upper_gram(out: np.ndarray, U: np.ndarray) -> None:
    """Upper triangle (``j >= i``) of ``U @ U.T`` for an upper-triangular 6x6 ``U``."""
    for i in range(6):
        for j in range(i, 6):
            acc = 0.0
            for m in range(j, 6):
                acc += U[i, m] * U[j, m]
            out[i, j] = acc


@numba.njit(cache=True, fastmath={"reassoc", "contract"})
def mul_t_upper(out: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
    """``out += a @ b.T`` on the upper triangle only (``j >= i``): for sums known to be
    symmetric, mirrored once at the end."""
    for i in range(6):
        for j in range(i, 6):
            acc = 0.0
            for m in range(6):
                acc += a[i, m] * b[j, m]
            out[i, j] += acc


@numba.njit(cache=True, fastmath={"reassoc", "contract"})
def upper_inverse(R: np.ndarray, inv: np.ndarray) -> None:
    """Inverse of an upper-triangular 6x6 block by back substitution, into ``inv``."""
    inv[:] = 0.0
    for j in range(6):
        for i in range(j, -1, -1):
            acc = 1.0 if i == j else 0.0
            for m in range(i + 1, j + 1):
                acc -= R[i, m] * inv[m, j]
            inv[i, j] = acc / R[i, i]


@numba.njit(cache=True)
def upper_solve(R: np.ndarray, b: np.ndarray, out: np.ndarray, n: int = 6) -> None:
    """``out = R^-1 b`` for an upper-triangular ``R``: its leading ``n x n`` block."""
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for m in range(i + 1, n):
            acc -= R[i, m] * out[m]
        out[i] = acc / R[i, i]


@numba.njit(cache=True)
def upper_transpose_solve(R: np.ndarray, b: np.ndarray, out: np.ndarray, n: int = 6) -> None:
    """``out = R^-T b`` for an upper-triangular ``R``: its leading ``n x n`` block."""
    for i in range(n):
        acc = b[i]
        for m in range(i):
            acc -= R[m, i] * out[m]
        out[i] = acc / R[i, i]


@numba.njit(cache=True)
def upper_cholesky(A: np.ndarray, U: np.ndarray, n: int = 6) -> None:
    """Upper Cholesky factor ``U`` (``A = U^T U``) of a symmetric positive definite ``A``:
    its leading ``n x n`` block."""
    for j in range(n):
        acc = A[j, j]
        for m in range(j):
            acc -= U[m, j] * U[m, j]
        U[j, j] = np.sqrt(acc)
        for i in range(j + 1, n):
            acc = A[j, i]
            for m in range(j):
                acc -= U[m, j] * U[m, i]
            U[j, i] = acc / U[j, j]


@numba.njit(cache=True)
def cholesky_solve(U: np.ndarray, b: np.ndarray, y: np.ndarray, out: np.ndarray,
                   n: int = 6) -> None:
    """``out = (U^T U)^-1 b`` by two substitutions (``y`` is scratch), leading ``n x n``."""
    upper_transpose_solve(U, b, y, n)
    upper_solve(U, y, out, n)
