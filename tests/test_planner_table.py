"""Correction rows and tables: validation and the vendor forms (protocol check values)."""

from __future__ import annotations

import numpy as np
import pytest

from pathcorr.errors import PlanningError
from pathcorr.geometry import log_so3, rotation_from_kuka_abc
from planner.table import STATUSES, CorrectionRow, CorrectionTable

CHECK_ABC = np.array([30.0, 20.0, 10.0])  # docs/protocol.md: A, B, C = 30, 20, 10 deg
CHECK_Q = np.array([0.951549, 0.038135, 0.189308, 0.239298])


def check_row(limit: str = "", clipped_by: float = 0.0) -> CorrectionRow:
    c = np.concatenate([[1e-3, 2e-3, 3e-3], log_so3(rotation_from_kuka_abc(CHECK_ABC))])
    return CorrectionRow("P1", 0, "clipped" if limit else "ok", c, 2e-4, limit, clipped_by)


def test_statuses_follow_the_protocol_order():
    assert STATUSES == ("ok", "clipped", "rejected", "flagged", "predicted", "unavailable")


@pytest.mark.parametrize("kwargs, match", [
    ({"status": "fine"}, "unknown status 'fine'; valid choices: clipped, flagged, ok"),
    ({"limit": "speed"}, "unknown limit 'speed'"),
    ({"correction": np.r_[0.0, 0.0, np.nan, 0.0, 0.0, 0.0]}, "6 finite values"),
    ({"correction": np.zeros(5)}, "6 finite values"),
])
def test_bad_rows_are_refused(kwargs, match):
    fields = {"name": "P1", "index": 0, "status": "ok", "correction": np.zeros(6), "sigma": 0.0} | kwargs
    with pytest.raises(PlanningError, match=match):
        CorrectionRow(**fields)


def test_rows_compare_by_value():
    assert check_row() == check_row() and check_row() != check_row("rotation", 1e-3)
    assert check_row() != CorrectionRow("P1", 0, "ok", np.zeros(6), 2e-4)


def test_kuka_form():
    table = CorrectionTable("r", "p", "wobj", "kuka", (check_row("translation", 5e-4),), 0.0,
                            np.eye(4)[None])
    (row,) = table.vendor_rows()
    np.testing.assert_allclose(row["correction_kuka"], [1.0, 2.0, 3.0, *CHECK_ABC], atol=1e-9)
    np.testing.assert_allclose(row["pose_kuka"], [1.0, 2.0, 3.0, *CHECK_ABC], atol=1e-9)
    np.testing.assert_allclose(row["correction_mm_deg"][:3], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(row["correction_mm_deg"][3:], np.degrees(check_row().correction[3:]))
    assert (row["sigma_mm"], row["clipped_by"], row["clipped_by_unit"]) == pytest.approx((0.2, 0.5, "mm"))
    assert "pose_abb" not in row


def test_abb_form():
    table = CorrectionTable("r", "p", "base", "abb", (check_row("rotation", np.radians(0.5)),), 0.0,
                            np.eye(4)[None])
    (row,) = table.vendor_rows()
    np.testing.assert_allclose(row["correction_abb"], [1.0, 2.0, 3.0, *CHECK_Q], atol=1e-6)
    np.testing.assert_allclose(row["pose_abb"], [1.0, 2.0, 3.0, *CHECK_Q], atol=1e-6)
    assert (row["clipped_by"], row["clipped_by_unit"]) == pytest.approx((0.5, "deg"))


def test_generic_form_and_no_poses():
    (row,) = CorrectionTable("r", "p", "wobj", "generic", (check_row(),), 0.0).vendor_rows()
    assert not {"pose_kuka", "pose_abb", "correction_kuka", "correction_abb"} & set(row)
    assert row["status"] == "ok" and row["point"] == "P1" and row["index"] == 0
