"""Leave-one-out (predictive) residuals of the measured points: the outlier statistic.

A point whose measurement is precise compared to its priors pins its own estimate, so its
posterior residual stays small even when the measurement is wrong. The statistic that sees
it compares the measurement with what all *other* points predict. With the point's
whitening rows ``W`` (6, 6; unused rows 0), its posterior correction covariance ``C``, its
robust weight ``w`` and whitened residual ``r``, the hat block is ``M = w W C W^T``; with
``A = I - M`` the predictive residual ``e = A^-1 r`` has covariance
``V = I + M A^-1 / w = I + (A^-1 - I) / w`` (unit whitened noise), and the norm is
``sqrt(e^T V^-1 e)``; for ``w = 1`` it is ``sqrt(r^T A^-1 r)``. The eigenvalues of ``M`` lie
in [0, 1), so ``A`` is symmetric positive definite, and since ``V = A^-1 (I + (w - 1) A) / w``
with commuting factors, ``e^T V^-1 e = w r^T K^-1 r`` with ``K = A + (w - 1) A^2 =
w I + (1 - 2 w) M - (1 - w) M^2`` (formed from ``M``: no cancellation for small ``w``),
positive definite for ``w`` in (0, 1]: one Cholesky factorisation per point, of the size of its
trained DOFs (the unused rows give ``A = I`` there), compiled with numba (numpy's batched
6x6 solves cost several times more at N = 500).
"""

from __future__ import annotations

import numba
import numpy as np

from .blocks6 import cholesky_solve, upper_cholesky
from .model import Measurements


@numba.njit(cache=True)
def _predictive_norms(W: np.ndarray, cov: np.ndarray, index: np.ndarray, rows: np.ndarray,
                      weights: np.ndarray, residual: np.ndarray, out: np.ndarray) -> None:
    WC = np.empty((6, 6))
    M = np.empty((6, 6))
    K = np.empty((6, 6))
    U = np.empty((6, 6))
    scratch = np.empty(6)
    y = np.empty(6)
    for p in range(W.shape[0]):
        k = rows[p]  # the trained rows; the others are 0 and add nothing
        w = weights[p]
        C = cov[index[p]]
        for i in range(k):
            for j in range(6):
                acc = 0.0
                for m in range(6):
                    acc += W[p, i, m] * C[m, j]
                WC[i, j] = acc
        for i in range(k):
            for j in range(i + 1):
                acc = 0.0
                for m in range(6):
                    acc += WC[i, m] * W[p, j, m]
                M[i, j] = M[j, i] = w * acc
        for i in range(k):
            for j in range(i + 1):
                acc = 0.0
                for m in range(k):
                    acc += M[i, m] * M[m, j]
                K[i, j] = K[j, i] = ((w if i == j else 0.0) + (1.0 - 2.0 * w) * M[i, j]
                                     - (1.0 - w) * acc)
        upper_cholesky(K, U, k)
        cholesky_solve(U, residual[p], scratch, y, k)
        acc = 0.0
        for i in range(k):
            acc += residual[p, i] * y[i]
        out[p] = np.sqrt(max(w * acc, 0.0))


def predictive_norm(meas: Measurements, residual: np.ndarray, weights: np.ndarray,
                    cov: np.ndarray) -> np.ndarray:
    """Predictive residual norm (M,) of each measured point (see the module docstring).

    Args:
        meas: the whitened measurement rows (M points).
        residual: (M, 6) whitened residuals of the estimate at the measured points.
        weights: (M,) robust weights in (0, 1] of the solve that gave ``cov``.
        cov: (N, 6, 6) posterior correction covariances of all points (m, rad).
    """
    out = np.empty(meas.index.size)
    _predictive_norms(np.ascontiguousarray(meas.W), np.ascontiguousarray(cov), meas.index,
                      np.ascontiguousarray(meas.rows, dtype=np.int64),
                      np.ascontiguousarray(weights, dtype=float),
                      np.ascontiguousarray(residual, dtype=float), out)
    return out
