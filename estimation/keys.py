"""GTSAM's variables of the estimation: two chain positions per variable, the pose last.

The deviations ``d`` (6,) of the points at chain positions ``2g`` and ``2g + 1``
(:attr:`estimation.prior.Chain.position`) form GTSAM variable ``g`` (12,), ``[d_2g, d_2g+1]``;
the last one holds a single position (6,) when N is odd. The pose correction vector
``theta`` (6,) is the variable after them, :func:`pose_key`. Eliminating a variable of two
positions is eliminating the two in order (the same Cholesky factor), so the Bayes net's
sparse Jacobian has the same layout as with one position per variable: position ``p`` in
columns ``6p .. 6p + 5``, ``theta`` in ``6N .. 6N + 5`` (:mod:`estimation.bayes_net`); GTSAM
only meets half as many variables and factors.
"""

from __future__ import annotations

import gtsam
import numpy as np

UNIT = {m: gtsam.noiseModel.Unit.Create(m) for m in range(1, 25)}
"""Unit noise models by dimension: every factor is whitened."""


def variable_of(position: np.ndarray | int) -> np.ndarray | int:
    """GTSAM variable of chain position(s) ``position``."""
    return position // 2


def pose_key(n_points: int) -> int:
    """GTSAM variable of ``theta``: after the ``ceil(N / 2)`` deviation variables."""
    return (n_points + 1) // 2


def variable_dim(key: np.ndarray | int, n_points: int) -> np.ndarray:
    """Dimension of deviation variable(s) ``key`` (12, or 6 for a last single position)."""
    return np.where(2 * np.asarray(key) + 1 < n_points, 12, 6)


def embed(A: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Rows ``A`` (L, r, 6) on the deviations of the chain positions ``position`` (L,) as rows
    (L, r, 12) on their variables (a last single-position variable uses the first 6 columns,
    :func:`variable_dim`)."""
    out = np.zeros(A.shape[:2] + (12,))
    for offset in (0, 1):
        sel = position % 2 == offset
        out[sel, :, 6 * offset:6 * offset + 6] = A[sel]
    return out
