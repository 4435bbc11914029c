"""When a segment QP does not solve: the acceptance check and the rescaled problem to retry.

An answer of :mod:`planner.segment_qp` is accepted only if the solver says solved *and* it
satisfies every constraint to :data:`FEASIBILITY` limit units (:func:`excess`), whatever
the status says. Otherwise the segment is retried (:meth:`planner.segment_qp.SegmentSolvers.answer`)
with :func:`solve_rescaled`: a fresh Clarabel problem built for this data alone, where

- every second-order cone is divided by its radius (a rate bound of 1e-6 m/m is a cone of
  radius ~1e-6 limit units: divided, all cones have radius 1);
- a cone or box of zero radius (a zero-length step, a DOF limited to 0) is an equality
  (a cone without interior is what an interior-point method cannot approach);
- constraints that cannot bind are left out (a box at or beyond the ball, an anchor bound
  of 2 or more: both points lie in the unit ball).

Units: limit units throughout (both balls radius 1, see :mod:`planner.limits`).
"""

from __future__ import annotations

import clarabel
import numpy as np
import scipy.sparse as sp

from .segment_data import Packed

FEASIBILITY = 1e-9
"""Limit units (5 pm at a 5 mm limit): the most an accepted answer may exceed any
constraint by. Clarabel at its 1e-10 tolerances stays well inside it on well-posed
segments; an answer beyond it is retried, and a point whose every answer is beyond it is
failed (rejected), never passed on."""
POLISHABLE = 1e-6
"""Limit units: an answer exceeding a constraint by at most this is moved inside it
(:func:`polish`) rather than retried."""
MOVE = 1e-7
"""Limit units: the most :func:`polish` may move an answer (the QP's accuracy along the
metric's weak directions, see :data:`planner.limits.CAP`)."""
ZERO = 1e-8
"""Limit units: a cone or box radius below this is solved as an equality (an interior-point
method cannot approach a cone without interior; the optimum moves by less than the radius,
below :data:`MOVE`, and the equality satisfies the bound)."""
INACTIVE = 2.0
"""Limit units: a rate or anchor bound that no two points in the unit ball reach."""


def constraint_values(data: Packed, u: np.ndarray) -> np.ndarray:
    """Every constraint of ``data`` at ``u`` (m, 6) as ``g <= 0`` (limit units), one flat array:
    the balls, the boxes, the previous and next anchors, the rate bounds."""
    t = u[:, :3]
    parts = [np.linalg.norm(t, axis=1) - 1.0, np.linalg.norm(u[:, 3:], axis=1) - 1.0,
             (np.abs(u) - data.box).ravel(),
             np.linalg.norm(t - data.a_prev, axis=1) - data.b_prev,
             np.linalg.norm(t - data.a_next, axis=1) - data.b_next,
             np.linalg.norm(np.diff(t, axis=0), axis=1) - data.rate]
    return np.concatenate(parts)


def excess(data: Packed, u: np.ndarray) -> float:
    """Largest amount (limit units) by which ``u`` (m, 6) exceeds a constraint of ``data``
    (``inf`` for a non-finite ``u``); <= 0 when every constraint holds."""
    if not np.all(np.isfinite(u)):
        return float("inf")
    return float(constraint_values(data, u).max())


def objective(data: Packed, u: np.ndarray) -> float:
    """The segment QP's objective ``sum_i |G_i (u_i - c_i)|^2`` at ``u`` (m, 6)."""
    return float(np.sum(np.einsum("nij,nj->ni", data.G, u - data.c) ** 2))


def reference(data: Packed) -> np.ndarray:
    """A feasible point (m, 6) of ``data``: zero rotations; per chain (points linked by
    active rate bounds) translations on the straight line between its anchors, spaced by
    the bounds, at its one anchor, or zero without anchors (feasible when the anchors are
    reachable, which :func:`planner.segments.make_reachable` ensures)."""
    m = data.m
    start = np.ones(m, dtype=bool)
    start[1:] = data.rate >= INACTIVE
    edges = np.r_[np.flatnonzero(start), m]
    ref = np.zeros((m, 6))
    for s, e in zip(edges[:-1], edges[1:], strict=True):
        has_prev, has_next = data.b_prev[s] < INACTIVE, data.b_next[e - 1] < INACTIVE
        if has_prev and has_next:
            along = data.b_prev[s] + np.r_[0.0, np.cumsum(data.rate[s:e - 1])]
            total = along[-1] + data.b_next[e - 1]
            lam = along / total if total > 0 else np.zeros(e - s)
            ref[s:e, :3] = data.a_prev[s] + lam[:, None] * (data.a_next[e - 1] - data.a_prev[s])
        elif has_prev or has_next:
            ref[s:e, :3] = data.a_prev[s] if has_prev else data.a_next[e - 1]
    return ref


