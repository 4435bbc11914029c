"""Selection of correction points: the planned layout, the even baseline and the cell's own.

**Selection** (:func:`plan_points`), a greedy experiment design over candidate positions on a
grid (:data:`CANDIDATE_STEP`) within the span the cell's own points cover on each feature:
each feature is swept from its start, every next point placed at the furthest candidate that
keeps all application points up to it inside their tolerances (the error between two points
grows with their gap, so this is a search along the candidates, :func:`_furthest`), until the
whole feature is met; this is the classic optimal covering of a line when the error at a place
depends only on its neighbouring points, which the Markov (Ornstein-Uhlenbeck) prior makes
nearly true. The features are then swept again with the others in place (the shared
work-object pose is better known by then), a backward pass removes every point the others can
do without, and the first and last point of each feature move inwards while that keeps the
tolerances and shortens the fly-by run. Points whose robot's accuracy alone exceeds their
tolerance are *unreachable*: reported, not chased. :func:`plan_even` is the baseline: the
fewest evenly spaced points (one density on every feature) meeting the same points.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import partial

import numpy as np

from pathcorr.cell.model import Cell

from .criterion import Evaluation, evaluate, layout_cell, measurement_cell, run_times
from .design import PointsDesign

MAX_PASSES = 3
"""Extra sweeps over the features once every feature has points."""


@dataclass(frozen=True)
class PointsPlan:
    """A layout of correction points and what it achieves.

    ``positions`` per template (path order, m); ``cell``: the cell with these points;
    ``attained`` (Q,) the requirement points it was planned for (reachable and not given
    up); ``flyby_time`` / ``stop_time`` (s): the measurement run with approximate
    positioning and with exact stops; ``evaluations``: criterion evaluations spent.
    """

    method: str
    design: PointsDesign
    positions: tuple[np.ndarray, ...]
    cell: Cell
    evaluation: Evaluation
    attained: np.ndarray
    flyby_time: float
    stop_time: float
    evaluations: int
    plan_time: float

    @property
    def count(self) -> int:
        """Number of correction points."""
        return int(sum(len(p) for p in self.positions))

    @property
    def met(self) -> np.ndarray:
        """(Q,) bool: inside the tolerance at the confidence."""
        return self.evaluation.ratio <= 1.0 + 1e-9

    @property
    def complete(self) -> bool:
        """Every attained point meets its tolerance."""
        return bool(np.all(self.met[self.attained]))


def _with(positions: tuple[np.ndarray, ...], f: int, values: np.ndarray) -> tuple[np.ndarray, ...]:
    return tuple(np.sort(values) if i == f else p for i, p in enumerate(positions))


class _Counter:
    """Evaluations of one planning (the criterion's cost)."""

    def __init__(self, design: PointsDesign) -> None:
        self.design, self.count = design, 0

    def __call__(self, positions: tuple[np.ndarray, ...]) -> Evaluation:
        self.count += 1
        return evaluate(self.design, positions)


def _met(ev: Evaluation, mask: np.ndarray) -> bool:
    return bool(np.all(ev.ratio[mask] <= 1.0))


def _sweep(design: PointsDesign, ev_of: _Counter, positions: tuple[np.ndarray, ...], f: int,
           attained: np.ndarray) -> tuple[tuple[np.ndarray, ...], np.ndarray, Evaluation]:
    """Re-place the points of template ``f``, the other features' points fixed.

    From the start of the span, each next point goes to the furthest candidate that keeps
    every attained point up to it inside its tolerance (:func:`_furthest` from the last
    gap: the further the point, the wider the gap before it), until every attained point of the
    feature is met. Points that even the nearest candidate cannot help are given up
    (removed from ``attained``).
    """
    t, req = design.templates[f], design.requirements
    attained = attained.copy()
    on_f = req.feature == t.index
    chosen = np.zeros(0)
    current = _with(positions, f, chosen)
    ev = ev_of(current)
    while not _met(ev, attained & on_f):
        free = t.candidates[t.candidates > chosen.max(initial=-np.inf) + 1e-9]
        if not len(free):
            attained &= ~(on_f & (ev.ratio > 1.0))
            break

        trial = partial(_trial, ev_of, current, f, chosen, free, attained & on_f, req.arclength)
        gap = np.diff(chosen[-2:])
        guess = len(free) - 1 if not len(gap) else \
            min(int(np.searchsorted(free, chosen[-1] + gap[0] + 1e-9)), len(free) - 1)
        _, (ok, layout, trial_ev) = _furthest(trial, guess, len(free))
        if not ok:  # not even the nearest candidate helps these: give them up
            attained &= ~(on_f & (req.arclength <= free[0] + 1e-9) & (trial_ev.ratio > 1.0))
        current, ev = layout, trial_ev
        chosen = current[f]
    return current, attained, ev


def _trial(ev_of: _Counter, current: tuple[np.ndarray, ...], f: int, chosen: np.ndarray,
           free: np.ndarray, goal: np.ndarray, arclength: np.ndarray,
           k: int) -> tuple[bool, tuple[np.ndarray, ...], Evaluation]:
    """Add candidate ``free[k]`` to template ``f``: are the ``goal`` points up to it met?"""
    layout = _with(current, f, np.append(chosen, free[k]))
    ev = ev_of(layout)
    return _met(ev, goal & (arclength <= free[k] + 1e-9)), layout, ev


def _furthest(trial, guess: int, n: int) -> tuple[int, tuple]:
    """Largest index ``k < n`` with ``trial(k)[0]`` true (monotone: true up to some k), by
    galloping from ``guess`` and bisection; ``(0, trial(0))`` when none is."""
    results = {guess: trial(guess)}
    lo, hi = (guess, n) if results[guess][0] else (-1, guess)
    step = 1
    while results[guess][0] and hi == n and lo < n - 1:  # gallop outwards while true
        k = min(lo + step, n - 1)
        results[k] = trial(k)
        if results[k][0]:
            lo, step = k, 2 * step
        else:
            hi = k
    while hi - lo > 1:
        mid = (lo + hi) // 2
        results[mid] = trial(mid)
        lo, hi = (mid, hi) if results[mid][0] else (lo, mid)
    if lo < 0:
        return 0, results.get(0) or trial(0)
    return lo, results[lo]


def _select(design: PointsDesign, ev_of: _Counter) -> tuple[tuple[np.ndarray, ...], np.ndarray, Evaluation]:
    """Sweep every feature in path order, then sweep each again with the others in place:
    kept when it saves points (the work-object pose is better known once all features have
    points), or needed when the feature's tolerances no longer hold (a new neighbouring
    feature turns the motion, hence the timing noise, at its last point)."""
    n = len(design.templates)
    on = [design.requirements.feature == t.index for t in design.templates]
    positions = tuple(np.zeros(0) for _ in design.templates)
    attained = design.reachable.copy()
    ev = ev_of(positions)
    for f in range(n):
        positions, attained, ev = _sweep(design, ev_of, positions, f, attained)
    for _ in range(MAX_PASSES):
        changed = False
        for f in range(n):
            needed = not _met(ev, attained & on[f])
            trial, trial_attained, trial_ev = _sweep(design, ev_of, positions, f, attained)
            same_goal = np.array_equal(trial_attained & ~on[f], attained & ~on[f])
            if needed or (same_goal and np.array_equal(trial_attained, attained)
                          and _met(trial_ev, attained) and len(trial[f]) < len(positions[f])):
                positions, attained, ev, changed = trial, trial_attained, trial_ev, True
        if not changed:
            break
    return positions, attained, ev


def _backward(ev_of: _Counter, positions: tuple[np.ndarray, ...], active: np.ndarray,
              ev: Evaluation) -> tuple[tuple[np.ndarray, ...], Evaluation]:
    """Remove every point the others can do without (one pass, path order)."""
    for f in range(len(positions)):
        for at in positions[f].copy():
            trial = _with(positions, f, positions[f][positions[f] != at])
            trial_ev = ev_of(trial)
            if _met(trial_ev, active):
                positions, ev = trial, trial_ev
    return positions, ev


def _trim(design: PointsDesign, ev_of: _Counter, positions: tuple[np.ndarray, ...],
          active: np.ndarray, ev: Evaluation) -> tuple[tuple[np.ndarray, ...], Evaluation]:
    """Move each feature's first and last point inwards while tolerances hold and the run shortens."""
    time_of = lambda pos: run_times(measurement_cell(design, pos))[0]  # noqa: E731
    best_time = time_of(positions)
    for f, t in enumerate(design.templates):
        for end in (0, -1):
            while len(positions[f]) >= 2:
                pos = positions[f]
                a, b = sorted((pos[end], pos[1] if end == 0 else pos[-2]))
                between = t.candidates[(t.candidates > a + 1e-9) & (t.candidates < b - 1e-9)]
                if not len(between):
                    break
                moved = pos.copy()
                moved[end] = between[0] if end == 0 else between[-1]
                trial = _with(positions, f, moved)
                trial_time = time_of(trial)
                if trial_time >= best_time:
                    break
                trial_ev = ev_of(trial)
                if not _met(trial_ev, active):
                    break
                positions, ev, best_time = trial, trial_ev, trial_time
    return positions, ev


def _plan(method: str, design: PointsDesign, positions: tuple[np.ndarray, ...], ev: Evaluation,
          attained: np.ndarray, evaluations: int, start: float) -> PointsPlan:
    cell = layout_cell(design, positions)
    ordered = tuple(np.array([p.at for p in cell.measurement.points if p.feature == t.name])
                    for t in design.templates)
    flyby, stop = run_times(cell)
    return PointsPlan(method, design, ordered, cell, ev, attained, flyby, stop, evaluations,
                      time.perf_counter() - start)


def plan_points(design: PointsDesign) -> PointsPlan:
    """The fewest correction points (greedy experiment design) that meet the requirements."""
    start = time.perf_counter()
    ev_of = _Counter(design)
    positions, attained, ev = _select(design, ev_of)
    kept = attained & (ev.ratio <= 1.0)  # the rest (no correction point can reach them) is reported
    positions, ev = _backward(ev_of, positions, kept, ev)
    positions, ev = _trim(design, ev_of, positions, kept, ev)
    return _plan("planned", design, positions, ev, attained, ev_of.count, start)


def even_positions(design: PointsDesign, per_metre: float) -> tuple[np.ndarray, ...]:
    """Evenly spaced points over each template's span, at least ``per_metre`` per metre.

    ``ceil(span * per_metre) + 1`` points from ``lo`` to ``hi`` (one on a zero span).
    """
    out = []
    for t in design.templates:
        span = t.hi - t.lo
        n = 1 if span <= 0.0 else int(math.ceil(span * per_metre - 1e-9)) + 1
        out.append(np.linspace(t.lo, t.hi, n) if n > 1 else np.array([0.5 * (t.lo + t.hi)]))
    return tuple(out)


def plan_even(design: PointsDesign, attained: np.ndarray | None = None) -> PointsPlan:
    """The lowest even density (one for all features) meeting the ``attained`` points
    (default: the reachable ones), by bisection over densities; the densest candidate
    grid if none does."""
    start = time.perf_counter()
    ev_of = _Counter(design)
    active = design.reachable if attained is None else attained
    spans = [t.hi - t.lo for t in design.templates]
    densities = np.geomspace(0.5 / max(*spans, design.candidate_step), 1.0 / design.candidate_step, 160)
    lo, hi = 0, len(densities) - 1
    ev_hi = ev_of(even_positions(design, densities[hi]))
    if _met(ev_hi, active):
        while hi - lo > 1:
            mid = (lo + hi) // 2
            ev_mid = ev_of(even_positions(design, densities[mid]))
            if _met(ev_mid, active):
                hi, ev_hi = mid, ev_mid
            else:
                lo = mid
    return _plan("even", design, even_positions(design, densities[hi]), ev_hi, active, ev_of.count, start)


def cell_plan(design: PointsDesign) -> PointsPlan:
    """The cell's own correction points, evaluated like a plan (for comparison)."""
    start = time.perf_counter()
    pos = tuple(np.array([p.at for p in design.cell.measurement.points if p.feature == t.name])
                for t in design.templates)
    return _plan("cell", design, pos, evaluate(design, pos), design.reachable, 1, start)
