"""The segment QP in limit units, compiled once per size: cvxpy (DPP) or Clarabel directly.

One problem of ``m`` points ``u_i`` (6,) (limit units: both balls have radius 1)

    min  sum_i |G_i (u_i - c_i)|^2
    s.t. |u_i[:3]| <= 1,  |u_i[3:]| <= 1,  |u_ij| <= box_ij,
         |u_{i+1}[:3] - u_i[:3]| <= rate_i,
         |u_i[:3] - a_prev_i| <= b_prev_i,  |u_i[:3] - a_next_i| <= b_next_i

where ``G_i`` is an upper-triangular factor of the point's metric (``G^T G = W``). Every
run-specific number is a parameter, so the cvxpy problem is compiled once per ``m``
(the objective as ``sum_squares(sum_k multiply(G[:, :, k], d[:, k]))`` is DPP) and
the direct Clarabel problem keeps its sparsity and only updates ``P`` and ``b``. Both
solve for ``d = u - c``: the objective's optimum is then the clipping cost itself, not a
large constant offset, so the solvers' relative gap tolerance means what it says.

The bounds are not tightened: at :data:`TOLERANCE` Clarabel's solutions mostly violate
them by < 1e-10 limit units (a few segments in a hundred by up to ~3e-9), and a tightening
margin would move the optimum along weak directions of the metric by far more than it
gains. Instead an answer is accepted only if solved and within
:data:`planner.segment_rescue.FEASIBILITY` (1e-9 limit units) of every bound: beyond it by
little, it is moved inside (``polish``, by < 1e-7); otherwise the segment is retried
(:meth:`SegmentSolvers.answer`: with bounds below 1e-8 limit units tied, the rescaled
problem, the chain form, the other backend, and last more bounds tied), and a segment no
attempt answers is failed (its points are rejected), never passed on.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import clarabel
import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from pathcorr.errors import PlanningError, unknown_choice

from .segment_data import Packed
from .segment_merge import COARSE, solve_merged, tied
from .segment_rescue import (
    FEASIBILITY,
    POLISHABLE,
    ZERO,
    excess,
    objective,
    polish,
    solve_chained,
    solve_rescaled,
)

TOLERANCE = 1e-10
"""Clarabel's gap and feasibility tolerances (both backends): at the default 1e-8 the
solution along the metric's weakest directions is only good to ~1e-4 limit units."""
REDUCED_TOLERANCE = 1e-8
"""Clarabel's tolerances for "almost solved" (its defaults are 5e-5 .. 1e-4): a solve that
stalls short of :data:`TOLERANCE` is retried; its answer is taken only if no retry is
solved, and only within :data:`planner.segment_rescue.FEASIBILITY` of every bound."""
_SETTINGS = {"tol_gap_abs": TOLERANCE, "tol_gap_rel": TOLERANCE, "tol_feas": TOLERANCE,
             "reduced_tol_gap_abs": REDUCED_TOLERANCE, "reduced_tol_gap_rel": REDUCED_TOLERANCE,
             "reduced_tol_feas": REDUCED_TOLERANCE}
SOLVED, ALMOST = "Solved", "AlmostSolved"
"""The statuses of an answer (Clarabel's names; cvxpy's optimal and optimal_inaccurate)."""
BACKENDS = ("cvxpy", "clarabel")
"""Ways to solve a segment QP: cvxpy + Clarabel (compiled with parameters) or Clarabel's
own Python API on scipy.sparse matrices (the floor)."""


CHAINED_MAX = 32
"""Largest segment problem retried in the chain form (:func:`solve_chained`, dense in the
translations: ``(6 m)^2`` entries)."""
BIG = 3.0
"""Limit units: a bound that no two points inside the translation ball reach (inactive)."""


def idle(m: int) -> Packed:
    """An m-point problem whose solution is zero and whose coupling bounds are all inactive
    (the padding of a packed problem, and the problem that compiles a size)."""
    return Packed(G=np.broadcast_to(np.eye(6), (m, 6, 6)).copy(), c=np.zeros((m, 6)),
                  box=np.ones((m, 6)), rate=np.full(max(m - 1, 0), BIG),
                  a_prev=np.zeros((m, 3)), b_prev=np.full(m, BIG),
                  a_next=np.zeros((m, 3)), b_next=np.full(m, BIG))


