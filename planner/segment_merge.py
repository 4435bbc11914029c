"""A segment QP whose rate or anchor bounds are (nearly) zero: the points they tie share one translation.

A rate bound of zero (a zero-length path step) or of almost zero (a rate limit of 1e-9 m/m)
is a second-order cone of (almost) zero radius: no interior, which the interior-point
solvers of :mod:`planner.segment_qp` and :mod:`planner.segment_rescue` cannot approach
(Clarabel stalls: NumericalError, InsufficientProgress, or an "almost solved" answer
beyond :data:`planner.segment_rescue.FEASIBILITY`). :func:`solve_merged` solves the
problem with every bound below a level ``below`` set to zero, where it is an equality
and costs no cone:

- linked neighbours whose rate bound is below ``below`` are *tied*: a run of tied points
  is one *cluster* with one translation variable (their steps are exactly 0);
- a cluster whose anchor bound (to the fixed neighbour of its segment) is below ``below``
  is *pinned*: its translation is a constant, the anchor's (between both anchors, within
  both bounds, if it has two), not a variable;
- every other constraint is as in :func:`planner.segment_rescue.solve_rescaled`: cones
  divided by their radius (all radii now >= ``below``), boxes by their width.

The answer satisfies the tied and pinned bounds exactly (a zero step is within any bound
>= 0) and is judged like any other (:func:`planner.segment_rescue.excess`). It is the
optimum of a problem whose feasible set lies within the original's: feasible, and exact
for bounds that are zero. At ``below`` = :data:`planner.segment_rescue.ZERO` (the level
below which the rescaled problem takes a cone as an equality already) it is as exact as
the other answers; at the :data:`COARSE` levels, the last resort before the points are
rejected (counted: :attr:`planner.limits.LimitsResult.tied`), its objective may exceed the
exact optimum's by what the tied bounds would have allowed (on a 7-point instance with
bounds of 2e-6 .. 8e-6 tied at 1e-5: 2.3e-5 relative, 1 um; ``python -m
benchmarks.limits_degenerate`` prints how often a coarse level answers and how far the
answers are from an independent solve).

Units: limit units throughout (both balls radius 1, see :mod:`planner.limits`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .segment_data import Packed
from .segment_rescue import INACTIVE, ZERO, _cone_rows, _solve

COARSE = (1e-7, 1e-6, 1e-5)
"""Limit units (0.5 nm .. 50 nm at a 5 mm limit): the levels below which bounds are tied
when nothing else answered, finest first. Clarabel at 1e-10 tolerances stalls on some
problems with cones of radius up to ~2e-5 next to the unit balls (rate limits of
1e-9 .. 1e-6 m/m over mm steps); a bound this small is far below what a robot can follow."""


def tied(data: Packed, below: float) -> np.ndarray:
    """(3 m - 1,) bool: the rate, previous-anchor and next-anchor bounds of ``data`` below
    ``below`` (limit units), in that order (all False: nothing to tie)."""
    return np.concatenate([data.rate < below, data.b_prev < below, data.b_next < below])


def clusters(data: Packed, below: float) -> np.ndarray:
    """(m,) int: the cluster of each point, consecutive points tied by a rate bound below
    ``below`` sharing one (clusters numbered in path order from 0)."""
    return np.r_[0, np.cumsum(data.rate >= below)].astype(int)


def pins(data: Packed, tie: np.ndarray, below: float) -> tuple[np.ndarray, np.ndarray]:
    """(K,) bool pinned clusters and (K, 3) their translations (limit units; zero where free).

    A cluster (``tie``: :func:`clusters`) is pinned by each anchor bound below ``below``
    of its points. With one
    anchor it sits at the anchor; with two (a prev anchor at ``a``, bound ``b_a``, and a
    next anchor at ``e``, bound ``b_e``) at ``a + b_a / (b_a + b_e) (e - a)``, within both
    bounds whenever the anchors are within ``b_a + b_e`` of each other (segments are grown
    until their anchors are reachable: :func:`planner.segments.make_reachable`); further
    anchors are left to the acceptance check.
    """
    k = int(tie[-1]) + 1
    found: list[list[tuple[np.ndarray, float]]] = [[] for _ in range(k)]
    for bound, centre in ((data.b_prev, data.a_prev), (data.b_next, data.a_next)):
        for i in np.flatnonzero(bound < below):
            found[tie[i]].append((centre[i], float(bound[i])))
    pinned = np.array([bool(f) for f in found])
    at = np.zeros((k, 3))
    for j, f in enumerate(found):
        if len(f) == 1:
            at[j] = f[0][0]
        elif len(f) > 1:
            (a, b_a), (e, b_e) = f[0], f[1]
            at[j] = a if b_a + b_e <= 0.0 else a + b_a / (b_a + b_e) * (e - a)
    return pinned, at


def _map(data: Packed, tie: np.ndarray, pinned: np.ndarray,
         at: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """``u = u0 + M z`` (flat, 6 m): ``M`` (6 m, n) 0/1, ``u0`` (6 m,) and the column of each
    free cluster's first translation (K,) (-1 if pinned). ``z`` holds the free clusters'
    translations (3 each) then every point's rotation (3 each); ``u0`` is the pinned
    translation, else the mean estimate over the cluster (and the point's own rotation)."""
    m = data.m
    k = pinned.size
    col = np.full(k, -1)
    col[~pinned] = 3 * np.arange(int(np.sum(~pinned)))
    free = 3 * int(np.sum(~pinned))
    mean = np.zeros((k, 3))
    np.add.at(mean, tie, data.c[:, :3])
    mean /= np.bincount(tie, minlength=k)[:, None]
    u0 = data.c.copy()
    u0[:, :3] = np.where(pinned[tie, None], at[tie], mean[tie])
    rows, cols = [], []
    for i in range(m):
        if col[tie[i]] >= 0:
            rows += [6 * i + j for j in range(3)]
            cols += [col[tie[i]] + j for j in range(3)]
        rows += [6 * i + 3 + j for j in range(3)]
        cols += [free + 3 * i + j for j in range(3)]
    M = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(6 * m, free + 3 * m))
    return M, u0.ravel(), col


