"""Correction limits as a convex QP: the corrections closest to the estimate within limits.

For a program of n path points with estimated corrections ``c_i`` (6,) and covariances
``cov_i`` (6, 6) (m, rad, one frame's axes), find

    min  sum_i (x_i - c_i)^T W_i (x_i - c_i)
    s.t. |x_i[:3]| <= translation,  |x_i[3:]| <= rotation,  |x_ij| <= dof_j,
         |x_{i+1}[:3] - x_i[:3]| <= rate * d_i      (linked neighbours, d_i m of path)

with ``W_i`` the estimate's information, regularised (:func:`limit_metric`). The problem is
separable except for the rate coupling, so only the *segments* where a limit binds are
solved (:mod:`planner.segments`); every other point keeps its estimate exactly. A segment
whose anchor (fixed neighbour) constraint is active at the solution is grown and solved
again, so the assembled result is the optimum of the whole problem (KKT: the points
outside carry no active constraint).

Inside the solver everything is in *limit units*: ``u = x / scale`` with ``scale`` the
translation limit (m) for the three translations and the rotation limit (rad) for the
three rotations, so both balls have radius 1. The segments of one round are packed into
problems of up to :data:`PACK` points, each of a compiled size (``2^k`` or ``3 * 2^k``,
the rest padding points pinned to zero by their objective and decoupled), compiled once
per size: :mod:`planner.segment_qp`.

Nothing fails silently: a segment's answer is accepted only if solved and within
:data:`planner.segment_rescue.FEASIBILITY` limit units of every bound, else it is retried
(:meth:`planner.segment_qp.SegmentSolvers.answer`; rate bounds of (almost) zero, from
zero-length path steps or a tiny rate limit, are solved as equalities there:
:mod:`planner.segment_merge`), and the points of a segment no attempt answers are
``failed``. Limits and path distances that cannot be solved for, and arrays of
the wrong shape, raise :class:`PlanningError`; a point with a non-finite correction or
covariance, or a covariance that is not symmetric positive semi-definite, is ``invalid``:
failed and left out of the rate coupling, the other points solved without it
(:mod:`planner.limits_input`). ``notes`` name each such point and segment.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pathcorr.cell.model import Limits
from pathcorr.errors import PlanningError

from .limits_input import check_distance, check_limits, check_shapes, covariance_problems, quick_invalid
from .segment_qp import Answer, SegmentSolvers, bucket_size, idle
from .segment_rescue import FEASIBILITY
from .segments import (
    Segment,
    anchors,
    chain_bounds,
    find_segments,
    grow,
    make_reachable,
    point_violations,
    rate_violations,
)

FLOOR = 1e-2
"""Smallest 1-sigma of the metric, in limit units (1 % of the limit: 50 um for 5 mm)."""
CAP = 1.0
"""Largest 1-sigma of the metric, in limit units: DOFs the estimate knows only to a limit
or worse (untrained, unobservable) keep a finite weight. With :data:`FLOOR` the metric's
condition number is at most 1e4, which keeps the QP's solution accurate to ~1e-7 limit
units in every direction."""
ACTIVE = 1e-7
"""Relative slack (limit units) below which a constraint counts as active."""
PACK = 32
"""Most points solved together in one packed problem (sizes up to this are compiled by
:func:`planner.distribute.plan_cell`); longer segments are solved alone."""


def scale_of(limits: Limits) -> np.ndarray:
    """(6,) the limit units: translation limit (m) x 3, rotation limit (rad) x 3."""
    return np.repeat([limits.translation, limits.rotation], 3)


def _limit_units(cov: np.ndarray, limits: Limits) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Covariances (n, 6, 6) in limit units, and the eigenvalues (n, 6) and vectors of
    their symmetric part."""
    s = 1.0 / scale_of(limits)
    cu = cov * s[:, None] * s[None, :]
    lam, V = np.linalg.eigh(0.5 * (cu + np.swapaxes(cu, 1, 2)))
    return cu, lam, V


def _metric(lam: np.ndarray, V: np.ndarray) -> np.ndarray:
    inv = 1.0 / np.clip(lam, FLOOR**2, CAP**2)
    return np.einsum("nij,nj,nkj->nik", V, inv, V)


def limit_metric(cov: np.ndarray, limits: Limits) -> np.ndarray:
    """Regularised information (n, 6, 6) of covariances ``cov`` (n, 6, 6), in limit units.

    The covariance in limit units has its eigenvalues clipped to ``[FLOOR^2, CAP^2]`` and
    is inverted: ``W_u = V diag(1 / clip(lambda)) V^T``. The SI metric is
    ``W = D W_u D`` with ``D = diag(1 / scale)``.
    """
    _, lam, V = _limit_units(cov, limits)
    return _metric(lam, V)


