"""A :class:`~pathcorr.report.view.RunView` from where runs live: an in-process job
(``pathcorr run``) or an archived run (``pathcorr report ARCHIVE RUN``).

The job is taken as it is (duck-typed: this module does not import the simulator); an
archived run is read with its cell, its training and its production result ``pipeline``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pathcorr.archive import read_cell, read_run, read_training
from pathcorr.archive.results import CONSISTENCY, PIPELINE, read_tables
from pathcorr.archive.store import ArchiveStore
from pathcorr.cell.loader import parse_cell_text
from pathcorr.errors import ArchiveError
from pathcorr.report.view import RunView, view_of_run

if TYPE_CHECKING:
    from pathcorr.simulation.job import JobResult


def view_of_job(result: JobResult, title: str | None = None) -> RunView:
    """The page's view of a simulated job (its flags: :meth:`JobResult.flags`)."""
    est, cell = result.run.estimate, result.cell
    condition = np.array([np.nan if t is None else t.condition for t in result.trainings])
    consistency = result.run.consistency.summary() if result.run.consistency else None
    title = title or f"cell {cell.name!r}, simulated run (seed {result.seed}, {result.mode})"
    return view_of_run(title, cell, est.corrections, est.cov, est.theta, est.T_cov, result.run.tables,
                       condition, [result.flags(i) for i in range(len(result.trainings))], consistency)


def archived_flags(corrections, outlier: np.ndarray, trainings) -> list[list[str]]:
    """Per point the flags of an archived run: no feature (reason), ill-posed training,
    beyond the trained range, outlier (the job's flags without the simulator's linearity check)."""
    out = []
    for i in range(len(outlier)):
        f = []
        if not corrections.features.ok[i]:
            f.append(f"no feature ({corrections.features.reason[i] or 'not found'})")
        t = trainings[i] if trainings is not None else None
        if t is not None and t.is_ill_posed:
            f.append("ill-posed" + (f" ({','.join(t.ill_posed_dofs)})" if t.ill_posed_dofs else ""))
        if corrections.beyond_training[i]:
            f.append(f"beyond-training ({corrections.range_ratio[i]:.1f} steps)")
        if outlier[i]:
            f.append("outlier")
        out.append(f)
    return out


def view_of_archived(archive: ArchiveStore, run_id: str) -> RunView:
    """The page's view of archived run ``run_id`` (:class:`ArchiveError` naming what is missing)."""
    run = read_run(archive, run_id, profiles=False)
    if PIPELINE not in run.results or run.cell_id is None or run.corrections is None:
        raise ArchiveError(f"run {run_id!r}: no production result {PIPELINE!r} with its cell to report")
    rec = read_cell(archive, run.cell_id)
    cell = parse_cell_text(rec.text, rec.source)
    trainings = read_training(archive, run.training_id).trainings if run.training_id else None
    result = run.results[PIPELINE]
    a = result.arrays
    try:
        corr, cov, theta, T_cov = (a[f"estimate.{k}"] for k in ("corrections", "cov", "theta", "T_cov"))
        outlier = np.asarray(a["estimate.outlier"], dtype=bool)
    except KeyError as exc:
        raise ArchiveError(f"run {run_id!r}: its result {PIPELINE!r} lacks {exc}") from exc
    condition = (np.array([t.condition for t in trainings]) if trainings is not None
                 else np.full(len(run.point_names), np.nan))
    title = f"cell {cell.name!r}, run {run_id} ({run.time}, work object {run.workobject_id})"
    return view_of_run(title, cell, corr, cov, theta, T_cov, read_tables(result), condition,
                       archived_flags(run.corrections, outlier, trainings), result.attrs.get(CONSISTENCY))
