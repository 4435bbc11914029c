"""The correction pipeline, from profiles and reported poses to per-point corrections.

The same functions run on the simulator, on a live cell through the robot interface, and
on an archived run: they take what a cell reports (profiles, reported poses) and the cell
model, never the truth.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from estimation import Estimate, EstimationProblem, EstimationSettings, PriorGraph, estimate, prepare_prior
from estimation.consistency import Consistency, check, inflated
from pathcorr.cell.model import Cell
from pathcorr.correction.extraction import extraction_params, section_kind
from pathcorr.correction.isolation import gate_offsets, gate_range, mark_failed
from pathcorr.correction.pointwise import (
    BEYOND_TRAINING,
    CorrectionModel,
    apply,
    range_ratio,
)
from pathcorr.correction.training_check import TrainingConsistency
from pathcorr.errors import EstimationError, TrainingError
from pathcorr.features import extract_batch
from pathcorr.geometry import correction_between, dof_indices, rotate_correction


@dataclass(frozen=True)
class RawRun:
    """One measurement run as a cell reports it (no truth inside): the pipeline's input.

    ``profiles`` (N, n, 2) [y, z] m in the sensor frame; ``T_wobj_tcp`` (N, 4, 4) the
    reported sensor-TCP poses at the triggers (nominal wobj frame); ``trigger_time`` (N,) s;
    ``motion_time`` s of the whole program.
    """

    profiles: np.ndarray
    T_wobj_tcp: np.ndarray
    trigger_time: np.ndarray
    motion_time: float


@dataclass(frozen=True)
class Features:
    """Feature values of the N correction points of a run.

    ``values`` (N, 3) in the sensor frame (m, rad), NaN where ``ok`` is False; ``reason``
    says why a feature was not found; ``rms`` (N,) fit residual in m. ``sigma`` (N,) m and
    ``angle_sigma`` (N,) rad: the extractor's predicted errors of each feature (NaN where not
    found; None when not extracted here, e.g. archived features); profiles above the
    extractor's ``max_sigma`` / ``max_angle_sigma`` are already ``ok=False`` with the reason.
    """

    values: np.ndarray
    ok: np.ndarray
    reason: tuple[str, ...]
    rms: np.ndarray
    sigma: np.ndarray | None = None
    angle_sigma: np.ndarray | None = None


@dataclass(frozen=True)
class PointCorrections:
    """Per-point corrections of one run (paper eq. 7 and 8), (N, 6) each.

    All in each point's training frame (see :class:`pathcorr.cell.model.CorrectionPoint`):
    ``robot_offset`` is ``x - x0`` at the triggers; rows of points whose feature was not
    found are NaN. :meth:`in_wobj` expresses a result in work-object axes. ``observed``
    (N, 6) bool marks the trained DOFs whose eq. 7/8 value is a measurement; in an
    unobservable or ill-conditioned DOF (False there) the value is unknown, whatever number
    the pseudo-inverse gives, and the joint estimate leaves it out (None: all trained DOFs).
    ``range_ratio`` (N,) is each point's excursion from its training in elemental steps
    (:func:`pathcorr.correction.pointwise.range_ratio`; NaN without a feature, None if not
    computed); above :data:`~pathcorr.correction.pointwise.BEYOND_TRAINING` the point is
    ``beyond_training``.
    """

    features: Features
    robot_offset: np.ndarray
    eq7: np.ndarray
    eq8: np.ndarray
    R_wobj_train: np.ndarray
    observed: np.ndarray | None = None
    range_ratio: np.ndarray | None = None

    @property
    def beyond_training(self) -> np.ndarray:
        """(N,) bool: points measured beyond their trained range (linear model extrapolated)."""
        if self.range_ratio is None:
            return np.zeros(len(self.eq8), dtype=bool)
        return np.nan_to_num(self.range_ratio, nan=0.0) > BEYOND_TRAINING

    def in_wobj(self, dx_train: np.ndarray) -> np.ndarray:
        """Corrections (N, 6) in training frames -> work-object axes."""
        return np.einsum("nij,nkj->nki", self.R_wobj_train, dx_train.reshape(-1, 2, 3)).reshape(-1, 6)


def extract_features(cell: Cell, profiles: np.ndarray) -> Features:
    """Extract the features of all correction points from their profiles (N, n, 2)."""
    n = len(cell.measurement.points)
    if profiles.shape[0] != n:
        raise TrainingError(f"got {profiles.shape[0]} profiles for {n} correction points")
    values, ok, rms = np.full((n, 3), np.nan), np.zeros(n, bool), np.full(n, np.nan)
    sigma, angle_sigma = np.full(n, np.nan), np.full(n, np.nan)
    reason = [""] * n
    groups: dict[tuple, list[int]] = {}
    for i in range(n):
        key = (section_kind(cell, i)[0], tuple(sorted(extraction_params(cell, i).items())))
        groups.setdefault(key, []).append(i)
    for (kind, params), idx in groups.items():
        batch = extract_batch(profiles[idx], kind, **dict(params))
        values[idx], ok[idx], rms[idx] = batch.values, batch.ok, batch.rms
        sigma[idx], angle_sigma[idx] = batch.sigma, batch.angle_sigma
        for j, i in enumerate(idx):
            reason[i] = str(batch.reason[j])
    return Features(values, ok, tuple(reason), rms, sigma, angle_sigma)


def correct_features(cell: Cell, model: CorrectionModel, features: Features,
                     T_wobj_tcp_reported: np.ndarray) -> PointCorrections:
    """Corrections of one run from its features and reported TCP poses (N, 4, 4).

    The entry point of batch recomputation: archived features, a new training (``model``).
    """
    points = cell.measurement.points
    R = np.stack([p.R_wobj_train for p in points])
    offsets = np.stack([
        rotate_correction(p.R_wobj_train.T, correction_between(p.T_wobj_tcp, T))
        for p, T in zip(points, T_wobj_tcp_reported, strict=True)
    ])
    return point_corrections(model, features, offsets, R)


def point_corrections(model: CorrectionModel, features: Features, robot_offset: np.ndarray,
                      R_wobj_train: np.ndarray) -> PointCorrections:
    """Eq. 7/8 of a run's features with robot offsets ``x - x0`` (N, 6), what they observe,
    and their excursion from the training (training frames)."""
    s = features.values
    eq7 = apply(model, s)
    ratio = range_ratio(model, eq7)
    return PointCorrections(features, robot_offset, eq7, apply(model, s, robot_offset), R_wobj_train,
                            model.observed, ratio)


class PriorCache:
    """The estimation's program-only graph (:func:`estimation.prepare_prior`), built once.

    Call it with a run's problem; a problem of another program (other features, positions
    or priors) gets a new graph.
    """

    def __init__(self) -> None:
        self._prior: PriorGraph | None = None

    def __call__(self, problem: EstimationProblem) -> PriorGraph:
        prior = self._prior  # read once: another thread may replace it meanwhile
        if prior is not None:
            try:
                prior.check(problem)
                return prior
            except EstimationError:
                pass
        prior = prepare_prior(problem)
        self._prior = prior
        return prior


PRIOR_FLOOR = 1e-6
"""Smallest prior 1-sigma (m or rad) handed to the estimation: a zero tolerance means 'known'."""


_GEOMETRY: dict[int, tuple[Cell, tuple[np.ndarray, ...]]] = {}
"""Per cell (by identity; at most a few): what :func:`estimation_problem` takes from the cell alone."""


def _problem_geometry(cell: Cell) -> tuple[np.ndarray, ...]:
    """The correction points' ``p_wobj`` (N, 3), feature indices (N,), arclengths (N,) and
    trained DOFs (N, 6) bool of ``cell``, read-only, built once per cell (runs after runs)."""
    kept = _GEOMETRY.get(id(cell))
    if kept is not None and kept[0] is cell:
        return kept[1]
    points, wobj = cell.measurement.points, cell.workobject
    mask = np.zeros((len(points), 6), dtype=bool)
    for i, p in enumerate(points):
        mask[i, dof_indices(p.dofs)] = True
    arrays = (np.array([p.T_wobj_feature[:3, 3] for p in points]),
              np.array([wobj.feature_index(p.feature) for p in points]),
              np.array([p.at for p in points]), mask)
    for a in arrays:
        a.flags.writeable = False
    if len(_GEOMETRY) >= 8:
        _GEOMETRY.pop(next(iter(_GEOMETRY)))
    _GEOMETRY[id(cell)] = (cell, arrays)
    return arrays


def estimation_problem(cell: Cell, corrections: PointCorrections, cov: np.ndarray) -> EstimationProblem:
    """The joint estimation's input from one run's per-point corrections (training frames).

    ``cov`` (N, 6, 6) is their noise (:func:`pathcorr.correction.point_noise.correction_covariances`);
    points whose feature was not found have no measurement, and a point's unobservable or
    ill-conditioned DOFs (``corrections.observed`` False) none either: they enter like
    untrained ones (``dof_mask`` False), so the prior and the neighbours decide them.
    """
    wobj = cell.workobject
    p_wobj, feature, arclength, mask = _problem_geometry(cell)
    dx = corrections.eq8
    valid = np.all(np.isfinite(dx), axis=1)
    if corrections.observed is not None:
        mask = mask & corrections.observed
        valid &= mask.any(axis=1)
    return EstimationProblem(
        p_wobj=p_wobj, feature=feature, arclength=arclength,
        dof_mask=mask,
        dx=np.where(valid[:, None] & mask, dx, 0.0),
        valid=valid,
        cov=cov,
        R_wobj_train=corrections.R_wobj_train,
        placement_sigma=np.maximum(wobj.placement_sigma, PRIOR_FLOOR),
        deviation_sigma=np.maximum(wobj.production_sigma, PRIOR_FLOOR),
        correlation_length=wobj.correlation_length,
        seam_crossing=~mask[:, 0],  # x not measured: the robot stays in the plane x = 0 (estimation.seam)
    )


@dataclass(frozen=True)
class RunResult:
    """Everything the pipeline made of one measurement run.

    ``profiles`` (N, n, 2) and ``T_wobj_tcp_reported`` (N, 4, 4) are its input; the per-point
    ``corrections`` (paper eq. 7/8), the joint ``estimate`` and, per application program,
    the correction ``tables`` sent to the robots are its output; ``consistency`` says whether
    the run's residuals fit the noise model (:mod:`estimation.consistency`; ``estimate`` is the
    inflated one when the cell says ``on_mismatch = "inflate"`` and the run is flagged).
    """

    run_id: int
    workobject: str
    profiles: np.ndarray
    T_wobj_tcp_reported: np.ndarray
    corrections: PointCorrections
    estimate: Estimate
    tables: dict
    consistency: Consistency | None = None


def section_kinds(cell: Cell) -> np.ndarray:
    """(N,) str: the section kind of each correction point's feature (the consistency check's groups)."""
    return np.array([section_kind(cell, i)[0] for i in range(len(cell.measurement.points))])


def refused(tables: dict) -> dict:
    """``tables`` with every row rejected (no correction, sigma 0): a run refused for a model
    mismatch; the reason is its :class:`Consistency` message."""
    return {name: replace(t, rows=tuple(replace(r, status="rejected", correction=np.zeros(6), sigma=0.0,
                                                limit="", clipped_by=0.0, held=False) for r in t.rows))
            for name, t in tables.items()}


def checked(cell: Cell, est: Estimate, prior: PriorGraph | None = None,
            training: TrainingConsistency | None = None) -> tuple[Estimate, Consistency]:
    """The run-level consistency check of ``est`` with the cell's ``[estimation]`` settings
    (``prior``: the estimate's program-only graph, whose whitening rows it reuses), joined
    with its ``training``'s (:mod:`pathcorr.correction.training_check`; a flagged training
    flags the run), and the estimate the tables use: under ``on_mismatch = "inflate"`` a
    flagged run's covariances times :attr:`Consistency.inflation` (the largest flagged scale
    of the run squared)."""
    config = cell.estimation
    rows = prior.whitening(est.problem) if prior is not None else None
    result = check(est, section_kinds(cell), config.consistency_p, rows)
    if training is not None:
        result = result.with_training(training.scale, training.p_value, training.flagged, training.message)
    action = config.on_mismatch if result.flagged else "none"
    if action == "inflate" and result.inflation > 1.0:
        est = inflated(est, result.inflation)
    return est, replace(result, action=action)


def process_run(
    cell: Cell,
    model: CorrectionModel,
    cov: np.ndarray,
    profiles: np.ndarray | None,
    T_wobj_tcp_reported: np.ndarray,
    run_id: int,
    workobject: str,
    settings: EstimationSettings | None = None,
    distribute: Callable[[Estimate], dict] | None = None,
    features: Features | None = None,
    prior_for: Callable[[EstimationProblem], PriorGraph] | None = None,
    failed: Mapping[int, str] | None = None,
    training: TrainingConsistency | None = None,
) -> RunResult:
    """The whole pipeline on one run: features, eq. 8, joint estimate, per-robot tables.

    ``model`` and ``cov`` (N, 6, 6; :func:`pathcorr.correction.point_noise.correction_covariances`) come from
    the trainings; ``distribute`` turns the estimate into the per-program tables (the
    planner; none without application programs). Give ``features`` instead of ``profiles``
    to start from already extracted features (batch recomputation). ``prior_for(problem)``
    gives the estimation's program-only graph, prepared once per cell by the caller.
    ``failed`` maps points that failed before the run's profiles (untrained, not reached) to
    their reasons; ``training`` is the trainings' own check (:func:`checked`); those and the
    points whose reported pose is absurd
    (:func:`pathcorr.correction.isolation.gate_offsets`) have no measurement: the estimate
    fills them, ``corrections.features.reason`` says why.
    """
    if features is None:
        features = extract_features(cell, profiles)
    corrections = correct_features(cell, model, features, T_wobj_tcp_reported)
    reasons = {**gate_range(cell, corrections.range_ratio), **gate_offsets(cell, corrections.robot_offset),
               **(failed or {})}
    if reasons:
        features = mark_failed(features, reasons)
        corrections = correct_features(cell, model, features, T_wobj_tcp_reported)
    problem = estimation_problem(cell, corrections, cov)
    prior = prior_for(problem) if prior_for is not None else None
    est, consistency = checked(cell, estimate(problem, settings or EstimationSettings(), prior=prior), prior,
                               training)
    tables = distribute(est) if distribute is not None else {}
    if consistency.action == "refuse":
        tables = refused(tables)
    return RunResult(run_id, workobject, profiles, T_wobj_tcp_reported, corrections, est, tables,
                     consistency)
