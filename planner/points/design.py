"""The planning problem of correction-point planning: where points may go, what they must meet.

A :class:`PointsDesign` (:func:`make_design`) holds one :class:`FeatureTemplate` per feature
with correction points (the candidate positions, DOFs, moves, tilt and eq. 8 noise model,
taken from the cell's own points there and a representative training, :func:`feature_models`)
and the :class:`Requirements`: the application points with the directions they are judged in,
their robot's accuracy and their tolerance. Units: SI (m, s).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import chi2

from estimation import measurement_covariance
from pathcorr.cell.model import Cell, CorrectionPoint
from pathcorr.correction.point_noise import noise_figures
from pathcorr.correction.training import PointTraining
from pathcorr.errors import PlanningError
from pathcorr.geometry import dof_indices, inverse, skew

DEFAULT_CONFIDENCE = 0.95
"""Default probability that an application point's error lies inside its tolerance."""
CANDIDATE_STEP = 0.01
"""Spacing (m) of the candidate positions along each feature."""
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

    The eq. 8 noise of a point (:func:`pathcorr.correction.point_noise.correction_covariances`) is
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
