"""Recomputation of archived runs with a new training or new settings: the core, pure.

From an archived run's features and robot offsets ``x - x0`` (never its profiles) and a
training, :func:`recompute_run` makes new eq. 7/8 corrections
(:func:`pathcorr.correction.pointwise.apply`), the joint estimate
(:func:`pathcorr.correction.pipeline.estimation_problem`, :func:`estimation.estimate`) and the
planner's correction tables (:func:`planner.distribute.distribute`): the pipeline's own
functions, in the pipeline's order. The offsets depend on the reported poses and the cell
only, not on the training, so the archived ones are exactly what
:func:`pathcorr.correction.pipeline.correct_features` would compute again. What depends only on the
cell and the training (model, noise covariances, estimation prior, planner's plan) is a
:class:`Context`, built once and reused for every run.

Runs are independent but for the ``last_good`` rule (a rejected row holds the previous
run's row): :func:`recompute_run` plans without a previous table and :func:`hold` applies
the rule afterwards, in the runs' order, with exactly the planner's result. :func:`changes`
compares a run's new corrections with the archived ones. The archive, the workers and
the client are in :mod:`pathcorr.recompute.worker` and :mod:`pathcorr.recompute.batch`.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from estimation import (
    ROBUST_LOSSES,
    Estimate,
    EstimationSettings,
    estimate,
)
from estimation.consistency import Consistency
from estimation.shared import SHARED, SharedCache, estimate_shared
from pathcorr.archive.results import RECOMPUTED, Result, table_corrections
from pathcorr.cell.model import Cell
from pathcorr.cell.schema import Table
from pathcorr.correction.pipeline import (
    Features,
    PointCorrections,
    PriorCache,
    checked,
    estimation_problem,
    point_corrections,
    refused,
)
from pathcorr.correction.point_noise import correction_covariances
from pathcorr.correction.pointwise import CorrectionModel
from pathcorr.correction.training import PointTraining
from pathcorr.correction.training_check import TrainingConsistency, check_training
from pathcorr.errors import CellError, EstimationError, PlanningError, TrainingError
from pathcorr.stats import rms
from planner.distribute import CellPlan, distribute, plan_cell
from planner.hold import HoldCheck
from planner.safety import apply_on_reject
from planner.segment_qp import BACKENDS, bucket_size
from planner.table import CorrectionTable


# ---------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class RecomputeSettings:
    """How a recomputation estimates and plans: estimation settings and the planner's QP backend."""

    estimation: EstimationSettings = field(default_factory=EstimationSettings)
    backend: str = "cvxpy"

    def as_json(self) -> dict[str, Any]:
        """The settings as plain JSON (what a result records)."""
        return {"estimation": asdict(self.estimation), "planning": {"backend": self.backend}}

    def digest(self) -> str:
        """8 hex digits naming these settings (SHA-256 of their JSON)."""
        return hashlib.sha256(json.dumps(self.as_json(), sort_keys=True).encode()).hexdigest()[:8]


def load_settings(path: str | Path) -> RecomputeSettings:
    """Settings from a TOML file: ``[estimation]`` robust, robust_k, outlier_threshold,
    max_iterations, tol; ``[planning]`` backend. Missing keys keep the defaults; errors name
    the file and key (EstimationError, PlanningError for ``[planning]``)."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise EstimationError(f"{path}: cannot read the settings file ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise EstimationError(f"{path}: not valid TOML: {exc}") from exc
    top, d = Table(data, str(path), ""), EstimationSettings()
    try:
        est, planning = top.table("estimation", default={}), top.table("planning", default={})
        top.done()
        estimation = EstimationSettings(
            robust=est.text("robust", d.robust, choices=ROBUST_LOSSES),
            robust_k=est.number("robust_k", d.robust_k, positive=True),
            outlier_threshold=est.number("outlier_threshold", d.outlier_threshold, positive=True),
            max_iterations=est.integer("max_iterations", d.max_iterations, minimum=1),
            tol=est.number("tol", d.tol, positive=True))
        est.done()
    except CellError as exc:
        raise EstimationError(str(exc)) from exc
    try:
        backend = planning.text("backend", RecomputeSettings.backend, choices=BACKENDS)
        planning.done()
    except CellError as exc:
        raise PlanningError(str(exc)) from exc
    return RecomputeSettings(estimation, backend)


def result_name(training_id: str | None, settings: RecomputeSettings) -> str:
    """``recomputed.<training id or own>.<settings digest>``: the same recomputation, the same name."""
    return f"{RECOMPUTED}{training_id or 'own'}.{settings.digest()}"


# ---------------------------------------------------------------------------- the core (pure)
@dataclass(frozen=True, eq=False)
class Context:
    """What every run of one cell and training needs, built once per worker.

    ``cov`` (N, 6, 6) noise of the eq. 8 corrections; ``R_wobj_train`` (N, 3, 3) training
    frames; ``plan`` the planner's (None: no application programs); ``held`` the programs
    whose robot holds rejected rows (``on_reject = "last_good"``).
    """

    cell: Cell
    model: CorrectionModel
    cov: np.ndarray
    R_wobj_train: np.ndarray
    plan: CellPlan | None
    held: tuple[str, ...]
    prior: PriorCache = field(default_factory=PriorCache, repr=False)
    """The estimation's program-only graph, checked against every run's problem."""
    shared: SharedCache = field(default_factory=SharedCache, repr=False)
    """The estimation's factorisation shared by the runs of this training (:mod:`estimation.shared`)."""
    training: TrainingConsistency | None = None
    """The training's own consistency check (:mod:`pathcorr.correction.training_check`)."""