def bucket_size(n: int) -> int:
    """The compiled size that holds ``n`` points: the least ``2^k`` or ``3 * 2^k`` >= n
    (at most half of a problem is padding, and few sizes are ever compiled)."""
    power = 1 << max(n - 1, 0).bit_length()
    return 3 * power // 4 if power >= 4 and 3 * power // 4 >= n else power


class _CvxpyQP:
    """The segment QP of ``m`` points as a compiled cvxpy problem."""

    def __init__(self, m: int) -> None:
        d = cp.Variable((m, 6))  # u - c: the objective's optimum is the (small) clipping cost
        self.G = [cp.Parameter((m, 6)) for _ in range(6)]
        self.c = cp.Parameter((m, 6))
        self.box = cp.Parameter((m, 6), nonneg=True)
        self.rate = cp.Parameter(max(m - 1, 1), nonneg=True)
        self.a_prev, self.a_next = cp.Parameter((m, 3)), cp.Parameter((m, 3))
        self.b_prev, self.b_next = cp.Parameter(m, nonneg=True), cp.Parameter(m, nonneg=True)
        ones = np.ones((1, 6))
        Gd = sum(cp.multiply(self.G[k], d[:, k:k + 1] @ ones) for k in range(6))
        u = d + self.c
        t = u[:, :3]
        ball = np.ones(m)
        constraints = [  # cones written as SOC directly: no epigraph variables
            cp.SOC(ball, t, axis=1), cp.SOC(ball, u[:, 3:], axis=1),
            d <= self.box - self.c, -d <= self.box + self.c,
            cp.SOC(self.b_prev, t - self.a_prev, axis=1), cp.SOC(self.b_next, t - self.a_next, axis=1),
        ]
        if m > 1:
            constraints.append(cp.SOC(self.rate, t[1:] - t[:-1], axis=1))
        self.d = d
        self.problem = cp.Problem(cp.Minimize(cp.sum_squares(Gd)), constraints)
        if not self.problem.is_dpp():
            raise PlanningError("segment QP is not DPP: it would be recompiled on every solve")

    def solve(self, data: Packed) -> tuple[np.ndarray | None, str]:
        """Solution ``u`` (m, 6) (``None`` if there is none) and the solver's status."""
        for k in range(6):
            self.G[k].value = data.G[:, :, k]
        self.c.value = data.c
        self.box.value = data.box
        self.rate.value = data.rate if data.m > 1 else np.zeros(1)
        self.a_prev.value, self.b_prev.value = data.a_prev, data.b_prev
        self.a_next.value, self.b_next.value = data.a_next, data.b_next
        try:
            with warnings.catch_warnings():  # an inaccurate answer is judged by its status and check
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                self.problem.solve(solver=cp.CLARABEL, canon_backend=cp.COO_CANON_BACKEND, **_SETTINGS)
        except cp.SolverError as exc:
            return None, f"solver error ({str(exc).splitlines()[0]})"
        status = self.problem.status
        status = {cp.OPTIMAL: SOLVED, cp.OPTIMAL_INACCURATE: ALMOST}.get(status, status)
        if self.d.value is None or status not in (SOLVED, ALMOST):
            return None, status
        return np.array(self.d.value) + data.c, status


def _socs(m: int) -> tuple[sp.csc_matrix, list]:
    """Constant ``A`` (Clarabel ``b - A u in K``) and cones of the m-point segment QP."""
    n = 6 * m
    rows, cols, vals = [np.arange(n), n + np.arange(n)], [np.arange(n), np.arange(n)], \
        [np.ones(n), -np.ones(n)]
    row = 2 * n

    def add(blocks: list[tuple[np.ndarray, float]], count: int) -> None:
        # ``count`` cones of 4 rows: (bound, sum of coef * u[:, offset:offset + 3]).
        nonlocal row
        base = row + 4 * np.arange(count)
        for first, coef in blocks:
            for k in range(3):
                rows.append(base + 1 + k)
                cols.append(first + k)
                vals.append(np.full(count, -coef))
        row += 4 * count

    point = 6 * np.arange(m)
    add([(point, 1.0)], m)          # translation ball
    add([(point + 3, 1.0)], m)      # rotation ball
    add([(point[1:], 1.0), (point[:-1], -1.0)], m - 1)  # rate
    add([(point, 1.0)], m)          # previous anchor
    add([(point, 1.0)], m)          # next anchor
    A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(row, n))
    cones = [clarabel.NonnegativeConeT(2 * n)] + [clarabel.SecondOrderConeT(4)] * (5 * m - 1)
    return A, cones