def polish(data: Packed, u: np.ndarray) -> np.ndarray | None:
    """``u`` clipped to its boxes and rotation balls (projections that move no other
    constraint outwards: clipping is 1-Lipschitz per component, the anchors lie inside the
    boxes, rotations enter nothing else), then moved just far enough towards
    :func:`reference` that no constraint is exceeded (the constraints are convex: on the
    segment between a feasible point and ``u`` each one is at most its linear interpolation);
    ``None`` if that cannot be done (the reference has no margin in an exceeded constraint,
    or is not feasible itself, or the move would exceed :data:`MOVE`).
    The move is ``(1 - alpha) |u - ref|`` with ``1 - alpha`` about the excess over the
    reference's margin: ~1e-9 of the way for an excess of 1e-9 against a margin of 1."""
    if not np.all(np.isfinite(u)):
        return None
    u = np.clip(u, -data.box, data.box)  # a projection that moves no other constraint outwards
    u[:, 3:] /= np.maximum(1.0, np.linalg.norm(u[:, 3:], axis=1))[:, None]  # the rotation ball alike
    g = constraint_values(data, u)
    over = g > 0.0
    if not over.any():
        return u
    ref = reference(data)
    g0 = constraint_values(data, ref)
    if g0.max() > 0.0 or np.any(g0[over] >= 0.0):
        return None
    alpha = float(np.min(-g0[over] / (g[over] - g0[over])))
    moved = ref + alpha * (u - ref)
    return moved if np.abs(moved - u).max() <= MOVE else None