def solve_merged(data: Packed, tolerance: float, below: float = ZERO,
                 max_iter: int = 400) -> tuple[np.ndarray | None, str]:
    """Solve ``data`` with its bounds below ``below`` (limit units) as zero (module
    docstring) as a fresh Clarabel problem at ``tolerance``; the solution ``u`` (m, 6) or
    ``None``, and the status. Constraints between constants only (pinned clusters) are
    left to the acceptance check."""
    m = data.m
    tie = clusters(data, below)
    pinned, at = pins(data, tie, below)
    M, u0, col = _map(data, tie, pinned, at)
    n = M.shape[1]
    eye = sp.identity(n, format="csr")
    blocks: list[tuple[str, sp.csr_matrix, np.ndarray]] = []
    # boxes, per variable: the tightest over the points that share it
    box = np.full(n, np.inf)
    coo = M.tocoo()
    np.minimum.at(box, coo.col, data.box.ravel()[coo.row])
    base = np.zeros(n)
    base[coo.col] = u0[coo.row]  # u0 is the same for every point of a variable
    pinned_box = np.flatnonzero(box < ZERO)
    if len(pinned_box):
        blocks.append(("zero", eye[pinned_box], -base[pinned_box]))
    boxed = np.flatnonzero((box >= ZERO) & (box < 1.0))
    if len(boxed):
        S = sp.diags(1.0 / box[boxed]) @ eye[boxed]
        shift = base[boxed] / box[boxed]
        blocks.append(("nonneg", sp.vstack([S, -S], format="csr"), np.r_[1.0 - shift, 1.0 + shift]))
    free = 3 * int(np.sum(~pinned))
    for j in np.flatnonzero(~pinned):  # translation ball, once per cluster
        blocks.append(_cone_rows(eye[col[j]:col[j] + 3], -base[col[j]:col[j] + 3], 1.0))
    for i in range(m):  # rotation ball
        r = slice(free + 3 * i, free + 3 * i + 3)
        blocks.append(_cone_rows(eye[r], -base[r], 1.0))
    M = M.tocsr()
    u0_t = u0.reshape(m, 6)[:, :3]

    def translation(i: int) -> sp.csr_matrix:
        return M[6 * i:6 * i + 3]

    for i in np.flatnonzero((data.rate >= below) & (data.rate < INACTIVE)):  # untied rate bounds
        step = translation(i + 1) - translation(i)
        if step.nnz:
            blocks.append(_cone_rows(step, u0_t[i] - u0_t[i + 1], float(data.rate[i])))
    for bound, centre in ((data.b_prev, data.a_prev), (data.b_next, data.a_next)):
        for i in np.flatnonzero((bound >= below) & (bound < INACTIVE) & ~pinned[tie]):
            blocks.append(_cone_rows(translation(i), centre[i] - u0_t[i], float(bound[i])))
    W = sp.block_diag(list(np.einsum("nki,nkj->nij", data.G, data.G)), format="csc")
    P = sp.triu(sp.csc_matrix(2.0 * (M.T @ W @ M)), format="csc")
    q = 2.0 * M.T @ (W @ (u0 - data.c.ravel()))
    z, status = _solve(P, q, blocks, tolerance, max_iter)
    if z is None:
        return None, status
    return (u0 + M @ z).reshape(m, 6), status
