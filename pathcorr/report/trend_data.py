"""The series a trend charts, read from an archive's runs (mm and degrees at this edge).

Per correction point the joint estimate's local deviation ``d_i`` (what is left of the
point's correction once the work-object pose is taken out: the part, not its placement) in
each trained DOF of the point's training frame, and the work-object pose correction
``theta`` in its six components; per point whether the run measured it (failed: no feature)
and whether the estimate called it an outlier. Runs in archive time order; a run without the
production result (``pipeline``), or of another point list, is left out and named.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pathcorr.archive import list_runs, read_cell, read_run
from pathcorr.archive.results import PIPELINE
from pathcorr.archive.store import COMPLETE, ArchiveStore
from pathcorr.cell.loader import parse_cell_text
from pathcorr.cell.model import Cell
from pathcorr.errors import ArchiveError, CellError
from pathcorr.geometry import DOF_NAMES, dof_indices
from pathcorr.report.trend import TrendError

POSE_NAMES = tuple(f"pose {d}" for d in DOF_NAMES)
"""Series names of the work-object pose correction."""


@dataclass(frozen=True)
class TrendData:
    """What the trend charts, over T runs.

    ``values`` (T, S) in ``unit`` (mm or deg): first the points' trained DOFs (``names``
    ``"<point> <dof>"``), then the pose (:data:`POSE_NAMES`); ``point_of`` (S,) the point
    index of each series (-1 for the pose); ``failed``, ``outlier`` (T, N) bool per point;
    ``skipped`` the runs left out, with the reason.
    """

    run_ids: tuple[str, ...]
    times: tuple[str, ...]
    point_names: tuple[str, ...]
    names: tuple[str, ...]
    unit: tuple[str, ...]
    point_of: np.ndarray
    values: np.ndarray
    failed: np.ndarray
    outlier: np.ndarray
    skipped: tuple[str, ...]


def deviation_series(cell: Cell,
                     deviations: np.ndarray) -> tuple[list[str], list[str], list[int], np.ndarray]:
    """Names, units, point indices and values (mm / deg) of the trained DOFs of ``deviations``
    (N, 6) m, rad in work-object axes, expressed in each point's training frame."""
    names, unit, point_of, values = [], [], [], []
    for i, p in enumerate(cell.measurement.points):
        R = p.R_wobj_train
        d = np.concatenate([R.T @ deviations[i, :3] * 1e3, np.degrees(R.T @ deviations[i, 3:])])
        for k in dof_indices(p.dofs):
            names.append(f"{p.name} {DOF_NAMES[k]}")
            unit.append("mm" if k < 3 else "deg")
            point_of.append(i)
            values.append(d[k])
    return names, unit, point_of, np.array(values)


def read_trend(archive: ArchiveStore, run_ids: Sequence[str] | None = None) -> TrendData:
    """The :class:`TrendData` of ``run_ids`` (default: every complete run, by time)."""
    infos = [i for i in list_runs(archive) if i.status == COMPLETE]
    ids = [i.run_id for i in infos] if run_ids is None else list(run_ids)
    cells: dict[str, Cell] = {}
    rows, skipped, kept, times, failed, outlier = [], [], [], [], [], []
    names: list[str] = []
    unit: list[str] = []
    point_of: list[int] = []
    points: tuple[str, ...] | None = None
    for run_id in ids:
        run = read_run(archive, run_id, profiles=False)
        if PIPELINE not in run.results or run.cell_id is None or run.corrections is None:
            skipped.append(f"{run_id}: no production result ({PIPELINE!r}) to chart")
            continue
        if run.cell_id not in cells:
            rec = read_cell(archive, run.cell_id)
            try:
                cells[run.cell_id] = parse_cell_text(rec.text, rec.source)
            except CellError as exc:
                skipped.append(f"{run_id}: its cell does not load ({exc})")
                continue
        cell = cells[run.cell_id]
        if points is None:
            points = run.point_names
        if run.point_names != points or tuple(p.name for p in cell.measurement.points) != points:
            skipped.append(f"{run_id}: other correction points than the first run charted")
            continue
        a = run.results[PIPELINE].arrays
        try:
            n, u, po, v = deviation_series(cell, a["estimate.deviations"])
            theta = a["estimate.theta"]
            out = np.asarray(a["estimate.outlier"], dtype=bool)
        except KeyError as exc:
            raise ArchiveError(f"run {run_id!r}: its result {PIPELINE!r} lacks {exc}") from exc
        ok = np.asarray(run.corrections.features.ok, dtype=bool)
        v = np.where(ok[po], v, np.nan)  # a failed point's deviation is a prediction, not a value
        names, unit, point_of = n, u, po
        rows.append(np.concatenate([v, theta[:3] * 1e3, np.degrees(theta[3:])]))
        kept.append(run_id)
        times.append(run.time)
        failed.append(~ok)
        outlier.append(out)
    if not rows:
        raise TrendError("no run to chart: " + ("; ".join(skipped) or "the archive has no complete runs"))
    return TrendData(tuple(kept), tuple(times), points or (), (*names, *POSE_NAMES),
                     (*unit, "mm", "mm", "mm", "deg", "deg", "deg"),
                     np.array([*point_of, *([-1] * 6)]), np.array(rows), np.array(failed),
                     np.array(outlier), tuple(skipped))