def _chains(data: Packed) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The chain form of the translations: ``t_i = o_i + sum_k L_ik rho_k w_k``, |w_k| <= 1.

    A chain starts where the rate bound before a point is inactive (or at point 0): there
    ``w`` is the offset from the previous anchor over its bound (``o`` = the anchor), or
    the translation itself (``o`` = 0, rho 1: the ball bounds it anyway); inside a chain
    ``w`` is the step from the previous point over its rate bound. Returns ``rho`` (m,),
    ``o`` (m, 3) and ``L`` (m, m) lower-triangular 0/1 (point i sums the w of its chain up
    to i). Rate and previous-anchor constraints are then ``|w| <= 1``: unit balls whatever
    the bounds (1e-9 or 0 included).
    """
    m = data.m
    start = np.ones(m, dtype=bool)
    start[1:] = data.rate >= INACTIVE
    anchored = start & (data.b_prev < INACTIVE)
    rho = np.where(start, np.where(anchored, data.b_prev, 1.0), np.r_[1.0, data.rate])
    rho = np.where(rho < ZERO, 0.0, rho)  # an equality: the step (or anchor offset) is zero
    o = np.where(anchored[:, None], data.a_prev, 0.0)
    chain = np.cumsum(start) - 1
    L = np.tril((chain[:, None] == chain[None, :]).astype(float))
    o = o[np.flatnonzero(start)][chain]
    return rho, o, L


def _settings(tolerance: float, max_iter: int) -> clarabel.DefaultSettings:
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = max_iter
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tolerance
    settings.reduced_tol_gap_abs = settings.reduced_tol_gap_rel = settings.reduced_tol_feas = 100 * tolerance
    return settings


def _solve(P: sp.csc_matrix, q: np.ndarray, blocks: list,
           tolerance: float, max_iter: int) -> tuple[np.ndarray | None, str]:
    """Clarabel on ``min z'Pz/2 + q'z`` s.t. ``b - A z in K`` for blocks ``(kind, A, b)``
    (kind "zero", "nonneg" or "soc": one cone per block); ``z`` or ``None``, and the status."""
    order = {"zero": 0, "nonneg": 1, "soc": 2}
    blocks = sorted(blocks, key=lambda blk: order[blk[0]])
    kinds = {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT,
             "soc": clarabel.SecondOrderConeT}
    cones = [kinds[kind](M.shape[0]) for kind, M, _ in blocks]
    A = sp.vstack([sp.csr_matrix(M) for _, M, _ in blocks], format="csc")
    b = np.concatenate([rhs for _, _, rhs in blocks])
    try:
        solution = clarabel.DefaultSolver(P, q, A, b, cones, _settings(tolerance, max_iter)).solve()
    except (ValueError, RuntimeError, OverflowError) as exc:  # e.g. a non-finite entry
        return None, f"setup failed ({exc})"
    status = str(solution.status)
    if status not in ("Solved", "AlmostSolved"):
        return None, status
    return np.array(solution.x), status


def _cone_rows(M, centre: np.ndarray, radius: float) -> tuple[str, sp.csr_matrix, np.ndarray]:
    """``|M z - centre| <= radius`` (``M`` dense or sparse) as rows ``b - A z`` in a cone: an
    equality for a zero radius, else divided by the radius (a unit cone)."""
    M = sp.csr_matrix(M)
    if radius < ZERO:
        return "zero", M, centre
    return "soc", sp.vstack([sp.csr_matrix((1, M.shape[1])), M / radius], format="csr"), \
        np.r_[1.0, centre / radius]


def solve_chained(data: Packed, tolerance: float, max_iter: int = 400) -> tuple[np.ndarray | None, str]:
    """Solve ``data`` in the chain form (:func:`_chains`) as a fresh Clarabel problem at
    ``tolerance`` (gap and feasibility); ``w`` and the rotations are projected on their unit
    balls afterwards, so the rate and previous-anchor bounds and the rotation ball hold
    exactly. The solution ``u`` (m, 6) or ``None``, and the status.

    The variable is ``z`` (m, 6): ``[w_i, r_i]`` with ``r_i`` the rotation part of ``u_i``;
    ``u = T z + [o, 0]``.
    """
    m = data.m
    n = 6 * m
    rho, o, L = _chains(data)
    T = np.zeros((m, 6, m, 6))
    T[:, :3, :, :3] = (L * rho[None, :])[:, None, :, None] * np.eye(3)[None, :, None, :]
    T[:, 3:, :, 3:] = np.eye(m)[:, None, :, None] * np.eye(3)[None, :, None, :]
    T = T.reshape(n, n)
    offset = np.concatenate([o, np.zeros((m, 3))], axis=1).ravel()
    blocks: list[tuple[str, np.ndarray, np.ndarray]] = []
    box = data.box.ravel()
    pinned = box < ZERO
    if pinned.any():
        blocks.append(("zero", T[pinned], -offset[pinned]))
    boxed = ~pinned & (box < 1.0)
    if boxed.any():
        S = T[boxed] / box[boxed, None]
        shift = offset[boxed] / box[boxed]
        blocks.append(("nonneg", np.vstack([S, -S]), np.r_[1.0 - shift, 1.0 + shift]))
    eye = np.eye(n)
    for i in range(m):
        rows = slice(6 * i, 6 * i + 3)
        for M, centre, radius in ((eye[rows], np.zeros(3), 1.0),                   # |w_i| <= 1
                                  (eye[6 * i + 3:6 * i + 6], np.zeros(3), 1.0),     # rotation ball
                                  (T[rows], -o[i], 1.0)):                           # translation ball
            blocks.append(_cone_rows(M, centre, radius))
        if i > 0 and data.rate[i - 1] < INACTIVE and data.b_prev[i] < INACTIVE:  # inside a chain
            blocks.append(_cone_rows(T[rows], data.a_prev[i] - o[i], data.b_prev[i]))
        if data.b_next[i] < INACTIVE:
            blocks.append(_cone_rows(T[rows], data.a_next[i] - o[i], data.b_next[i]))
    W = sp.block_diag(list(np.einsum("nki,nkj->nij", data.G, data.G)), format="csc")
    P = sp.triu(sp.csc_matrix(2.0 * (T.T @ (W @ T))), format="csc")
    z, status = _solve(P, 2.0 * T.T @ (W @ (offset - data.c.ravel())), blocks, tolerance, max_iter)
    if z is None:
        return None, status
    z = z.reshape(m, 2, 3)
    z /= np.maximum(1.0, np.linalg.norm(z, axis=2))[:, :, None]
    return (T @ z.ravel() + offset).reshape(m, 6), status


def solve_rescaled(data: Packed, tolerance: float, max_iter: int = 400) -> tuple[np.ndarray | None, str]:
    """Solve ``data`` for ``d = u - c`` as a fresh Clarabel problem at ``tolerance``, every
    cone divided by its radius (zero radii as equalities) and boxes by their width, the
    constraints that cannot bind left out; the solution ``u`` (m, 6) or ``None``, and the status."""
    m = data.m
    n = 6 * m
    eye = sp.identity(n, format="csr")
    c = data.c.ravel()
    blocks: list[tuple[str, sp.csr_matrix, np.ndarray]] = []
    box = data.box.ravel()
    pinned = np.flatnonzero(box < ZERO)
    if len(pinned):
        blocks.append(("zero", eye[pinned], -c[pinned]))
    boxed = np.flatnonzero((box >= ZERO) & (box < 1.0))
    if len(boxed):
        S = sp.diags(1.0 / box[boxed]) @ eye[boxed]
        shift = c[boxed] / box[boxed]
        blocks.append(("nonneg", sp.vstack([S, -S], format="csr"), np.r_[1.0 - shift, 1.0 + shift]))
    for i in range(m):
        t, r = eye[6 * i:6 * i + 3], eye[6 * i + 3:6 * i + 6]
        blocks.append(_cone_rows(t, -c[6 * i:6 * i + 3], 1.0))
        blocks.append(_cone_rows(r, -c[6 * i + 3:6 * i + 6], 1.0))
        if i > 0 and data.rate[i - 1] < INACTIVE:
            step = t - eye[6 * i - 6:6 * i - 3]
            blocks.append(_cone_rows(step, -(step @ c), data.rate[i - 1]))
        for bound, centre in ((data.b_prev, data.a_prev), (data.b_next, data.a_next)):
            if bound[i] < INACTIVE:
                blocks.append(_cone_rows(t, centre[i] - c[6 * i:6 * i + 3], bound[i]))
    W = np.einsum("nki,nkj->nij", data.G, data.G)
    P = sp.triu(sp.block_diag(list(2.0 * W), format="csc"), format="csc")
    d, status = _solve(P, np.zeros(n), blocks, tolerance, max_iter)
    return (None, status) if d is None else ((d + c).reshape(m, 6), status)
