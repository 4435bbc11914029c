"""Recomputing a line archive's station visits: a work object's record across stations, again.

A visit (:mod:`pathcorr.archive.line_records`) names its measurement run and holds the
station's re-find values. Recomputing it is the line server's computation from the archive
alone: the measurement run recomputed from its archived features and robot offsets with its
own (or another) training and the settings (:func:`pathcorr.recompute.core.recompute_run`, as
``pathcorr recompute`` does for every run), its shape carried to the station of the archived
line file, the station's estimate from the archived re-find values and its tables
(:func:`pathcorr.line.station_run.solve_station`). With the run's own training and the default
settings this reproduces the archived tables (to round-off: the recomputation's estimate is
solved on a shared factorisation and its planner compiled up front); :class:`VisitChange`
says by how much. A visit that cannot be recomputed fails alone, named with the reason.
Nothing is written (a station visit has no recomputed result node yet).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass

import numpy as np

from estimation.line import LineSettings
from pathcorr.archive.line_records import StationVisit, read_line, read_visits
from pathcorr.archive.store import ArchiveStore
from pathcorr.correction.pipeline import Features, refused
from pathcorr.errors import ArchiveError, PathcorrError
from pathcorr.line.loader import parse_line
from pathcorr.line.refinds import refind_set
from pathcorr.line.station_run import carried, solve_station, upstream_refusal
from pathcorr.recompute.core import RecomputeSettings, recompute_run
from pathcorr.recompute.worker import worker_context
from pathcorr.texttables import table

RUN_ARRAYS = ("features", "ok", "rms", "robot_offset")
"""What a visit's recomputation reads of its measurement run (never the profiles)."""


@dataclass(frozen=True)
class VisitChange:
    """One recomputed visit against its archive: the largest change of a correction (mm of
    translation, deg of rotation) and of a row's 1-sigma (mm), rows whose status changed, of
    ``rows``; or ``error``."""

    visit_id: str
    station: str
    workobject: str
    run_id: str
    rows: int = 0
    status_changes: int = 0
    max_mm: float = 0.0
    max_deg: float = 0.0
    max_sigma_mm: float = 0.0
    error: str = ""


def recompute_visit(archive: ArchiveStore, url: str, visit: StationVisit, settings: RecomputeSettings,
                    training_id: str | None = None) -> tuple[object, dict]:
    """The station's estimate and tables of ``visit`` recomputed from the archive (module docstring)."""
    node = archive.read_node(f"runs/{visit.run_id}", names=RUN_ARRAYS)
    a, at = node.arrays, node.attrs
    training = training_id or at.get("training_id")
    if training is None or at.get("cell_id") is None:
        raise ArchiveError(f"{archive.label}: run {visit.run_id} names no training or no cell")
    ctx = worker_context(url, at["cell_id"], training, settings.backend)
    features = Features(a["features"], a["ok"], tuple(at["reason"]), a["rms"])
    new = recompute_run(ctx, settings.estimation, features, a["robot_offset"])
    rec = read_line(archive, visit.line_id)
    line = parse_line(tomllib.loads(rec.text), rec.source, cell=ctx.cell)
    station = line.station(visit.station)
    est, tables = solve_station(station, carried(line, station, new), refind_set(ctx.cell, station),
                                visit.z, ctx.plan, LineSettings())
    return est, refused(tables) if upstream_refusal(new) else tables


def change_of(visit: StationVisit, tables: dict) -> VisitChange:
    """How far ``tables`` are from the visit's archived ones."""
    rows = changed = 0
    mm = deg = sig = 0.0
    for name, old in visit.tables.items():
        new = tables[name]
        c_old, c_new = np.array(old.corrections), np.array(new.corrections)
        rows += len(old.rows)
        changed += sum(a != b for a, b in zip(old.statuses, new.statuses, strict=True))
        if len(old.rows):
            d = np.abs(c_new - c_old)
            mm, deg = max(mm, float(d[:, :3].max() * 1e3)), max(deg, float(np.degrees(d[:, 3:].max())))
            ds = [abs(r.sigma - s.sigma) for r, s in zip(new.rows, old.rows, strict=True)]
            sig = max(sig, max(ds) * 1e3)
    return VisitChange(visit.visit_id, visit.station, visit.workobject_id, visit.run_id, rows, changed,
                       mm, deg, sig)


def recompute_visits(archive: ArchiveStore, url: str, settings: RecomputeSettings | None = None,
                     training_id: str | None = None) -> tuple[VisitChange, ...]:
    """Every archived station visit recomputed and compared (one failure fails its visit only)."""
    settings = settings or RecomputeSettings()
    out = []
    for visit in read_visits(archive):
        try:
            out.append(change_of(visit, recompute_visit(archive, url, visit, settings, training_id)[1]))
        except (PathcorrError, KeyError, tomllib.TOMLDecodeError) as exc:
            out.append(VisitChange(visit.visit_id, visit.station, visit.workobject_id, visit.run_id,
                                   error=f"{type(exc).__name__}: {exc}"))
    return tuple(out)


def visits_text(changes: tuple[VisitChange, ...]) -> str:
    """One line per recomputed visit: old vs new."""
    head = ["visit", "station", "work object", "measurement run", "rows", "status changed",
            "max change [mm]", "max change [deg]", "max sigma change [mm]", "error"]
    return f"station visits recomputed: {len(changes)}\n" + table(
        head, [[c.visit_id, c.station, c.workobject, c.run_id, c.rows, c.status_changes, c.max_mm, c.max_deg,
                c.max_sigma_mm, c.error or "-"] for c in changes])
