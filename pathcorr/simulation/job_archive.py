"""Archiving a simulated job (``pathcorr run``): its cell, its training and its run.

The simulation side of the archive: :mod:`pathcorr.archive` itself knows nothing of the
simulator; this writes a :class:`~pathcorr.simulation.job.JobResult` with the archive's own
records.
"""

from __future__ import annotations

from datetime import datetime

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
from pathcorr.simulation.job import JobResult


def archive_job(archive: ArchiveStore, result: JobResult, cell_text: str, time: str | datetime,
                run_id: str, workobject_id: str) -> tuple[str, str]:
    """Archive a simulated job: its cell (text as loaded), its training and its run.

    The run carries the job's joint estimate and correction tables as its result
    ``pipeline`` (:mod:`pathcorr.archive.results`). Returns the (cell id, training id); the
    settings record the seed and the motion mode.
    """
    cell = result.cell
    settings = {"source": "simulator", "seed": result.seed, "motion": result.mode}
    cell_id = write_cell(archive, CellRecord(cell.name, cell.source, cell_text))
    training_id = write_training(archive, TrainingRecord.from_cell(
        cell, result.trainings, time, cell_id, settings=settings))
    write_run(archive, RunRecord.from_raw(run_id, time, workobject_id, cell, result.raw, result.corrections,
                                          training_id=training_id, cell_id=cell_id, settings=settings,
                                          results={PIPELINE: outcome_result(
                                              result.run.estimate, result.run.tables,
                                              consistency=result.run.consistency)}))
    return cell_id, training_id