class _ClarabelQP:
    """The segment QP of ``m`` points in Clarabel's API, set up on first use, then updated."""

    def __init__(self, m: int) -> None:
        self.m = m
        self.A, self.cones = _socs(m)
        j, i = np.triu_indices(6)[::-1]   # CSC of an upper block: column j, rows i <= j
        order = np.lexsort((i, j))
        self._i, self._j = i[order], j[order]
        blocks = 6 * np.arange(m)[:, None]
        self._pattern = sp.csc_matrix((np.arange(1.0, 21 * m + 1), ((blocks + self._i).ravel(),
                                                                    (blocks + self._j).ravel())),
                                      shape=(6 * m, 6 * m))
        self._perm = self._pattern.data.astype(np.int64) - 1  # CSC order of our values
        self.settings = clarabel.DefaultSettings()
        self.settings.verbose = False
        for key, value in _SETTINGS.items():
            setattr(self.settings, key, value)
        self.solver = None
        self.setup_time = 0.0

    def _b(self, d: Packed) -> np.ndarray:
        def cones(bound: np.ndarray, centre: np.ndarray) -> np.ndarray:
            return np.column_stack([bound, -centre]).ravel()

        m = self.m
        zero = np.zeros((m, 3))
        ball = np.ones(m)
        return np.concatenate([
            d.box.ravel(), d.box.ravel(),
            cones(ball, zero), cones(ball, zero),
            cones(d.rate, zero[1:]),
            cones(d.b_prev, d.a_prev), cones(d.b_next, d.a_next)])

    def solve(self, data: Packed) -> tuple[np.ndarray | None, str]:
        """Solution ``u`` (m, 6) (``None`` if there is none) and the solver's status."""
        W = np.einsum("nki,nkj->nij", data.G, data.G)
        P_values = 2.0 * W[:, self._i, self._j].ravel()[self._perm]
        q = np.zeros(6 * self.m)
        b = self._b(data) - self.A @ data.c.ravel()  # in the change d = u - c
        if self.solver is None:
            start = time.perf_counter()
            P = self._pattern.copy()
            P.data = P_values
            self.solver = clarabel.DefaultSolver(P, q, self.A, b, self.cones, self.settings)
            self.setup_time = time.perf_counter() - start
        else:
            self.solver.update(P=P_values, q=q, b=b)
        solution = self.solver.solve()
        status = str(solution.status)
        if status not in (SOLVED, ALMOST):
            return None, status
        return np.array(solution.x).reshape(self.m, 6) + data.c, status


@dataclass(frozen=True)
class Answer:
    """The accepted solution of one segment QP, or why there is none.

    ``u`` (m, 6) limit units, or ``None`` (every attempt failed: the segment's points are
    rejected); ``attempts``: ``"<how>: <status>[, excess <e>]"`` per solve tried, in order
    (one entry when the first solve was accepted); ``tied``: 0, or the level (limit units)
    below which rate and anchor bounds were solved as zero in ``u`` when only a
    :data:`planner.segment_merge.COARSE` level answered (feasible, optimal for the
    tightened problem).
    """

    u: np.ndarray | None
    attempts: tuple[str, ...]
    tied: float = 0.0

    @property
    def retried(self) -> bool:
        """More than one solve was needed (or tried)."""
        return len(self.attempts) > 1


