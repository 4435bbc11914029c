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

from collections.abc import Callable

from pathcorr.errors import unknown_choice
from pathcorr.report import export_csv, export_fanuc, export_krl, export_rapid
from pathcorr.report.export_rows import (
    ExportError,
    ExportHeader,
    ParsedRow,
    header_of,
    identifier,
    row_poses,
    status_code,
    status_of,
)
from planner.table import CorrectionTable

__all__ = ["FORMATS", "ExportError", "ExportHeader", "ParsedRow", "export_text", "header_of", "identifier",
           "parse_export", "row_poses", "status_code", "status_of", "suffix"]


def _formats() -> dict[str, tuple[Callable, Callable, str]]:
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
