"""Archiving what a line server does: the measurement station's runs and every station visit.

``pathcorr serve --line`` hands a :class:`LineArchive` to the measurement station (its
``record``, as a station server's :class:`~pathcorr.archive.recorder.StationArchive`) and to
the line hub (:meth:`LineArchive.record_visit`, called in the background with the station's
result before the robots can fetch it: a visit that cannot be archived fails, as a run does).
The line file is archived once (:func:`pathcorr.archive.line_records.write_line`).
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Callable
from datetime import UTC, datetime

import numpy as np

from pathcorr.archive.line_records import LineRecord, StationVisit, write_line, write_visit
from pathcorr.archive.recorder import StationArchive
from pathcorr.correction.pipeline import RunResult
from pathcorr.correction.training import PointTraining
from pathcorr.line.model import Line
from pathcorr.line.model import Station as LineStation

log = logging.getLogger(__name__)

KEEP = 10_000
"""Station run numbers whose archived run id a line archive remembers."""


class LineArchive:
    """Writes a line server's records into the measurement station's archive."""

    def __init__(self, station: StationArchive, line: Line, line_text: str,
                 clock: Callable[[], datetime] = lambda: datetime.now(UTC)) -> None:
        self.station, self.archive, self.clock = station, station.archive, clock
        self.line_id = write_line(self.archive, LineRecord(line.name, line.source, line_text))
        self.runs: OrderedDict[int, str] = OrderedDict()
        """Station run number -> archived run id."""

    @property
    def next_run_id(self) -> int:
        """The measurement station's first run number (after the archive's last)."""
        return self.station.next_run_id

    def record(self, trainings: tuple[PointTraining, ...], result: RunResult) -> str:
        """Archive a finished measurement run (``Station(on_run=...)``); returns its run id."""
        run_id = self.station.record(trainings, result)
        self.runs[result.run_id] = run_id
        while len(self.runs) > KEEP:
            self.runs.popitem(last=False)
        return run_id

    def record_visit(self, station: LineStation, workobject: str, run_number: int, z: np.ndarray,
                     estimate, tables: dict) -> str:
        """Archive one work object at ``station``: its re-find values ``z`` (m, 3) m, the
        station's estimate and tables; ``run_number`` the measurement run whose shape it used.
        Returns the visit id ("" if that run is not archived: its points were untrained)."""
        run_id = self.runs.get(run_number)
        if run_id is None:
            log.warning("%s: %r not archived: its measurement run %d is not in the archive", station.name,
                        workobject, run_number)
            return ""
        now = self.clock()
        names = tuple(r.name for r in station.refinds)
        visit = StationVisit(self.line_id, station.name, workobject, run_id, "", names, z, estimate.status,
                             estimate.theta, estimate.T_cov, estimate.unobservable, estimate.stopped,
                             estimate.reason, tables)
        return write_visit(self.archive, visit, now)