def segment_sizes(cell: Cell) -> tuple[int, ...]:
    """Every size of the planner's segment QP that a program of ``cell`` can need."""
    longest = max((len(p.points) for p in cell.applications), default=0)
    return tuple(sorted({bucket_size(n) for n in range(1, longest + 1)}))


def plan_for(cell: Cell, backend: str) -> CellPlan | None:
    """The planner's plan of ``cell`` (None without application programs) with every segment
    QP size compiled and solved once up front: the planner's first solve of a size takes
    another path than the later ones (they differ at round-off, ~1e-10 m), so a plan that
    compiled sizes on demand would make a run's table depend on what the worker solved before.
    """
    return plan_cell(cell, backend=backend, compile_sizes=segment_sizes(cell)) if cell.applications else None


def build_context(cell: Cell, training_id: str, trainings: tuple[PointTraining, ...],
                  point_names: tuple[str, ...], noise: np.ndarray, plan: CellPlan | None) -> Context:
    """The context of ``trainings`` of the points ``point_names`` on ``cell``; ``noise``
    (N, 3, 3) from :func:`pathcorr.correction.point_noise.cell_feature_noise`, ``plan`` from
    :func:`plan_for`."""
    names = tuple(p.name for p in cell.measurement.points)
    if tuple(point_names) != names:
        raise TrainingError(f"training {training_id} is of points {', '.join(point_names[:5])}, ... "
                            f"({len(point_names)}); the cell has {', '.join(names[:5])}, ... ({len(names)})")
    held = tuple(p.name for p in cell.applications if cell.robot(p.robot).on_reject == "last_good")
    return Context(cell, CorrectionModel.from_trainings(trainings),
                   correction_covariances(cell, trainings, noise),
                   np.stack([p.R_wobj_train for p in cell.measurement.points]), plan, held,
                   training=check_training(names, trainings, noise, cell.estimation.consistency_p))


@dataclass(frozen=True, eq=False)
class Recomputed:
    """A run's new corrections, estimate and tables (tables of ``held`` programs before :func:`hold`)."""

    corrections: PointCorrections
    estimate: Estimate
    tables: dict[str, CorrectionTable]
    consistency: Consistency | None = None
    path: str = SHARED
    """How the estimate was solved: on the shared factorisation, or why on its own."""


def recompute_run(ctx: Context, settings: EstimationSettings, features: Features,
                  robot_offset: np.ndarray, shared: bool = True) -> Recomputed:
    """Eq. 7/8, the joint estimate (with ``settings``) and the tables of one run from its
    archived features and robot offsets ``x - x0`` (N, 6); the tables are planned without a
    previous run's (see :func:`hold`). The cell's consistency check and its ``on_mismatch``
    apply as in production (:func:`pathcorr.correction.pipeline.checked`).

    The estimate is solved on the factorisation the context shares across runs
    (:func:`estimation.shared.estimate_shared`): equal to :func:`estimation.estimate` of the run
    to round-off (docs/recompute.md); ``shared=False`` solves it on its own.
    """
    corrections = point_corrections(ctx.model, features, robot_offset, ctx.R_wobj_train)
    problem = estimation_problem(ctx.cell, corrections, ctx.cov)
    prior = ctx.prior(problem)
    common = ctx.shared(problem, prior) if shared else None
    if common is None:
        est, path = estimate(problem, settings, prior=prior), "own"
    else:
        est, path = estimate_shared(problem, settings, common)
    est, consistency = checked(ctx.cell, est, prior, ctx.training)
    tables = distribute(ctx.plan, est) if ctx.plan is not None else {}
    return Recomputed(corrections, est, refused(tables) if consistency.action == "refuse" else tables,
                      consistency, path)


def hold(table: CorrectionTable, last: CorrectionTable | None, check: HoldCheck) -> CorrectionTable:
    """``table``, planned without a previous table, with its rows held from ``last`` by the
    ``last_good`` rule (:func:`planner.safety.apply_on_reject`); ``check`` is the program's
    (:meth:`planner.distribute.ProgramPlan.hold_check`)."""
    return replace(table, rows=tuple(apply_on_reject(list(table.rows), "last_good", last, check)))


