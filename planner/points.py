"""Correction-point planning: how many correction points, and where (paper sec. 6).

An offline system samples the path at discrete correction points; between them the
correction is a prediction. This module chooses the points of the measurement program so
that every application point meets its tolerance at a stated confidence with as few points,
and as short a measurement run, as it can.

**Criterion.** The joint estimate is linear-Gaussian (docs/estimation.md), so its posterior
covariance depends only on where the points are, which DOFs they train and their noise, not
on measured values. :func:`evaluate` builds the estimation problem of a candidate layout with
zero measurements (the per-point eq. 8 noise model of :mod:`pathcorr.noise` with the training
of a representative point of each feature, :func:`feature_models`), solves
it with :func:`estimation.estimate` and predicts the covariance at every application point
(:meth:`estimation.Estimate.predict`), moved to the TCP by the lever arm. An application point
is judged in the directions the measurement corrects: the trained translational DOFs of its
feature (across the seam: y, z of the feature frame; along the seam nothing is measured). Its
error covariance there is the correction's plus the robot's accuracy prior, ``a / sqrt(3)``
per axis with ``a`` the repeatability if the measuring robot applies and the absolute accuracy
otherwise (as :mod:`planner.distribute`). The point is *inside its tolerance t at confidence
P* when ``lambda_max * chi2_k(P) <= t^2`` (``k`` the judged DOFs): then the ball of radius
``t`` holds at least ``P`` of the error (exact for an isotropic error, conservative otherwise).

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

Units: SI (m, s) inside; the cell file written by :func:`planned_cell_data` speaks mm and deg.
"""

from __future__ import annotations

import copy
import json
import math
import os
import re
import time
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np
from scipy.stats import chi2

from estimation import EstimationSettings, estimate, measurement_covariance
from pathcorr.cell import R_FEATURE_SENSOR, Cell, CorrectionPoint
from pathcorr.errors import PlanningError
from pathcorr.geometry import dof_indices, inverse, kuka_abc_from_rotation, skew
from pathcorr.noise import motion_directions, noise_figures
from pathcorr.pipeline import Features, PointCorrections, estimation_problem
from pathcorr.simulation.motion import FlyByPath
from pathcorr.training import PointTraining

DEFAULT_CONFIDENCE = 0.95
"""Default probability that an application point's error lies inside its tolerance."""
CANDIDATE_STEP = 0.01
"""Spacing (m) of the candidate positions along each feature."""
MAX_PASSES = 3
"""Extra sweeps over the features once every feature has points."""
SETTINGS = EstimationSettings(robust="none")
JUDGED_DEFAULT = ("y", "z")
"""Judged DOFs of application points on a feature without correction points (across the seam)."""


@dataclass(frozen=True)
class FeatureTemplate:
    """How correction points are made on one feature, from the cell's own points there.

    ``lo``..``hi`` (m) is the span the cell's points cover (where candidates may go);
    ``candidates`` (K,) m the grid in it and ``frames`` (K, 4, 4) the feature frames there;
    DOFs, elemental moves, speed and ``T_feature_tcp`` (4, 4, the sensor-TCP pose in the
    feature frame: the tilt) are those of the cell's middle point on the feature;
    ``zone_inner`` / ``zone_end`` (m) the fly-by radius of inner points and of the first and
    last; ``ascending``: the path runs towards larger arclength.

    The eq. 8 noise of a point (:func:`pathcorr.noise.correction_covariances`) is
    ``noise_base + sum_ij u_i u_j noise_motion[i, j]`` (training frame) for its unit motion
    direction ``u``: the trigger timing acts along the motion. The quadratic form is taken
    from :func:`estimation.measurement_covariance` at six directions (:func:`_noise_form`),
    so a layout's noise is one einsum instead of one call per point.
    """

    name: str
    index: int
    prefix: str
    lo: float
    hi: float
    candidates: np.ndarray
    dofs: tuple[str, ...]
    steps: np.ndarray
    speed: float
    zone_inner: float
    zone_end: float
    ascending: bool
    T_feature_tcp: np.ndarray
    frames: np.ndarray
    noise_base: np.ndarray
    noise_motion: np.ndarray

    def frame_at(self, cell: Cell, at: float) -> np.ndarray:
        """``T_wobj_feature`` (4, 4) at ``at`` m: from the candidate grid, or computed."""
        k = min(int(np.searchsorted(self.candidates, at)), len(self.candidates) - 1)
        if abs(self.candidates[k] - at) < 1e-12:
            return self.frames[k]
        return cell.workobject.feature(self.name).frame_at(at)

    def noise(self, directions: np.ndarray) -> np.ndarray:
        """Eq. 8 noise (n, 6, 6) of points with unit motion directions (n, 3), training frame."""
        return self.noise_base + np.einsum("ni,nj,ijkl->nkl", directions, directions, self.noise_motion)


