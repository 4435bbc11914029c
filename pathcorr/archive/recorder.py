"""Archiving what a station does: its cell once, each training set, every finished run.

``pathcorr serve`` hands a :class:`StationArchive` to its station; the station calls
:meth:`StationArchive.record` after every finished run. The clock is read here, at the
edge. Trigger times are not known over the robot interface (the robot reports a trigger
counter), so a served run archives them as NaN and its motion time as 0 (unknown).

For a server that runs for months: :attr:`StationArchive.next_run_id` continues the station's
run numbers after the archive's last run (run ids stay unique across restarts),
:meth:`StationArchive.find_run` serves a work object's run that left the station's memory,
and ``prune_after`` drops the profiles of runs older than that as new runs come in.
"""

from __future__ import annotations

import re
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

import numpy as np
from zarr.core.sync import sync

from pathcorr.archive.records import (
    CellRecord,
    RunRecord,
    TrainingRecord,
    write_cell,
    write_run,
    write_training,
)
from pathcorr.archive.results import PIPELINE, outcome_result, read_tables
from pathcorr.archive.retention import prune_profiles, prune_run
from pathcorr.archive.store import COMPLETE, ArchiveStore
from pathcorr.cell.model import Cell
from pathcorr.correction.pipeline import RunResult
from pathcorr.correction.training import PointTraining

_STATION_RUN = re.compile(r"Z-(\d+)$")
"""A served run's id ends in ``Z-<station run number>``."""
INDEX_RUNS = 100_000
"""Work objects :meth:`StationArchive.find_run` finds without reading the archive (newest
first; ~20 MB at most): older ones are looked for run by run."""


@dataclass(frozen=True)
class ArchivedRun:
    """A finished run read back from the archive: what CORRECTIONS needs of it."""

    run_id: int
    workobject: str
    tables: dict
    archive_id: str


class StationArchive:
    """Writes a station's cell, trainings and runs into one archive as they happen.

    ``prune_after``: the profiles of runs older than this are dropped (once over the whole
    archive when made, then each run written by this station when it is that old); None: never.
    """

    def __init__(self, archive: ArchiveStore, cell: Cell, cell_text: str,
                 clock: Callable[[], datetime] = lambda: datetime.now(UTC),
                 prune_after: timedelta | None = None) -> None:
        self.archive, self.cell, self.clock = archive, cell, clock
        self.cell_id = write_cell(archive, CellRecord(cell.name, cell.source, cell_text))
        self._trainings: tuple[PointTraining, ...] | None = None
        self.training_id: str | None = None
        self.previous_run: str | None = None
        names = sync(archive._entries("runs"))
        numbers = [int(m.group(1)) for m in map(_STATION_RUN.search, names) if m]
        self.next_run_id = max(numbers, default=0) + 1
        """The station's first run number: one after the archive's largest."""
        served = sorted(n for n in names if _STATION_RUN.search(n))
        self._index: OrderedDict[str, str] = OrderedDict()  # work object -> its newest served run
        self._indexed_all = len(served) <= INDEX_RUNS
        first = served[-INDEX_RUNS:][0] if served else ""
        for head in archive.heads("runs") if served else ():  # by name: oldest first
            if head.status == COMPLETE and _STATION_RUN.search(head.name) and head.name >= first:
                self._remember(head.attrs.get("workobject_id"), head.name)
        self.prune_after = prune_after
        self._to_prune: deque[tuple[datetime, str]] = deque()
        if prune_after is not None:
            prune_profiles(archive, prune_after, clock())

    def _remember(self, workobject: str, run_id: str) -> None:
        self._index[workobject] = run_id
        self._index.move_to_end(workobject)
        if len(self._index) > INDEX_RUNS:
            self._index.popitem(last=False)
            self._indexed_all = False

    def _read_run(self, name: str, workobject: str) -> ArchivedRun:
        result = self.archive.read_node(f"runs/{name}/results/{PIPELINE}")
        return ArchivedRun(int(_STATION_RUN.search(name).group(1)), workobject, read_tables(result), name)

    def find_run(self, workobject: str) -> ArchivedRun | None:
        """The newest complete served run of ``workobject`` with its tables, or None.

        From the index of the newest :data:`INDEX_RUNS` work objects (one result read); beyond
        it, the older served runs are scanned newest first, one group document each."""
        if workobject in self._index:
            return self._read_run(self._index[workobject], workobject)
        if self._indexed_all:
            return None
        oldest = min(self._index.values(), default="~")
        names = sorted((n for n in sync(self.archive._entries("runs"))
                        if _STATION_RUN.search(n) and n < oldest), reverse=True)
        for name in names:
            head = self.archive.head(f"runs/{name}")
            if head is None or head.status != COMPLETE or head.attrs.get("workobject_id") != workobject:
                continue
            return self._read_run(name, workobject)
        return None

    def _prune_due(self, now: datetime) -> None:
        while self._to_prune and now - self._to_prune[0][0] > self.prune_after:
            prune_run(self.archive, self._to_prune.popleft()[1], now)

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
            settings={"source": "robot interface", "station_run": result.run_id},
            results={PIPELINE: outcome_result(result.estimate, result.tables,
                                              previous_run=self.previous_run,
                                              consistency=result.consistency)}))
        self.previous_run = run_id
        self._remember(result.workobject, run_id)
        if self.prune_after is not None:
            self._to_prune.append((now, run_id))
            self._prune_due(now)
        return run_id