@dataclass(frozen=True)
class Change:
    """Old vs new corrections of one part of a run: ``eq8`` (training frames), ``joint`` (the
    estimate, work-object axes) or one program's table (its frame).

    ``d_translation``, ``d_rotation`` (n,) norms of new - old (m, rad), ``old_translation``,
    ``new_translation`` (n,) norms (m); NaN where a point has no correction in one of them
    (and all NaN without an archived old one). ``changed`` counts points that gained or lost
    a correction or (tables) changed status.
    """

    part: str
    robot: str
    names: tuple[str, ...]
    old_translation: np.ndarray
    new_translation: np.ndarray
    d_translation: np.ndarray
    d_rotation: np.ndarray
    changed: int


def change(part: str, robot: str, names: tuple[str, ...], old: np.ndarray | None, new: np.ndarray,
           changed: int = 0) -> Change:
    """The :class:`Change` from old (None: not archived) to new corrections (n, 6)."""
    old = np.full_like(new, np.nan) if old is None else old
    d = new - old
    return Change(part, robot, names, np.linalg.norm(old[:, :3], axis=1), np.linalg.norm(new[:, :3], axis=1),
                  np.linalg.norm(d[:, :3], axis=1), np.linalg.norm(d[:, 3:], axis=1), changed)


def changes(ctx: Context, old_eq8: np.ndarray, old: Result | None, new: Recomputed) -> tuple[Change, ...]:
    """Every part of a run compared with its archived eq. 8 ``old_eq8`` (N, 6) and outcome
    ``old`` (:mod:`pathcorr.archive.results`; its ``estimate.corrections`` and
    ``tables.correction`` suffice; None: not archived)."""
    cell = ctx.cell
    names = tuple(p.name for p in cell.measurement.points)
    finite = [np.all(np.isfinite(c), axis=1) for c in (old_eq8, new.corrections.eq8)]
    flip = int(np.sum(finite[0] != finite[1]))
    out = [change("eq8", cell.sensor.robot, names, old_eq8, new.corrections.eq8, flip)]
    out.append(change("joint", cell.sensor.robot, names,
                      None if old is None else old.arrays["estimate.corrections"], new.estimate.corrections))
    old_tables = {} if old is None else table_corrections(old)
    for program, table in new.tables.items():
        was, status = old_tables.get(program, (None, table.statuses))
        if len(status) != len(table.rows):  # the program changed: nothing to compare with
            was, status = None, table.statuses
        moved = sum(a != b for a, b in zip(status, table.statuses, strict=True))
        out.append(change(program, table.robot, tuple(r.name for r in table.rows), was, table.corrections,
                          moved))
    return tuple(out)


@dataclass(frozen=True)
class PartSummary:
    """One part of one run compared (see :class:`Change`): points compared, max and RMS
    translation change (m), max rotation change (rad), points that changed availability or status."""

    part: str
    robot: str
    points: int
    max_translation: float
    rms_translation: float
    max_rotation: float
    changed: int


def summarise(c: Change) -> PartSummary:
    """The :class:`PartSummary` of a :class:`Change` (NaN figures when nothing was compared)."""
    ok = np.isfinite(c.d_translation)
    n = int(ok.sum())
    t, r = c.d_translation[ok], c.d_rotation[ok]
    return PartSummary(c.part, c.robot, n, float(t.max()) if n else np.nan,
                       rms(t), float(r.max()) if n else np.nan,
                       c.changed)


class PointStats:
    """Per point of one part, accumulated over runs (in the order added): runs compared, and
    the sums and maxima behind the RMS of the old and new translations and of the changes.

    Mutable: :meth:`add` a run's :class:`Change`, :meth:`merge` another accumulator.
    """

    def __init__(self, part: str, robot: str, names: tuple[str, ...]) -> None:
        self.part, self.robot, self.names = part, robot, names
        n = len(names)
        self.runs = np.zeros(n, dtype=np.int64)
        self.sum_old, self.sum_new, self.sum_change = np.zeros(n), np.zeros(n), np.zeros(n)
        self.max_change, self.max_rotation = np.zeros(n), np.zeros(n)

    def add(self, c: Change) -> None:
        """Add one run's change of this part (points without a comparison are left out)."""
        ok = np.isfinite(c.d_translation)
        self.runs += ok
        self.sum_old += np.where(ok, c.old_translation, 0.0) ** 2
        self.sum_new += np.where(ok, c.new_translation, 0.0) ** 2
        self.sum_change += np.where(ok, c.d_translation, 0.0) ** 2
        self.max_change = np.maximum(self.max_change, np.where(ok, c.d_translation, 0.0))
        self.max_rotation = np.maximum(self.max_rotation, np.where(ok, c.d_rotation, 0.0))

    def merge(self, other: PointStats) -> None:
        """Add the runs another accumulator of the same part holds."""
        self.runs += other.runs
        self.sum_old += other.sum_old
        self.sum_new += other.sum_new
        self.sum_change += other.sum_change
        self.max_change = np.maximum(self.max_change, other.max_change)
        self.max_rotation = np.maximum(self.max_rotation, other.max_rotation)

    def rms(self, sums: np.ndarray) -> np.ndarray:
        """RMS over the runs compared (NaN where none) of one of the ``sum_*`` arrays."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.runs > 0, np.sqrt(sums / self.runs), np.nan)
