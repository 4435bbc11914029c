"""A correction table as CSV: one header line, one line per path point in path order.

Columns: ``point``, ``index`` (0-based), ``status``, ``status_code``, ``limit``, ``held``,
the correction ``dx_mm, dy_mm, dz_mm, drx_deg, dry_deg, drz_deg`` (the table's 6-vector:
translation and rotation vector, in the table's axes), the same correction as a KUKA frame
``A_deg, B_deg, C_deg`` and an ABB quaternion ``q1..q4`` (w first), ``sigma_mm`` and
``clipped_by`` with ``clipped_by_unit``. Lines starting with ``#`` before the header say
where the table comes from. Values with 6 decimals.
"""

from __future__ import annotations

import csv
import io

import numpy as np

from pathcorr.geometry import abb_quaternion_from_rotation as abb_q
from pathcorr.geometry import correction_pose, correction_to_mm_deg, kuka_abc_from_rotation
from pathcorr.report.export_rows import ExportError, ExportHeader, ParsedRow, status_code
from planner.table import STATUSES, CorrectionTable

DECIMALS = 6
COLUMNS = ("point", "index", "status", "status_code", "limit", "held", "dx_mm", "dy_mm", "dz_mm",
           "drx_deg", "dry_deg", "drz_deg", "A_deg", "B_deg", "C_deg", "q1", "q2", "q3", "q4", "sigma_mm",
           "clipped_by", "clipped_by_unit")


def write(table: CorrectionTable, header: ExportHeader) -> str:
    """The CSV text of ``table``."""
    buf = io.StringIO()
    buf.write(f"# pathcorr corrections: run {header.run_id}, cell {header.cell}, program {header.program}, "
              f"robot {header.robot}, {header.frame} axes\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    f = f".{DECIMALS}f"
    for row in table.rows:
        R = correction_pose(row.correction)[:3, :3]
        rot = row.limit == "rotation"
        values = [*correction_to_mm_deg(row.correction), *kuka_abc_from_rotation(R), *abb_q(R),
                  row.sigma * 1e3]
        w.writerow([row.name, row.index, row.status, status_code(row.status), row.limit, int(row.held),
                    *(format(float(v), f) for v in values),
                    format(float(np.degrees(row.clipped_by) if rot else row.clipped_by * 1e3), f),
                    "deg" if rot else "mm"])
    return buf.getvalue()


def parse(text: str) -> list[ParsedRow]:
    """The rows of a CSV written by :func:`write`; the pose from the 6-vector columns."""
    from pathcorr.geometry import correction_from_mm_deg

    lines = [ln for ln in text.splitlines() if not ln.startswith("#")]
    reader = csv.DictReader(lines)
    if tuple(reader.fieldnames or ()) != COLUMNS:
        raise ExportError(f"correction CSV: expected the columns {', '.join(COLUMNS)}")
    rows = []
    for k, r in enumerate(reader, start=2):
        if r["status"] not in STATUSES:
            raise ExportError(f"correction CSV line {k}: unknown status {r['status']!r}")
        dx = correction_from_mm_deg(np.array([float(r[c]) for c in COLUMNS[6:12]]))
        rows.append(ParsedRow(r["point"], r["status"], correction_pose(dx), float(r["sigma_mm"])))
    return rows