class _BadCovariance(Exception):
    """Points of a segment whose covariance is not one (internal: the solve starts again
    without them)."""

    def __init__(self, points: np.ndarray, notes: list[str]) -> None:
        super().__init__("; ".join(notes))
        self.points, self.notes = points, notes


@dataclass(frozen=True)
class LimitsResult:
    """Limited corrections of one program and run.

    Attributes:
        correction: (n, 6) m, rad; equal to the estimate outside ``segments``.
        segments: the solved segments (start, stop), after growing.
        failed: (n,) bool, points of a segment the solver did not solve (their
            ``correction`` is the estimate; they must be rejected).
        solves: number of QP solves.
        solve_time: s.
        retried: segment problems that needed more than one solve (:class:`Answer`).
        invalid: (n,) bool, points whose estimate is not a correction with a covariance
            (non-finite, or a covariance that is not symmetric positive semi-definite):
            failed too, and left out of the rate coupling.
        notes: one line per invalid point and per segment problem no solve answered.
        tied: segment problems that only a coarse merged problem answered (rate and anchor
            bounds up to :data:`planner.segment_merge.COARSE` limit units solved as zero:
            feasible, optimal for that tightened problem; :class:`Answer` ``tied``).
    """

    correction: np.ndarray
    segments: tuple[Segment, ...]
    failed: np.ndarray
    solves: int
    solve_time: float
    retried: int = 0
    invalid: np.ndarray | None = None
    notes: tuple[str, ...] = ()
    tied: int = 0


