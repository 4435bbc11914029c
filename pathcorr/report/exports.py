"""The correction table of one application program in the robots' own formats.

One module per format writes the text and parses it back (its small grammar; the tests
read every export with it): :mod:`~pathcorr.report.export_krl` (KUKA KRL data list),
:mod:`~pathcorr.report.export_rapid` (ABB RAPID module), :mod:`~pathcorr.report.export_fanuc`
(FANUC position-register listing), :mod:`~pathcorr.report.export_csv`. Every format carries
per row the point name, its status (:data:`planner.table.STATUSES`; its index is the status
code), the correction as a frame in the table's axes (mm; the rotation in the vendor's own
convention, from :mod:`pathcorr.geometry`) and the predicted 1-sigma (mm). docs/exports.md.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pathcorr.errors import PathcorrError, unknown_choice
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


def _formats() -> dict[str, tuple[Callable, Callable, str]]:
    from pathcorr.report import export_csv, export_fanuc, export_krl, export_rapid

    return {"krl": (export_krl.write, export_krl.parse, ".dat"),
            "rapid": (export_rapid.write, export_rapid.parse, ".mod"),
            "fanuc": (export_fanuc.write, export_fanuc.parse, ".va"),
            "csv": (export_csv.write, export_csv.parse, ".csv")}


FORMATS = ("krl", "rapid", "fanuc", "csv")
"""The export formats, as ``pathcorr export --format`` names them."""


def _get(fmt: str) -> tuple[Callable, Callable, str]:
    formats = _formats()
    if fmt not in formats:
        raise ExportError(unknown_choice("export format", fmt, FORMATS))
    return formats[fmt]


def export_text(table: CorrectionTable, fmt: str, header: ExportHeader) -> str:
    """The text of ``table`` in format ``fmt`` (one of :data:`FORMATS`)."""
    return _get(fmt)[0](table, header)


def parse_export(text: str, fmt: str) -> list[ParsedRow]:
    """The rows of an export in format ``fmt``, read with that format's grammar."""
    return _get(fmt)[1](text)


def suffix(fmt: str) -> str:
    """The file suffix of format ``fmt`` (``.dat``, ``.mod``, ``.va``, ``.csv``)."""
    return _get(fmt)[2]
