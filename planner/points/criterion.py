"""The criterion of correction-point planning: what a layout of correction points achieves.

**Criterion.** The joint estimate is linear-Gaussian (docs/estimation.md), so its posterior
covariance depends only on where the points are, which DOFs they train and their noise, not
on measured values. :func:`evaluate` builds the estimation problem of a candidate layout with
zero measurements (the per-point eq. 8 noise model of :mod:`pathcorr.correction.point_noise` with the training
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

The layout's cell (:func:`layout_cell`, :func:`measurement_cell`) is what is evaluated, and
its measurement run's time (:func:`run_times`) is the planning's second goal.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import chi2

from estimation import EstimationSettings, estimate
from pathcorr.cell.model import Cell, CorrectionPoint
from pathcorr.correction.pipeline import Features, PointCorrections, estimation_problem
from pathcorr.correction.point_noise import motion_directions
from pathcorr.simulation.motion import FlyByPath

from .design import PointsDesign, Requirements

SETTINGS = EstimationSettings(robust="none")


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


def layout_cell(design: PointsDesign, positions: tuple[np.ndarray, ...]) -> Cell:
    """The design's cell with correction points at ``positions`` (per template, m).

    Points are named template prefix + 2-digit index in path order; application points take
    the joint estimate at their position (named ``correction_point`` links are dropped, as
    are explicit simulated deviations, which name the old points).
    """
    cell = design.cell
    apps = tuple(replace(a, points=tuple(replace(p, correction_point=None) for p in a.points))
                 for a in cell.applications)
    return replace(measurement_cell(design, positions), applications=apps,
                   simulation=replace(cell.simulation, deviations=None))


def measurement_cell(design: PointsDesign, positions: tuple[np.ndarray, ...]) -> Cell:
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
        cell = measurement_cell(design, tuple(np.array([t.lo]) if i == 0 else np.zeros(0)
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
    cell, corrections, noise = _zero_run(design, measurement_cell(design, positions))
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