@dataclass(frozen=True)
class Requirements:
    """The application points to satisfy (Q of them), in program order.

    ``feature`` (Q,) int, ``arclength`` (Q,) m, ``p_feature`` (Q, 3) m (wobj) say where the
    estimate is asked; ``lever`` (Q, 6, 6) moves a correction there to the TCP; ``axes``
    (Q, 3, 3) the judged directions (wobj axes, zero columns for unjudged ones) and ``dims``
    (Q,) their number; ``robot_sigma`` (Q,) m per axis; ``target`` (Q,) m.
    """

    program: tuple[str, ...]
    name: tuple[str, ...]
    feature: np.ndarray
    arclength: np.ndarray
    p_feature: np.ndarray
    lever: np.ndarray
    axes: np.ndarray
    dims: np.ndarray
    robot_sigma: np.ndarray
    target: np.ndarray


@dataclass(frozen=True)
class PointsDesign:
    """A planning problem: the cell, one template per feature with points, the requirements.

    ``quantile`` (Q,) is ``sqrt(chi2_k(confidence))`` per application point; ``reachable``
    (Q,) says whether the robot's accuracy alone leaves room inside the tolerance.
    """

    cell: Cell
    templates: tuple[FeatureTemplate, ...]
    requirements: Requirements
    confidence: float
    quantile: np.ndarray
    candidate_step: float

    @property
    def reachable(self) -> np.ndarray:
        """(Q,) bool: the robot's accuracy alone stays inside the tolerance at the confidence."""
        req = self.requirements
        return self.quantile * req.robot_sigma < req.target


@dataclass(frozen=True)
class Evaluation:
    """Predicted errors (Q,) of a layout at the requirement points (m).

    ``correction_sigma``: 1-sigma of the correction alone along its worst judged axis;
    ``correction_rms``: its predicted RMS error norm over the judged axes;
    ``sigma``: the worst-axis 1-sigma with the robot's accuracy; ``error``: the radius
    holding the confidence (``quantile * sigma``); ``ratio``: ``error / target``.
    """

    correction_sigma: np.ndarray
    correction_rms: np.ndarray
    sigma: np.ndarray
    error: np.ndarray
    ratio: np.ndarray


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


