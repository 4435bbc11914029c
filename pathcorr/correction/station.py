"""The station: the IPC side of the cell, independent of any transport.

The robot is the master (paper sec. 2); every request of the robot interface becomes one
call here: training a point from elemental moves, collecting a measurement run, and
answering correction requests from the last finished run. Profiles come from a
:class:`SensorSource` (a real sensor driver, a file replay, or the simulator).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from estimation import EstimationSettings
from pathcorr.archive.profiles import as_stored
from pathcorr.cell.model import Cell
from pathcorr.correction.configuration_check import CONFIG_CHANGED, changed_points
from pathcorr.correction.extraction import extraction_params
from pathcorr.correction.isolation import point_failure
from pathcorr.correction.pipeline import PriorCache, RunResult, process_run
from pathcorr.correction.point_noise import cell_feature_noise, correction_covariances
from pathcorr.correction.pointwise import CorrectionModel
from pathcorr.correction.training import PointTraining, train_from_samples
from pathcorr.correction.training_check import TrainingConsistency, check_training
from pathcorr.errors import NoRunError, OutOfOrderError, PathcorrError, TrainingError, UnknownPointError
from pathcorr.features import extract
from pathcorr.kinematics.configuration import Configuration
from planner.distribute import CellPlan, distribute, plan_cell

log = logging.getLogger(__name__)


class SensorSource(Protocol):
    """Where profiles come from: ``(n, 2)`` [y, z] m in the sensor frame, NaN rows missing."""

    def training_profile(self, point: int, offset: np.ndarray) -> np.ndarray:
        """The profile triggered at correction point ``point`` displaced by ``offset`` (6,)."""

    def run_profiles(self, triggers: np.ndarray) -> np.ndarray:
        """The profiles (N, n, 2) of a finished measurement run, by trigger counter (N,)."""


@dataclass
class _Collecting:
    """A training or run being collected (mutable while it lasts)."""

    point: int = -1
    workobject: str = ""
    offsets: list[np.ndarray] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)
    reported: dict[int, np.ndarray] = field(default_factory=dict)
    triggers: dict[int, int] = field(default_factory=dict)
    configuration: Configuration | None = None
    configurations: dict[int, Configuration] = field(default_factory=dict)
    failed: dict[int, str] = field(default_factory=dict)


class Station:
    """Trainings, runs and corrections of one cell, shared by all robot sessions.

    Point numbers are 0-based indices into the measurement program here (the protocol's
    1-based numbers are converted at the server). Refused requests raise the station's own
    :class:`~pathcorr.errors.StationError` subclasses (unknown point, out of order, no run);
    the robot interface maps them to its error codes (:func:`pathcorr.interface.hub.refusal`).
    """

    def __init__(self, cell: Cell, sensor: SensorSource, settings: EstimationSettings | None = None,
                 on_run: Callable[[tuple[PointTraining, ...], RunResult], object] | None = None,
                 first_run_id: int = 1, archived_run: Callable[[str], object | None] | None = None) -> None:
        """``on_run(trainings, result)`` is called after every finished run (the archive).

        Memory stays bounded: ``runs`` keeps the last ``cell.interface.runs_in_memory``
        finished runs. Run ids count on from ``first_run_id`` (a server on an archive starts
        after its last run); ``archived_run(workobject)`` finds a run no longer in memory (an
        object with ``run_id``, ``workobject``, ``tables``; None: none), see :meth:`finished_run`.
        """
        self.cell = cell
        self.sensor = sensor
        self.on_run = on_run
        self.settings = settings or EstimationSettings()
        self.trainings: list[PointTraining | None] = [None] * len(cell.measurement.points)
        # The robot configuration each point was trained in (None: not reported).
        self.trained_configurations: list[Configuration | None] = [None] * len(cell.measurement.points)
        self.untrained: dict[int, str] = {}
        """Points whose training failed, with the reason (they are failed in every run)."""
        self.runs: deque[RunResult] = deque(maxlen=cell.interface.runs_in_memory)
        self.next_run_id = first_run_id
        self.archived_run = archived_run
        self._training: _Collecting | None = None
        self._run: _Collecting | None = None
        self._models: tuple[CorrectionModel, np.ndarray] | None = None
        self._training_check: tuple[tuple, TrainingConsistency] | None = None
        self._plan: CellPlan | None = None
        self._prior = PriorCache()
        # The sensor's feature noise, characterised once from the cell's sensor figures.
        self.feature_noise = cell_feature_noise(cell)

    def _point(self, point: int) -> int:
        n = len(self.cell.measurement.points)
        if not 0 <= point < n:
            raise UnknownPointError(f"point index {point} outside 0..{n - 1}")
        return point

    def train_begin(self, point: int, configuration: Configuration | None = None) -> None:
        """Start training ``point``: the samples that follow belong to it.

        ``configuration``: the robot configuration the point is trained in (if reported);
        a run that reaches the point in another one is flagged ``config-changed``.
        """
        self._training = _Collecting(point=self._point(point), configuration=configuration)

    def measure_at(self, offset: np.ndarray) -> np.ndarray:
        """One training sample at ``offset`` (6,) m/rad, training frame; returns its features."""
        if self._training is None:
            raise OutOfOrderError("MEASURE_AT outside a training")
        i = self._training.point
        kind = self.cell.workobject.feature(self.cell.measurement.points[i].feature).section.kind
        feature = extract(self.sensor.training_profile(i, offset), kind, **extraction_params(self.cell, i))
        self._training.offsets.append(np.asarray(offset, dtype=float))
        self._training.values.append(feature.values)
        self._training.reasons.append(feature.reason)
        return feature.values

    def train_end(self) -> PointTraining:
        """Fit S and J from the samples (paper sec. 3) and keep the training of the point.

        A failed training raises :class:`TrainingError` naming the point, its feature and why.
        """
        if self._training is None:
            raise OutOfOrderError("TRAIN_END outside a training")
        t, self._training = self._training, None
        point = self.cell.measurement.points[t.point]
        sigma = np.sqrt(np.diagonal(self.feature_noise[t.point]))
        try:
            training = train_from_samples(np.array(t.offsets), np.array(t.values), point.dofs,
                                          value_sigma=sigma, reasons=t.reasons)
        except TrainingError as exc:
            raise TrainingError(self.training_failed(t.point, exc)) from exc
        self.trainings[t.point] = training
        self.trained_configurations[t.point] = t.configuration
        self.untrained.pop(t.point, None)
        self._models = None
        return training

    def training_failed(self, point: int, error: PathcorrError | str) -> str:
        """Record that ``point`` could not be trained (``error``: why); returns the reason.

        A point trained before keeps that training. Otherwise the point is *untrained*: the
        other points' trainings and the runs go on, and in every run it is a failed point (no
        measurement, filled by the estimate). An open training is closed. A later successful
        training of the point replaces this.
        """
        i = self._point(point)
        self._training = None
        reason = point_failure(self.cell, i, f"training failed: {error}")
        if self.trainings[i] is None:
            self.untrained[i] = reason
            self._models = None
        return reason

    def correction_models(self) -> tuple[CorrectionModel, np.ndarray]:
        """The stacked trainings and the per-point noise, built once per training set."""
        if self._models is None:
            trainings = tuple(self.trainings)
            self._models = (CorrectionModel.from_trainings(trainings),
                            correction_covariances(self.cell, trainings, self.feature_noise))
        return self._models

    def training_check(self) -> TrainingConsistency:
        """The trainings' own consistency with the feature noise (:mod:`pathcorr.correction.training_check`),
        once per training set."""
        models = self.correction_models()
        if self._training_check is None or self._training_check[0] is not models:
            names = [p.name for p in self.cell.measurement.points]
            self._training_check = (models, check_training(names, self.trainings, self.feature_noise,
                                                           self.cell.estimation.consistency_p))
        return self._training_check[1]

    def planning(self) -> CellPlan:
        """The application programs' planning (limits, reach), prepared once per cell."""
        if self._plan is None:
            self._plan = plan_cell(self.cell)
        return self._plan

    def run_begin(self, workobject: str) -> int:
        """Start a measurement run of work object ``workobject``; returns the run id."""
        points = self.cell.measurement.points
        missing = [p.name for i, (p, t) in enumerate(zip(points, self.trainings, strict=True))
                   if t is None and i not in self.untrained]
        if missing:
            raise OutOfOrderError(f"points not trained yet: {', '.join(missing[:8])}")
        self._run = _Collecting(workobject=workobject)
        return self.next_run_id

    def measure_point(self, point: int, T_wobj_tcp_reported: np.ndarray, trigger: int,
                      configuration: Configuration | None = None) -> None:
        """The robot passed ``point`` and reported its pose (4, 4) at trigger ``trigger``.

        ``configuration``: the robot configuration it passed the point in (if reported).
        """
        if self._run is None:
            raise OutOfOrderError("MEASURE_POINT outside a measurement run")
        i = self._point(point)
        self._run.configurations.pop(i, None)  # a point measured twice keeps the later report
        if configuration is not None:
            self._run.configurations[i] = configuration
        self._run.reported[i] = np.asarray(T_wobj_tcp_reported, dtype=float)
        self._run.triggers[i] = int(trigger)
        self._run.failed.pop(i, None)

    def point_failed(self, point: int, error: PathcorrError | str) -> str:
        """The robot could not measure ``point`` in this run (``error``: why); returns the reason.

        The point counts as reported (at its nominal pose) without a measurement; the run goes
        on and the estimate fills it.
        """
        if self._run is None:
            raise OutOfOrderError("a point failure outside a measurement run")
        i = self._point(point)
        reason = point_failure(self.cell, i, f"not measured: {error}")
        self._run.reported[i] = self.cell.measurement.points[i].T_wobj_tcp.copy()
        self._run.triggers[i] = 0
        self._run.failed[i] = reason
        return reason

    def run_end(self) -> RunResult:
        """Finish the run: profiles from the sensor, then the whole correction pipeline."""
        if self._run is None:
            raise OutOfOrderError("RUN_END outside a measurement run")
        run = self._run
        points = self.cell.measurement.points
        missing = [p.name for i, p in enumerate(points) if i not in run.reported and i not in self.untrained]
        if missing:  # the run stays open: the robot can still send them
            raise OutOfOrderError(f"run ended without points {', '.join(missing[:8])}")
        self._run = None
        for i in self.untrained:  # never measured: at the nominal, without a trigger
            run.reported.setdefault(i, points[i].T_wobj_tcp.copy())
            run.triggers.setdefault(i, 0)
        triggers = np.array([run.triggers[i] for i in range(len(points))])
        profiles = as_stored(self.sensor.run_profiles(triggers))  # at the resolution the archive keeps
        reported = np.stack([run.reported[i] for i in range(len(points))])
        changed = changed_points(self.trained_configurations,
                                 [run.configurations.get(i) for i in range(len(points))])
        changed = {int(i): CONFIG_CHANGED for i in np.flatnonzero(changed)}
        model, cov = self.correction_models()
        last = self.runs[-1].tables if self.runs else None
        plan = self.planning()
        run_id, self.next_run_id = self.next_run_id, self.next_run_id + 1  # a failed run uses its id up
        result = process_run(self.cell, model, cov, profiles, reported, run_id=run_id,
                             workobject=run.workobject, settings=self.settings,
                             distribute=lambda est: distribute(plan, est, last), prior_for=self._prior,
                             failed={**changed, **run.failed, **self.untrained},
                             training=self.training_check())
        self.runs.append(result)
        if self.on_run is not None and self.untrained:  # the archive keeps complete trainings only
            log.warning("run %d not archived: points %s are untrained", result.run_id,
                        ", ".join(points[i].name for i in sorted(self.untrained)))
        elif self.on_run is not None:
            self.on_run(tuple(t for t in self.trainings if t is not None), result)
        return result

    def last_run(self) -> RunResult:
        """The last finished run; NO_RUN error if there is none."""
        if not self.runs:
            raise NoRunError("no finished measurement run yet")
        return self.runs[-1]

    def finished_run(self, workobject: str = ""):
        """The latest finished run (of ``workobject``, if given): from memory, else, for a named
        work object, from the archive (``archived_run``); None if there is none."""
        for run in reversed(self.runs):
            if not workobject or run.workobject == workobject:
                return run
        if workobject and self.archived_run is not None:
            return self.archived_run(workobject)
        return None
