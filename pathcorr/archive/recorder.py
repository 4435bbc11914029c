"""Archiving what a station does: its cell once, each training set, every finished run.

``pathcorr serve`` hands a :class:`StationArchive` to its station; the station calls
:meth:`StationArchive.record` after every finished run. The clock is read here, at the
edge. Trigger times are not known over the robot interface (the robot reports a trigger
counter), so a served run archives them as NaN and its motion time as 0 (unknown).
"""

from __future__ import annotations

from collections.abc import Callable
from datetime import UTC, datetime

import numpy as np

from pathcorr.archive.records import (
    CellRecord,
    RunRecord,
    TrainingRecord,
    write_cell,
    write_run,
    write_training,
)
from pathcorr.archive.results import PIPELINE, outcome_result
from pathcorr.archive.store import ArchiveStore
from pathcorr.cell.model import Cell
from pathcorr.correction.pipeline import RunResult
from pathcorr.correction.training import PointTraining


class StationArchive:
    """Writes a station's cell, trainings and runs into one archive as they happen."""

    def __init__(self, archive: ArchiveStore, cell: Cell, cell_text: str,
                 clock: Callable[[], datetime] = lambda: datetime.now(UTC)) -> None:
        self.archive, self.cell, self.clock = archive, cell, clock
        self.cell_id = write_cell(archive, CellRecord(cell.name, cell.source, cell_text))
        self._trainings: tuple[PointTraining, ...] | None = None
        self.training_id: str | None = None
        self.previous_run: str | None = None

    def _training(self, trainings: tuple[PointTraining, ...], now: datetime) -> str:
        known = self._trainings
        if known is None or any(a is not b for a, b in zip(trainings, known, strict=True)):
            self.training_id = write_training(self.archive, TrainingRecord.from_cell(
                self.cell, trainings, now, self.cell_id, settings={"source": "robot interface"}))
            self._trainings = trainings
        return self.training_id

    def record(self, trainings: tuple[PointTraining, ...], result: RunResult) -> str:
        """Archive a finished run (and its training set if new); returns the run id."""
        now = self.clock()
        training_id = self._training(trainings, now)
        run_id = f"run-{now:%Y%m%dT%H%M%S.%f}Z-{result.run_id:04d}"
        n = len(self.cell.measurement.points)
        write_run(self.archive, RunRecord(
            run_id, now, result.workobject, tuple(p.name for p in self.cell.measurement.points),
            result.T_wobj_tcp_reported, np.full(n, np.nan), 0.0, result.profiles,
            result.corrections, training_id=training_id, cell_id=self.cell_id,
            settings={"source": "robot interface"},
            results={PIPELINE: outcome_result(result.estimate, result.tables,
                                              previous_run=self.previous_run,
                                              consistency=result.consistency)}))
        self.previous_run = run_id
        return run_id
