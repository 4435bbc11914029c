"""The archive of runs: one zarr (format v3) store per cell, write-once, documented in docs/archive.md.

Paper sec. 6: offline correction is traceable because every correction maps exactly to a
robot path point. The archive keeps what makes that so: the cell file as loaded, every
training (x0, s0, S, J, samples), and every run (profiles, reported poses, features,
quality, corrections, and later stages' results), each with the software and settings that
produced it.

:mod:`pathcorr.archive.store` is the generic layer (nodes, completion records, format
version); :mod:`pathcorr.archive.records` maps the typed records onto it.
"""

from pathcorr.archive.listing import RunInfo, list_runs
from pathcorr.archive.records import (
    CellRecord,
    Result,
    RunRecord,
    TrainingRecord,
    add_result,
    correction_summary,
    read_cell,
    read_field,
    read_run,
    read_runs,
    read_training,
    software_versions,
    training_ids,
    utc_time,
    write_cell,
    write_run,
    write_training,
)
from pathcorr.archive.store import (
    COMPLETE,
    DAMAGED,
    FORMAT_ATTR,
    FORMAT_VERSION,
    INCOMPLETE,
    ArchiveStore,
    Head,
    Node,
    open_archive,
)

__all__ = [
    "COMPLETE",
    "DAMAGED",
    "FORMAT_ATTR",
    "FORMAT_VERSION",
    "INCOMPLETE",
    "ArchiveStore",
    "CellRecord",
    "Head",
    "Node",
    "Result",
    "RunInfo",
    "RunRecord",
    "TrainingRecord",
    "add_result",
    "correction_summary",
    "list_runs",
    "open_archive",
    "read_cell",
    "read_field",
    "read_run",
    "read_runs",
    "read_training",
    "software_versions",
    "training_ids",
    "utc_time",
    "write_cell",
    "write_run",
    "write_training",
]
