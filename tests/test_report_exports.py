"""The robots' own formats (issue 19, item 3): each export parses back to its table.

Truths: the table itself (translation within the format's printed precision, status, name,
sigma) and scipy's rotations: the rotation vector of each row through
``Rotation.from_rotvec`` against the printed angles / quaternion read by scipy with the
vendor's convention (KUKA and FANUC: extrinsic x-y-z = intrinsic Z-Y-X; ABB: w first).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pathcorr.report.exports import (
    FORMATS,
    ExportError,
    ExportHeader,
    export_text,
    parse_export,
)
from planner.table import STATUSES, CorrectionRow, CorrectionTable

PRECISION_MM = {"krl": 0.5e-4, "rapid": 0.5e-4, "fanuc": 0.5e-3, "csv": 0.5e-6}
"""Half a unit of the last printed digit."""
ROTATION_DEG = {"krl": 1.5e-4, "rapid": 1e-5, "fanuc": 1.5e-3, "csv": 2e-4}
"""The rotation's printed precision (three angles of 4 or 3 decimals; quaternions of 8 or 6)."""
HEADER = ExportHeader("run-1", "test cell", "weld seam-2", "weld1", "wobj")


def _table(n: int = 9, seed: int = 3) -> CorrectionTable:
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        c = np.concatenate([rng.normal(0, 2e-3, 3), rng.normal(0, np.radians(3), 3)])
        status = STATUSES[i % len(STATUSES)]
        if status in ("rejected", "unavailable"):
            c = np.zeros(6)
        limit = "rotation" if status == "clipped" else ""
        rows.append(CorrectionRow(f"W{i:02d}", i, status, c, float(rng.uniform(1e-5, 3e-4)), limit,
                                  0.01 if limit else 0.0))
    return CorrectionTable("weld1", "weld seam-2", "wobj", "kuka", tuple(rows), 0.0)


@pytest.mark.parametrize("fmt", FORMATS)
def test_each_format_parses_back_to_the_table_within_its_printed_precision(fmt):
    table = _table()
    got = parse_export(export_text(table, fmt, HEADER), fmt)
    assert [r.name for r in got] == [r.name for r in table.rows]
    assert [r.status for r in got] == list(table.statuses)
    tol = PRECISION_MM[fmt]
    for parsed, row in zip(got, table.rows, strict=True):
        assert np.allclose(parsed.pose[:3, 3] * 1e3, row.correction[:3] * 1e3, atol=tol * 1.01)
        assert abs(parsed.sigma_mm - row.sigma * 1e3) <= tol * 1.01
        R_want = Rotation.from_rotvec(np.array(row.correction[3:]))
        angle = (Rotation.from_matrix(parsed.pose[:3, :3]) * R_want.inv()).magnitude()
        assert np.degrees(angle) < ROTATION_DEG[fmt], (fmt, row.name)


def _angles(text: str, fmt: str) -> list[Rotation]:
    num = r"[-+]?\d+\.\d+"
    if fmt == "krl":
        abc = re.findall(rf"A ({num}),B ({num}),C ({num})", text)
        return [Rotation.from_euler("ZYX", [float(v) for v in a], degrees=True) for a in abc]
    if fmt == "fanuc":
        wpr = re.findall(rf"W:\s*({num})\s+P:\s*({num})\s+R:\s*({num})", text)
        return [Rotation.from_euler("xyz", [float(v) for v in a], degrees=True) for a in wpr]
    if fmt == "rapid":
        q = re.findall(rf"\],\[({num}),({num}),({num}),({num})\]\]", text)
        return [Rotation.from_quat([float(v) for v in a], scalar_first=True) for a in q]
    rows = [ln.split(",") for ln in text.splitlines()[2:]]
    return [Rotation.from_quat([float(v) for v in r[15:19]], scalar_first=True) for r in rows]


@pytest.mark.parametrize("fmt", FORMATS)
def test_the_printed_rotations_are_the_vendors_convention_read_by_scipy(fmt):
    table = _table(12, seed=8)
    rotations = _angles(export_text(table, fmt, HEADER), fmt)
    assert len(rotations) == len(table.rows)
    for got, row in zip(rotations, table.rows, strict=True):
        angle = (got * Rotation.from_rotvec(np.array(row.correction[3:])).inv()).magnitude()
        assert np.degrees(angle) < ROTATION_DEG[fmt]


def test_krl_identifiers_fit_and_a_damaged_export_is_refused():
    text = export_text(_table(), "krl", HEADER)
    assert "DEFDAT PC_WELD_SEAM_2 PUBLIC" in text and "DECL GLOBAL FRAME PC_WELD_SEAM_2_OFS[9]" in text
    with pytest.raises(ExportError, match="ST and SIG"):
        parse_export(text.replace("PC_WELD_SEAM_2_ST[3]=2\n", ""), "krl")
    with pytest.raises(ExportError, match="unknown export format 'xml'"):
        export_text(_table(), "xml", HEADER)


def test_the_default_jobs_tables_export_in_every_format(default_job):
    for table in default_job.run.tables.values():
        for fmt in FORMATS:
            got = parse_export(export_text(table, fmt, HEADER), fmt)
            assert len(got) == len(table.rows)
            assert np.allclose([g.pose[:3, 3] for g in got], table.corrections[:, :3],
                               atol=PRECISION_MM[fmt] * 1e-3 * 1.01)
