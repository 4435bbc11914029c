"""What every export format carries per row: the shared row form, status codes, identifiers.

The format modules (:mod:`~pathcorr.report.export_krl`, ``export_rapid``, ``export_fanuc``,
``export_csv``) build on these; :mod:`pathcorr.report.exports` is their registry.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from pathcorr.errors import PathcorrError
from pathcorr.geometry import correction_pose
from planner.table import STATUSES, CorrectionTable


class ExportError(PathcorrError):
    """An export that cannot be written or read back (unknown format, malformed text)."""


@dataclass(frozen=True)
class ExportHeader:
    """Where a table comes from: the run, the cell, and the table's own identity."""

    run_id: str
    cell: str
    program: str
    robot: str
    frame: str


@dataclass(frozen=True)
class ParsedRow:
    """One row read back from an export: ``pose`` (4, 4) the correction frame (m)."""

    name: str
    status: str
    pose: np.ndarray
    sigma_mm: float


def header_of(table: CorrectionTable, run_id: str, cell: str) -> ExportHeader:
    """The :class:`ExportHeader` of ``table`` of run ``run_id`` of ``cell``."""
    return ExportHeader(run_id, cell, table.program, table.robot, table.frame)


def row_poses(table: CorrectionTable) -> np.ndarray:
    """(n, 4, 4) each row's correction as a frame (:func:`pathcorr.geometry.correction_pose`)."""
    return np.array([correction_pose(r.correction) for r in table.rows]).reshape(-1, 4, 4)


def status_code(status: str) -> int:
    """The numeric code of a row status (its index in :data:`planner.table.STATUSES`)."""
    return STATUSES.index(status)


def status_of(code: int, where: str) -> str:
    """The status of a numeric code; :class:`ExportError` naming ``where`` if there is none."""
    if not 0 <= code < len(STATUSES):
        raise ExportError(f"{where}: status code {code} is not one of 0..{len(STATUSES) - 1}")
    return STATUSES[code]


def identifier(prefix: str, name: str, most: int = 24) -> str:
    """A controller identifier: ``prefix`` + ``name`` with every other character as ``_``,
    at most ``most`` characters (KRL: 24)."""
    return (prefix + re.sub(r"[^A-Za-z0-9_]", "_", name))[:most]
