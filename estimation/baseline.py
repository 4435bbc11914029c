"""Baseline: the same linearised problem solved by scipy sparse normal equations.

Not the estimator (GTSAM is, :func:`estimation.estimate`): this is the floor that the
benchmark compares against and a test oracle for one Gauss-Newton step. It stacks the very
same whitened rows as the GTSAM graph (:mod:`estimation.model`, :mod:`estimation.prior`)
into one sparse Jacobian ``A`` (columns: deviations in chain positions, then ``theta``) and
solves ``A^T A x = A^T b`` with ``scipy.sparse.linalg.spsolve``. Mean only, no marginals.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from .linearised import linearise_measurements, linearise_pose
from .model import Measurements
from .prior import Chain, chain_rows
from .problem import EstimationProblem


def _blocks(row0: int, keys_a: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, ...]:
    """COO triplets of row blocks A (B, r, 6) at consecutive rows on variable ``keys_a``."""
    n_blocks, r, _ = A.shape
    rows = row0 + np.arange(n_blocks * r).reshape(n_blocks, r, 1).repeat(6, axis=2)
    cols = (6 * keys_a[:, None, None] + np.arange(6)[None, None, :]).repeat(r, axis=1)
    return rows.ravel(), cols.ravel(), A.ravel()


def sparse_step(problem: EstimationProblem, chain: Chain, meas: Measurements,
                theta0: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One Gauss-Newton step at ``theta0``: returns ``theta`` (6,), deviations (N, 6)."""
    n = problem.n_points
    lin = linearise_measurements(meas, linearise_pose(theta0, problem.p_wobj), weights)
    rows = chain_rows(problem, chain)
    key_T = np.array([n])
    m = meas.index.size
    parts = [
        _blocks(0, key_T, np.diag(1.0 / problem.placement_sigma)[None]),
        _blocks(6, rows.first, np.broadcast_to(rows.A_first, (rows.first.size, 6, 6))),
    ]
    row = 6 + 6 * rows.first.size
    parts += [_blocks(row, rows.src, rows.A_src), _blocks(row, rows.dst, rows.A_dst)]
    row += 6 * rows.src.size
    keys = chain.position[meas.index]
    parts += [_blocks(row, np.full(m, n), lin.A_T), _blocks(row, keys, lin.A_d)]
    r, c, v = (np.concatenate(x) for x in zip(*parts, strict=True))
    A = sp.csr_matrix((v, (r, c)), shape=(row + 6 * m, 6 * (n + 1)))
    b = np.concatenate([np.zeros(row), lin.b.ravel()])
    x = spsolve((A.T @ A).tocsc(), A.T @ b)
    return x[6 * n:], x[:6 * n].reshape(n, 6)[chain.position]
