"""A line's work objects in the archive: the line file, and each work object at each station.

A line server archives into the measurement station's archive (the cell, its trainings and
its runs as a station server does, ``runs/<run id>``) and adds (docs/archive.md, "Lines"):

* ``lines/<line id>`` (``l0001``, ...): the line file as loaded, once per text (like a cell):
  array ``text`` (uint8, UTF-8), attributes ``name``, ``source``, ``sha256``;
* ``stations/<visit id>`` (``v00001``, ...): one work object at one downstream station, written
  when its corrections are ready. Attributes: ``line_id``, ``station``, ``workobject_id``,
  ``run_id`` (the archived measurement run whose shape the station used), ``time``,
  ``refinds`` (names), ``status`` (per re-find ``ok``/``failed``/``outlier``),
  ``unobservable``, ``stopped``, ``reason``, ``software``, ``tables`` (as a run's outcome).
  Arrays: ``z`` (m, 3) m the re-find values along their rows (NaN: not found or unused rows),
  ``theta`` (6,) and ``T_cov`` (6, 6) the station's pose correction and its covariance, and
  the tables' ``tables.*`` arrays laid out as in a run's outcome result.

A work object's record across stations is its measurement run and every visit naming it
(:func:`read_visits`); :mod:`pathcorr.recompute.line` recomputes a visit from them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime

import numpy as np

from pathcorr.archive.records import CellRecord, software_versions, utc_time
from pathcorr.archive.results import _tables_from, _tables_node
from pathcorr.archive.store import COMPLETE, ArchiveStore, Node
from pathcorr.errors import ArchiveError
from planner.table import CorrectionTable

LINES, STATIONS = "lines", "stations"
"""The archive's groups of line files and of station visits."""


@dataclass(frozen=True)
class LineRecord(CellRecord):
    """A line file as loaded: its name, where it was read from, and its text (the fields and
    the ``sha256`` of a :class:`~pathcorr.archive.records.CellRecord`)."""


@dataclass(frozen=True, eq=False)
class StationVisit:
    """One work object at one downstream station, as archived (SI units, work-object axes)."""

    line_id: str
    station: str
    workobject_id: str
    run_id: str
    time: str
    refinds: tuple[str, ...]
    z: np.ndarray
    status: tuple[str, ...]
    theta: np.ndarray
    T_cov: np.ndarray
    unobservable: tuple[str, ...]
    stopped: bool
    reason: str
    tables: Mapping[str, CorrectionTable]
    visit_id: str = ""


def _malformed(archive: ArchiveStore, path: str, exc: Exception) -> ArchiveError:
    return ArchiveError(f"{archive.label}: {path}: malformed ({type(exc).__name__}: {exc})")


def write_line(archive: ArchiveStore, line: LineRecord) -> str:
    """Archive a line file once; its id (``l0001``...). The same text again gives the same id."""
    text = np.frombuffer(line.text.encode("utf-8"), dtype=np.uint8)
    node = Node({"text": text}, {"name": line.name, "source": line.source, "sha256": line.sha256})
    return archive.write_new_node(LINES, "l", node, unique="sha256")


def read_line(archive: ArchiveStore, line_id: str) -> LineRecord:
    """The archived line file ``line_id``; its text is checked against its SHA-256."""
    node = archive.read_node(f"{LINES}/{line_id}")
    try:
        rec = LineRecord(node.attrs["name"], node.attrs["source"], node.arrays["text"].tobytes().decode())
        sha = node.attrs["sha256"]
    except (KeyError, UnicodeDecodeError) as exc:
        raise _malformed(archive, f"{LINES}/{line_id}", exc) from exc
    if rec.sha256 != sha:
        raise ArchiveError(f"{archive.label}: {LINES}/{line_id}: the line text does not match its sha256")
    return rec


def write_visit(archive: ArchiveStore, visit: StationVisit, time: str | datetime) -> str:
    """Archive one station visit; its id (``v00001``...)."""
    arrays, meta = _tables_node(visit.tables)
    arrays |= {"z": np.asarray(visit.z, dtype=float), "theta": np.asarray(visit.theta, dtype=float),
               "T_cov": np.asarray(visit.T_cov, dtype=float)}
    attrs = {"line_id": visit.line_id, "station": visit.station, "workobject_id": visit.workobject_id,
             "run_id": visit.run_id, "time": utc_time(time), "refinds": list(visit.refinds),
             "status": list(visit.status), "unobservable": list(visit.unobservable),
             "stopped": bool(visit.stopped), "reason": visit.reason, "software": software_versions(),
             "tables": meta}
    return archive.write_new_node(STATIONS, "v", Node(arrays, attrs), width=5)


def _visit(archive: ArchiveStore, name: str) -> StationVisit:
    node = archive.read_node(f"{STATIONS}/{name}")
    a, at = node.arrays, node.attrs
    try:
        return StationVisit(at["line_id"], at["station"], at["workobject_id"], at["run_id"], at["time"],
                            tuple(at["refinds"]), a["z"], tuple(at["status"]), a["theta"], a["T_cov"],
                            tuple(at["unobservable"]), bool(at["stopped"]), at["reason"],
                            _tables_from(a, at["tables"]) if at["tables"] else {}, name)
    except (KeyError, TypeError, IndexError) as exc:
        raise _malformed(archive, f"{STATIONS}/{name}", exc) from exc


def visit_ids(archive: ArchiveStore) -> tuple[str, ...]:
    """The complete station visits, oldest first."""
    return tuple(h.name for h in archive.heads(STATIONS) if h.status == COMPLETE)


def read_visits(archive: ArchiveStore, workobject: str | None = None) -> tuple[StationVisit, ...]:
    """Every complete station visit (of ``workobject`` only, if given), oldest first."""
    heads = [h for h in archive.heads(STATIONS) if h.status == COMPLETE
             and (workobject is None or h.attrs.get("workobject_id") == workobject)]
    return tuple(_visit(archive, h.name) for h in heads)