def feature_models(cell: Cell, seed: int | None = None) -> dict[str, tuple[PointTraining, np.ndarray]]:
    """Training and feature noise (3, 3) of a representative point per feature of ``cell``.

    Trains the cell's measurement program on the simulator (seeded: the cell's seed by
    default) and keeps, per feature, its middle correction point. On one feature every
    point sees the same section from the same relative pose, so one training stands for all.
    """
    from pathcorr.simulation.controller import train_station
    from pathcorr.simulation.sensor_source import SimulatedSensor

    station = train_station(cell, SimulatedSensor(cell, seed))
    out = {}
    for name in _path_features(cell):
        idx = [i for i, p in enumerate(cell.measurement.points) if p.feature == name]
        mid = idx[len(idx) // 2]
        out[name] = (station.trainings[mid], station.feature_noise[mid])
    return out


def _path_features(cell: Cell) -> list[str]:
    names: list[str] = []
    for p in cell.measurement.points:
        if p.feature not in names:
            names.append(p.feature)
    return names


def _prefix(names: list[str], feature: str) -> str:
    common = os.path.commonprefix(names).rstrip("0123456789")
    return common or f"{feature}_"


def _templates(cell: Cell, models: dict, step: float) -> tuple[FeatureTemplate, ...]:
    points = cell.measurement.points
    out = []
    for name in _path_features(cell):
        if name not in models:
            raise PlanningError(f"no training model for feature {name!r}; models given for: "
                                f"{', '.join(sorted(models)) or 'none'}")
        idx = [i for i, p in enumerate(points) if p.feature == name]
        ats = np.array([points[i].at for i in idx])
        mid = points[idx[len(idx) // 2]]
        lo, hi = float(ats.min()), float(ats.max())
        grid = np.round(lo + step * np.arange(int(math.floor((hi - lo) / step + 1e-9)) + 1), 12)
        # the span's end is a candidate too, at least half a step from the grid's last
        candidates = np.append(grid[:-1], hi) if hi - grid[-1] < 0.5 * step else np.append(grid, hi)
        zone_end = min(points[idx[0]].zone, points[idx[-1]].zone)
        feature = cell.workobject.feature(name)
        base, motion = _noise_form(cell, mid, *models[name])
        out.append(FeatureTemplate(
            name=name, index=cell.workobject.feature_index(name),
            prefix=_prefix([points[i].name for i in idx], name), lo=lo, hi=hi,
            candidates=candidates, dofs=mid.dofs, steps=mid.steps,
            speed=mid.speed, zone_inner=mid.zone if len(idx) >= 3 else zone_end,
            zone_end=zone_end, ascending=bool(ats[-1] >= ats[0]),
            T_feature_tcp=inverse(mid.T_wobj_feature) @ mid.T_wobj_tcp,
            frames=np.stack([feature.frame_at(float(a)) for a in candidates]),
            noise_base=base, noise_motion=motion))
    prefixes = [t.prefix for t in out]
    if len(set(prefixes)) != len(prefixes):
        out = [replace(t, prefix=f"{t.name}_") for t in out]
    return tuple(out)


def _noise_form(cell: Cell, point: CorrectionPoint, training: PointTraining,
                sigma_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(base (6, 6), motion (3, 3, 6, 6))`` of the eq. 8 noise of ``point`` (see
    :class:`FeatureTemplate`), with the noise figures :func:`correction_covariances` uses."""
    rep, timing = noise_figures(cell)
    idx = dof_indices(point.dofs)

    def cov(speed: float, u: np.ndarray) -> np.ndarray:
        return measurement_covariance(training.J, 2.0 * np.asarray(sigma_s), rep, speed, timing,
                                      u / np.linalg.norm(u), idx)

    eye = np.eye(3)
    base = cov(0.0, eye[0])
    diag = [cov(point.speed, eye[i]) - base for i in range(3)]
    motion = np.empty((3, 3, 6, 6))
    for i in range(3):
        for j in range(3):
            motion[i, j] = diag[i] if i == j else \
                cov(point.speed, eye[i] + eye[j]) - base - 0.5 * (diag[i] + diag[j])
    return base, motion


def _lever(offset: np.ndarray) -> np.ndarray:
    """(Q, 6, 6): correction at a reference point -> at a TCP ``offset`` (Q, 3) m away."""
    out = np.broadcast_to(np.eye(6), (len(offset), 6, 6)).copy()
    out[:, :3, 3:] = -np.stack([skew(o) for o in offset]).reshape(-1, 3, 3)
    return out


def _judged_axes(cell: Cell, feature: str, R_wobj_feature: np.ndarray) -> np.ndarray:
    """(3, 3) wobj axes of the feature's trained translational DOFs (zero columns elsewhere)."""
    dofs = {d for p in cell.measurement.points if p.feature == feature for d in p.dofs} or set(JUDGED_DEFAULT)
    axes = np.zeros((3, 3))
    for k in dof_indices([d for d in ("x", "y", "z") if d in dofs]):
        axes[:, k] = R_wobj_feature[:, k]
    return axes


def _dims(axes: np.ndarray) -> np.ndarray:
    """Number of judged directions (Q,) of axes (Q, 3, 3) (zero columns are unjudged)."""
    return np.count_nonzero(np.abs(axes).sum(axis=1) > 0, axis=1)


def requirements(cell: Cell, target: float | None = None) -> Requirements:
    """The application points of ``cell`` with their tolerance: ``target`` (m) for all, or
    each robot's ``process_tolerance``."""
    if target is not None and not (math.isfinite(target) and target > 0.0):
        raise PlanningError(f"target must be a positive length in m, got {target!r}")
    rows = []
    for prog in cell.applications:
        robot = cell.robot(prog.robot)
        a = robot.accuracy.repeatability if robot.name == cell.sensor.robot else robot.accuracy.absolute
        for p in prog.points:
            axes = _judged_axes(cell, p.feature, p.T_wobj_feature[:3, :3])
            rows.append((prog.name, p.name, cell.workobject.feature_index(p.feature), p.at,
                         p.T_wobj_feature[:3, 3], p.T_wobj_tcp[:3, 3] - p.T_wobj_feature[:3, 3], axes,
                         a / math.sqrt(3.0), robot.process_tolerance if target is None else target))
    if not rows:
        raise PlanningError(f"cell {cell.name!r} has no application points to plan for")
    prog, name, feature, at, p, offset, axes, sigma, tol = zip(*rows, strict=True)
    axes = np.array(axes)
    return Requirements(prog, name, np.array(feature), np.array(at), np.array(p), _lever(np.array(offset)),
                        axes, _dims(axes), np.array(sigma), np.array(tol, dtype=float))


def make_design(cell: Cell, target: float | None = None, confidence: float = DEFAULT_CONFIDENCE,
                models: dict | None = None, seed: int | None = None,
                candidate_step: float = CANDIDATE_STEP) -> PointsDesign:
    """The planning problem of ``cell``: templates, requirements and quantiles.

    ``target`` (m) overrides every robot's process tolerance; ``models`` (from
    :func:`feature_models`, trained on the simulator with ``seed`` when not given) may come
    from another cell with the same features, sections and tilts.
    """
    if not 0.0 < confidence < 1.0:
        raise PlanningError(f"confidence must be in (0, 1), got {confidence!r}")
    if not candidate_step > 0.0:
        raise PlanningError(f"candidate_step must be > 0 m, got {candidate_step!r}")
    models = feature_models(cell, seed) if models is None else models
    req = requirements(cell, target)
    return PointsDesign(cell, _templates(cell, models, candidate_step), req, confidence,
                        np.sqrt(chi2.ppf(confidence, req.dims)), candidate_step)


def layout_cell(design: PointsDesign, positions: tuple[np.ndarray, ...]) -> Cell:
    """The design's cell with correction points at ``positions`` (per template, m).

    Points are named template prefix + 2-digit index in path order; application points take
    the joint estimate at their position (named ``correction_point`` links are dropped, as
    are explicit simulated deviations, which name the old points).
    """
    cell = design.cell
    apps = tuple(replace(a, points=tuple(replace(p, correction_point=None) for p in a.points))
                 for a in cell.applications)
    return replace(_measurement_cell(design, positions), applications=apps,
                   simulation=replace(cell.simulation, deviations=None))


def _measurement_cell(design: PointsDesign, positions: tuple[np.ndarray, ...]) -> Cell:
    """The design's cell with only its measurement program replaced (see :func:`layout_cell`)."""
    cell, points = design.cell, []
    for t, pos in zip(design.templates, positions, strict=True):
        pos = np.sort(np.asarray(pos, dtype=float))
        pos = pos if t.ascending else pos[::-1]
        for k, at in enumerate(pos):
            T_f = t.frame_at(cell, float(at))
            zone = t.zone_end if k in (0, len(pos) - 1) else t.zone_inner
            points.append(CorrectionPoint(f"{t.prefix}{k + 1:02d}", t.name, float(at), t.dofs, t.steps,
                                          zone, t.speed, T_f @ t.T_feature_tcp, T_f))
    return replace(cell, measurement=replace(cell.measurement, points=tuple(points)))


def run_times(cell: Cell) -> tuple[float, float]:
    """Motion time (s) of the cell's measurement program: fly-by, and with exact stops."""
    points = cell.measurement.points
    if len(points) < 2:
        return 0.0, 0.0
    path = FlyByPath(np.stack([p.T_wobj_tcp for p in points]), np.array([p.zone for p in points]),
                     np.array([p.speed for p in points]))
    return path.flyby_time(), path.stop_and_go_time()


def _zero_run(design: PointsDesign, cell: Cell) -> tuple[Cell, PointCorrections, np.ndarray]:
    """Per-point corrections of a run without measured values, and their noise."""
    points = cell.measurement.points
    valid = len(points) > 0
    if not valid:  # no point: one unmeasured placeholder, the estimate is the prior
        t = design.templates[0]
        cell = _measurement_cell(design, tuple(np.array([t.lo]) if i == 0 else np.zeros(0)
                                               for i in range(len(design.templates))))
        points = cell.measurement.points
    n = len(points)
    names = np.array([p.feature for p in points])
    directions = motion_directions(cell)
    noise = np.empty((n, 6, 6))
    for t in design.templates:
        sel = names == t.name
        noise[sel] = t.noise(directions[sel])
    dx = np.zeros((n, 6)) if valid else np.full((n, 6), np.nan)
    features = Features(np.zeros((n, 3)), np.full(n, valid), ("",) * n, np.zeros(n))
    R = np.stack([p.R_wobj_train for p in points])
    return cell, PointCorrections(features, np.zeros((n, 6)), dx, dx, R), noise


def evaluate(design: PointsDesign, positions: tuple[np.ndarray, ...],
             at: Requirements | None = None) -> Evaluation:
    """Predicted errors of a layout at the design's requirement points (or at ``at``)."""
    req = design.requirements if at is None else at
    cell, corrections, noise = _zero_run(design, _measurement_cell(design, positions))
    est = estimate(estimation_problem(cell, corrections, noise), SETTINGS)
    _, cov = est.predict(req.feature, req.arclength, req.p_feature)
    cov = (req.lever @ cov @ np.swapaxes(req.lever, 1, 2))[:, :3, :3]
    judged = np.swapaxes(req.axes, 1, 2) @ cov @ req.axes
    used = np.swapaxes(req.axes, 1, 2) @ req.axes
    corr = np.sqrt(np.maximum(np.linalg.eigvalsh(judged)[:, -1], 0.0))
    corr_rms = np.sqrt(np.maximum(np.trace(judged, axis1=1, axis2=2), 0.0))
    sigma = np.sqrt(np.linalg.eigvalsh(judged + req.robot_sigma[:, None, None] ** 2 * used)[:, -1])
    quantile = np.sqrt(chi2.ppf(design.confidence, np.maximum(req.dims, 1)))
    error = quantile * sigma
    return Evaluation(corr, corr_rms, sigma, error, error / req.target)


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
    time_of = lambda pos: run_times(_measurement_cell(design, pos))[0]  # noqa: E731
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


def requirements_at(cell: Cell, features: list[str], at: np.ndarray) -> Requirements:
    """Query points on ``features`` at arclengths ``at`` (m): judged like application points,
    at their feature point, without a robot (``robot_sigma`` 0) and without a tolerance."""
    rows = []
    for name, s in zip(features, at, strict=True):
        T_f = cell.workobject.feature(name).frame_at(float(s))
        rows.append((cell.workobject.feature_index(name), float(s), T_f[:3, 3],
                     _judged_axes(cell, name, T_f[:3, :3])))
    index, arclength, p, axes = (np.array(v) for v in zip(*rows, strict=True))
    n = len(arclength)
    return Requirements(("",) * n, tuple(features), index, arclength, p, _lever(np.zeros((n, 3))), axes,
                        _dims(axes), np.zeros(n), np.full(n, np.inf))


def feature_profile(plan: PointsPlan, step: float = 0.01) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Predicted 1-sigma correction error (m, worst judged axis, without the robot) along
    each planned feature: ``{feature: (arclength (K,) m, sigma (K,) m)}`` every ``step`` m."""
    cell, names, ats = plan.design.cell, [], []
    for t in plan.design.templates:
        length = cell.workobject.feature(t.name).length
        grid = np.append(np.arange(0.0, length, step), length)
        names += [t.name] * len(grid)
        ats.append(grid)
    at = np.concatenate(ats)
    sigma = evaluate(plan.design, plan.positions, at=requirements_at(cell, names, at)).correction_sigma
    names = np.array(names)
    return {t.name: (at[names == t.name], sigma[names == t.name]) for t in plan.design.templates}


def plan_report(plan: PointsPlan, others: tuple[PointsPlan, ...] = ()) -> str:
    """The plan for people: requirements per program, the layouts compared, the chosen
    points and the predicted error along each feature (mm, s)."""
    from pathcorr.report import table

    design, req, ev = plan.design, plan.design.requirements, plan.evaluation
    cell = design.cell
    pct = f"{design.confidence * 100:g} %"
    out = [f"correction-point plan for cell {cell.name!r} ({cell.source})",
           f"criterion: each application point's error across its seam (the trained translational "
           f"DOFs) inside its tolerance with probability >= {pct}: joint estimate + robot accuracy"]
    rows = []
    for prog in cell.applications:
        m = np.array(req.program) == prog.name
        robot = cell.robot(prog.robot)
        own = robot.name == cell.sensor.robot
        a = robot.accuracy.repeatability if own else robot.accuracy.absolute
        floor = design.quantile[m] * req.robot_sigma[m]
        rows.append([prog.name, robot.name, "repeatability" if own else "absolute", a * 1e3,
                     float(req.target[m].max() * 1e3), float(floor.max() * 1e3), int(m.sum()),
                     int(plan.attained[m].sum()), int(plan.met[m].sum()), float(ev.error[m].max() * 1e3)])
    out += ["", table(["program", "robot", "accuracy", "[mm]", "tolerance [mm]", f"robot alone @{pct} [mm]",
                       "points", "planned for", "met", f"worst error @{pct} [mm]"], rows)]
    unreachable = ~design.reachable
    if unreachable.any():
        out.append(f"{int(unreachable.sum())} application points cannot meet their tolerance whatever "
                   f"the correction points: their robot's accuracy alone exceeds it")
    rows = []
    for p in (plan, *others):
        span = sum(t.hi - t.lo for t in design.templates)
        r = p.evaluation.ratio[plan.attained]
        rows.append([p.method, p.count, p.count / span if span > 0 else float("nan"), p.flyby_time,
                     p.stop_time, float(r.max(initial=0.0)), "yes" if np.all(r <= 1.0 + 1e-9) else "no"])
    out += ["", table(["layout", "points", "per metre", "fly-by run [s]", "stop-and-go run [s]",
                       "worst error / tolerance", "all met"], rows)]
    rows = []
    for t, pos in zip(design.templates, plan.positions, strict=True):
        on = req.feature == t.index
        gaps = np.diff(np.sort(pos)) * 1e3
        rows.append([t.name, len(pos), f"{t.lo * 1e3:.0f}..{t.hi * 1e3:.0f}",
                     f"{gaps.min():.0f}..{gaps.max():.0f}" if len(gaps) else "-",
                     float(ev.error[on & plan.attained].max(initial=0.0) * 1e3),
                     float(ev.ratio[on & plan.attained].max(initial=0.0))])
    out += ["", table(["feature", "points", "candidates [mm]", "spacing [mm]",
                       f"worst error @{pct} [mm] (planned-for points)", "worst error / tolerance"], rows)]
    out += ["", "chosen points (path order, arclength in mm):"]
    for t, pos in zip(design.templates, plan.positions, strict=True):
        names = [p.name for p in plan.cell.measurement.points if p.feature == t.name]
        out.append(f"  {t.name}: " + (", ".join(f"{n} {a * 1e3:.0f}" for n, a in zip(names, pos, strict=True))
                                      or "none"))
    out += ["", "predicted 1-sigma correction error across the seam along each feature, without the "
                "robot (largest in each 100 mm, mm):"]
    for name, (at, sigma) in feature_profile(plan).items():
        bins = np.floor(at / 0.1 + 1e-9).astype(int)
        out.append(f"  {name}: " + "  ".join(f"{100 * b}-: {sigma[bins == b].max() * 1e3:.3f}"
                                             for b in np.unique(bins)))
    return "\n".join(out)


def planned_cell_text(source_text: str, plan: PointsPlan, source_dir: Path, out_dir: Path) -> str:
    """The cell file (TOML text) ``source_text`` with the plan's correction points, to be
    written in ``out_dir`` (see :func:`planned_cell_data`; the source's comments are not kept)."""
    import tomllib

    design = plan.design
    targets = sorted({f"{t * 1e3:g}" for t in design.requirements.target})
    header = (f"Written by 'pathcorr plan points' from {design.cell.source}: {plan.count} correction "
              f"points,\nfor application tolerances of {', '.join(targets)} mm at "
              f"{design.confidence * 100:g} % confidence.\nThe source file's comments are not kept.")
    return dumps_toml(planned_cell_data(tomllib.loads(source_text), plan, source_dir, out_dir), header)


def planned_cell_data(data: dict, plan: PointsPlan, source_dir: Path, out_dir: Path) -> dict:
    """The parsed cell file ``data`` with the plan's correction points (a new dict).

    The measurement program's ``series`` and ``points`` become one ``points`` table per
    planned point with every per-point field written out (mm, deg); ``correction_point``
    links of application points and ``simulation.deviations`` (which name the old points)
    are dropped; relative URDF paths are rewritten from ``source_dir`` to ``out_dir``.
    """
    new = copy.deepcopy(data)
    measure = new["programs"]["measure"]
    measure.pop("series", None)
    measure["points"] = [_point_table(p) for p in plan.cell.measurement.points]
    for name, prog in new["programs"].items():
        if name != "measure":
            for entry in prog.get("points", []) + prog.get("series", []):
                entry.pop("correction_point", None)
    new.get("simulation", {}).pop("deviations", None)
    for robot in new.get("robots", {}).values():
        kin = robot.get("kinematics", {})
        if kin.get("type") == "urdf" and not Path(kin["urdf"]).is_absolute():
            kin["urdf"] = os.path.relpath(Path(source_dir) / kin["urdf"], out_dir)
    return new


def _point_table(p: CorrectionPoint) -> dict:
    M = R_FEATURE_SENSOR @ (inverse(p.T_wobj_feature) @ p.T_wobj_tcp)[:3, :3]
    abc = kuka_abc_from_rotation(M)
    out = {"name": p.name, "feature": p.feature, "at_mm": round(p.at * 1e3, 6), "dofs": list(p.dofs)}
    rotational = [d in ("rx", "ry", "rz") for d in p.dofs]
    if not all(rotational):
        out["step_mm"] = round(float(p.steps[np.flatnonzero(~np.array(rotational))[0]]) * 1e3, 9)
    if any(rotational):
        out["step_deg"] = round(float(np.degrees(p.steps[np.flatnonzero(rotational)[0]])), 9)
    out |= {"zone_mm": round(p.zone * 1e3, 6), "speed_mm_s": round(p.speed * 1e3, 6),
            "tilt_deg": [round(float(v), 9) + 0.0 for v in (abc[2], abc[1], abc[0])]}
    return out


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _string(v: str) -> str:
    """A TOML basic string: JSON escapes every control character but DEL, which TOML forbids too."""
    return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")


def _key(k: str) -> str:
    return k if _BARE_KEY.fullmatch(k) else _string(k)


def _value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise PlanningError(f"cannot write the non-finite number {v!r} to a cell file")
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise PlanningError(f"cannot write a {type(v).__name__} to a cell file")


def _is_table_array(v: object) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def _emit(table: dict, path: list[str], lines: list[str]) -> None:
    for k, v in table.items():
        if not isinstance(v, dict) and not _is_table_array(v):
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in table.items():
        if isinstance(v, dict):
            lines += ["", "[" + ".".join(_key(p) for p in [*path, k]) + "]"]
            _emit(v, [*path, k], lines)
        elif _is_table_array(v):
            for entry in v:
                lines += ["", "[[" + ".".join(_key(p) for p in [*path, k]) + "]]"]
                _emit(entry, [*path, k], lines)


def dumps_toml(data: dict, header: str = "") -> str:
    """TOML text of a parsed cell file ``data`` (tables, arrays of tables, strings, numbers,
    booleans, arrays); ``tomllib.loads`` gives ``data`` back. ``header`` lines become comments."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    _emit(data, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"