class LimitsProblem:
    """The limits QP of one robot program: its limits and path, ready to solve per run.

    ``distance`` (n - 1,) m: path distance between consecutive points; ``solvers`` the
    compiled segment problems (shared between programs: the limits are parameters).
    """

    def __init__(self, limits: Limits, distance: np.ndarray, solvers: SegmentSolvers) -> None:
        """Hold the program's limits (m, rad) and rate bounds ``limits.rate * distance`` (m);
        :class:`PlanningError` for limits or distances that cannot be solved for
        (:mod:`planner.limits_input`)."""
        check_limits(limits)
        self.limits = limits
        self.scale = scale_of(limits)
        self.rate_bound = limits.rate * check_distance(distance)
        self.box = np.minimum(limits.dof / self.scale, 1.0)
        self.solvers = solvers

    @property
    def n(self) -> int:
        """Number of points."""
        return self.rate_bound.size + 1

    def solve(self, c: np.ndarray, cov: np.ndarray, linked: np.ndarray) -> LimitsResult:
        """Limit the corrections ``c`` (n, 6) with covariances ``cov`` (n, 6, 6).

        ``linked`` (n - 1,) bool: neighbours coupled by the rate limit (a point that takes
        no part, e.g. flagged, breaks the chain on both sides). Points outside the solved
        segments keep their estimate exactly.
        """
        start = time.perf_counter()
        check_shapes(self.n, c, cov, linked)
        invalid, notes = quick_invalid(c, cov)
        while True:
            try:
                return self._solve(c, cov, np.asarray(linked, dtype=bool), invalid, notes, start)
            except _BadCovariance as bad:
                invalid, notes = invalid.copy(), notes + bad.notes
                invalid[bad.points] = True

    def _solve(self, c: np.ndarray, cov: np.ndarray, linked: np.ndarray, invalid: np.ndarray,
               notes: list[str], start: float) -> LimitsResult:
        """:meth:`solve` with the ``invalid`` points left out (no segment, no coupling; failed,
        keeping their estimate)."""
        x = np.array(c, dtype=float, copy=True)
        if invalid.any():
            linked = linked & ~invalid[:-1] & ~invalid[1:]
            c = np.where(invalid[:, None], 0.0, c)
            cov = np.where(invalid[:, None, None], np.eye(6), cov)
        segs = find_segments(point_violations(c, self.limits),
                             rate_violations(c, self.rate_bound, linked), linked)
        failed = invalid.copy()
        if not segs:
            return LimitsResult(x, (), failed, 0, time.perf_counter() - start, 0, invalid, tuple(notes))
        notes = list(notes)
        first, last = chain_bounds(linked)
        pending = make_reachable(segs, c, self.rate_bound, linked)
        final: dict[Segment, np.ndarray | None] = {}
        solves = 0
        log: list[tuple[list[Segment], Answer]] = []
        while pending:
            solves += 1
            if solves > 2 * self.n.bit_length() + 2:
                raise PlanningError("limits: segments did not settle (anchors still active)")
            regrown = []
            for seg, u in zip(pending, self._solve_packed(pending, c, cov, linked, log), strict=True):
                left, right = (False, False) if u is None else self._active_anchors(seg, u, c, linked)
                if left or right:
                    size = seg[1] - seg[0]
                    regrown.append(grow(seg, size * left, size * right, first, last))
                else:
                    final[seg] = u
            merged = make_reachable(list(final) + regrown, c, self.rate_bound, linked)
            pending = [seg for seg in merged if seg not in final]
            final = {seg: u for seg, u in final.items() if seg in merged}
        for (a, b), u in final.items():
            if u is None:
                failed[a:b] = True
            else:
                x[a:b] = u * self.scale
        for group, answer in log:
            if answer.u is None:
                notes.append(f"points {', '.join(f'{a}..{b - 1}' for a, b in group)}: no solve answered "
                             f"within {FEASIBILITY:g} limit units ({'; '.join(answer.attempts)})")
        return LimitsResult(x, tuple(sorted(final)), failed, solves, time.perf_counter() - start,
                            sum(answer.retried for _, answer in log), invalid, tuple(notes),
                            sum(answer.tied > 0 for _, answer in log))

    def _active_anchors(self, seg: Segment, u: np.ndarray, c: np.ndarray,
                        linked: np.ndarray) -> tuple[bool, bool]:
        """Whether the rate constraint to the fixed neighbour before / after ``seg`` is active."""
        before, after = anchors(seg, linked)
        s = self.scale[0]

        def active(anchor: int | None, end: np.ndarray, link: int) -> bool:
            if anchor is None:
                return False
            gap = np.linalg.norm(end[:3] - c[anchor, :3] / s)
            return bool(gap >= self.rate_bound[link] / s - ACTIVE)

        return active(before, u[0], seg[0] - 1), active(after, u[-1], seg[1] - 1)

    def _solve_packed(self, segs: list[Segment], c: np.ndarray, cov: np.ndarray, linked: np.ndarray,
                      log: list | None = None) -> list[np.ndarray | None]:
        """Solve the segments, packed into problems of up to :data:`PACK` points (a longer
        segment gets a problem of its own); their solutions in limit units."""
        out: list[np.ndarray | None] = []
        group: list[Segment] = []
        for seg in segs:
            if group and sum(b - a for a, b in group) + seg[1] - seg[0] > PACK:
                out += self._solve_group(group, c, cov, linked, log)
                group = []
            group.append(seg)
        return out + self._solve_group(group, c, cov, linked, log)

    def _solve_group(self, segs: list[Segment], c: np.ndarray, cov: np.ndarray, linked: np.ndarray,
                     log: list | None = None) -> list[np.ndarray | None]:
        """Solve independent segments together in one problem of a compiled size; the
        :class:`Answer` is appended to ``log`` with the segments."""
        data = idle(bucket_size(sum(b - a for a, b in segs)))
        s = self.scale
        slots = []
        k = 0
        for a, b in segs:
            sl = slice(k, k + b - a)
            slots.append(sl)
            cu, lam, V = _limit_units(cov[a:b], self.limits)
            bad, why = covariance_problems(cu, lam, FLOOR, first=a)
            if bad.any():
                raise _BadCovariance(a + np.flatnonzero(bad), why)
            data.G[sl] = np.swapaxes(np.linalg.cholesky(_metric(lam, V)), 1, 2)
            data.c[sl] = c[a:b] / s
            data.box[sl] = self.box
            data.rate[k:k + b - a - 1] = self.rate_bound[a:b - 1] / s[0]
            before, after = anchors((a, b), linked)
            if before is not None:
                data.a_prev[k] = c[before, :3] / s[0]
                data.b_prev[k] = self.rate_bound[before] / s[0]
            if after is not None:
                data.a_next[sl.stop - 1] = c[after, :3] / s[0]
                data.b_next[sl.stop - 1] = self.rate_bound[b - 1] / s[0]
            k += b - a
        answer = self.solvers.answer(data)
        if log is not None:
            log.append((segs, answer))
        return [None if answer.u is None else answer.u[sl] for sl in slots]


def binding(x: np.ndarray, limits: Limits, moved: np.ndarray) -> list[str]:
    """Which limit bounds each moved point of the limited corrections ``x`` (n, 6).

    ``moved`` (n,) bool. Labels, in this order of precedence: "translation" (ball), "dof"
    (a translational DOF bound), "rotation" (ball or a rotational DOF bound), "rate" (none
    of these binds at the point itself: its rate constraint, or the rate coupling along
    its segment, moved it); "" for points that did not move.
    """
    tol = ACTIVE * scale_of(limits)
    t_norm = np.linalg.norm(x[:, :3], axis=1)
    r_norm = np.linalg.norm(x[:, 3:], axis=1)
    at_dof = np.abs(x) >= limits.dof - tol
    labels = [""] * x.shape[0]
    for i in np.flatnonzero(moved):
        if t_norm[i] >= limits.translation - tol[0]:
            labels[i] = "translation"
        elif np.any(at_dof[i, :3]):
            labels[i] = "dof"
        elif r_norm[i] >= limits.rotation - tol[3] or np.any(at_dof[i, 3:]):
            labels[i] = "rotation"
        else:
            labels[i] = "rate"
    return labels