class SegmentSolvers:
    """Compiled segment QPs by size, for one backend (see :data:`BACKENDS`)."""

    def __init__(self, backend: str = "cvxpy") -> None:
        """An empty set of compiled problems for ``backend``."""
        if backend not in BACKENDS:
            raise PlanningError(unknown_choice("QP backend", backend, BACKENDS))
        self.backend = backend
        self._problems: dict[int, _CvxpyQP | _ClarabelQP] = {}
        self._other: SegmentSolvers | None = None

    def get(self, m: int) -> _CvxpyQP | _ClarabelQP:
        """The compiled problem of size ``m``, compiled and solved once on the idle data if it
        is the first of its size: a first solve differs from later ones at round-off, and a
        table must not depend on which sizes were solved before."""
        if m not in self._problems:
            self._problems[m] = _CvxpyQP(m) if self.backend == "cvxpy" else _ClarabelQP(m)
            self._problems[m].solve(idle(m))
        return self._problems[m]

    def compile(self, sizes: list[int]) -> None:
        """Compile (and solve once) the problems of these sizes now rather than on first use."""
        for m in sizes:
            self.get(m)

    def solve(self, data: Packed) -> np.ndarray | None:
        """Solution ``u`` (m, 6) of the packed problem, or ``None`` if no attempt was accepted."""
        return self.answer(data).u

    def answer(self, data: Packed) -> Answer:
        """Solve ``data``; accept only a solved answer within :data:`FEASIBILITY`, else retry.

        An answer beyond it by at most :data:`POLISHABLE` is first moved inside
        (:func:`polish`). The retries: if a rate or anchor bound is below
        :data:`planner.segment_rescue.ZERO`, the problem with those bounds tied
        (:func:`planner.segment_merge.solve_merged`: its cones without interior, on which
        the others stall, become shared variables); the rescaled problem
        (:func:`solve_rescaled`), the chain form (:func:`solve_chained`, up to
        :data:`CHAINED_MAX` points) and the other backend's compiled problem (first, if the
        answer in hand is "almost solved" within :data:`FEASIBILITY`: the cheaper retry);
        last, while nothing is within :data:`FEASIBILITY`, the merged form if not tried
        yet (nothing tied: the same problem, another factorisation), then the tied problem
        at each :data:`planner.segment_merge.COARSE` level that ties more (``Answer.tied``). The
        first solved answer within :data:`FEASIBILITY` is taken; failing that, the "almost
        solved" one within it with the least objective; failing that, none (the segment's
        points are failed).
        """
        attempts: list[str] = []
        almost: list[tuple[float, np.ndarray, float]] = []
        for how, attempt, level in self._attempts(data, lambda: bool(almost)):
            u, status = attempt()
            e = excess(data, u) if u is not None else float("inf")
            attempts.append(f"{how}: {status}" + (f", excess {e:.1e}" if u is not None and e > 0 else ""))
            if FEASIBILITY < e <= POLISHABLE:
                u = polish(data, u)
                e = excess(data, u) if u is not None else float("inf")
                attempts[-1] += f" (polished: {e:.1e})" if u is not None else " (not polishable)"
            if u is not None and e <= FEASIBILITY:
                if status == SOLVED:
                    return Answer(u, tuple(attempts), level)
                almost.append((objective(data, u), u, level))
        if almost:
            _, u, level = min(almost, key=lambda candidate: candidate[0])
            return Answer(u, tuple(attempts), level)
        return Answer(None, tuple(attempts))

    def _attempts(self, data: Packed, usable):
        """The solves to try in order, as ``(how, solve, tied level)``; ``usable()`` says
        whether an "almost solved" answer within :data:`FEASIBILITY` is at hand (the
        compiled other backend is then asked first: it is the cheaper retry; the coarse
        merged problems are not asked at all)."""
        if self._other is None:
            self._other = SegmentSolvers(BACKENDS[1 - BACKENDS.index(self.backend)])
        other = self._other
        yield self.backend, lambda: self.get(data.m).solve(data), 0.0
        done = tied(data, ZERO)
        if done.any():  # (almost) zero-radius cones, on which the retries below stall
            yield "merged", lambda: solve_merged(data, TOLERANCE), 0.0
        else:
            done = None  # the merged form not tried yet
        first = usable()
        if first:
            yield other.backend, lambda: other.get(data.m).solve(data), 0.0
        yield "rescaled", lambda: solve_rescaled(data, TOLERANCE), 0.0
        if data.m <= CHAINED_MAX:  # its translations are dense in the chain form
            yield "chained", lambda: solve_chained(data, TOLERANCE), 0.0
        if not first:
            yield other.backend, lambda: other.get(data.m).solve(data), 0.0
        for level in (ZERO, *COARSE):  # the last resort, while nothing answered: the merged form
            now = tied(data, level)      # (translations first: another factorisation), then more tied
            if usable() or (done is not None and np.array_equal(now, done)):
                continue
            done = now
            exact = level == ZERO
            yield ("merged" if exact else f"merged below {level:g}"), \
                (lambda below=level: solve_merged(data, TOLERANCE, below)), 0.0 if exact else level
