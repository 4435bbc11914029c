"""The work object's tolerances against the sensor's view and the trained range (cell check).

Truths: the analytic displacement of a rotation about the work-object origin (sigma times
the lever arm, perpendicular to it); the shipped default cell, whose tolerances stay within
its sensor's view; the shipped frame rail, whose far points leave the view in the Monte-Carlo
(tests/test_any_cell.py names them).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pathcorr.cell.loader import default_cell_path, load_cell
from pathcorr.cell.tolerance_span import SIGMAS, displacement_covariance, span_doubts
from pathcorr.cli import main


def test_a_rotation_moves_each_point_by_sigma_times_its_lever_arm(default_cell):
    sigma = np.radians(0.2)
    wobj = replace(default_cell.workobject, placement_sigma=np.array([0, 0, 0, 0, 0, sigma]),
                   production_sigma=np.zeros(6))
    cov = displacement_covariance(replace(default_cell, workobject=wobj))
    p = np.array([q.T_wobj_feature[:3, 3] for q in default_cell.measurement.points])
    lever = np.hypot(p[:, 0], p[:, 1])  # about z: the lever arm in the xy plane
    np.testing.assert_allclose(np.sqrt(np.trace(cov, axis1=1, axis2=2)), sigma * lever, rtol=1e-12)
    np.testing.assert_allclose(cov[:, 2, 2], 0.0, atol=1e-18)  # nothing along the axis


def test_the_default_cell_stays_within_its_view_and_training(default_cell):
    assert span_doubts(default_cell) == ()


def test_tolerances_beyond_the_view_and_the_training_are_named(default_cell):
    wobj = replace(default_cell.workobject, placement_sigma=default_cell.workobject.placement_sigma * 20)
    found = span_doubts(replace(default_cell, workobject=wobj))
    assert len(found) == 2
    view, steps = (str(d) for d in found)
    assert "beyond half the view of the sensor" in view and "a second pass" in view
    assert "training steps at point" in steps and "train with larger steps" in steps
    assert f"at {SIGMAS:g} sigma" in view


def test_cell_check_warns_about_the_frame_rail_and_strict_refuses_it(capsys):
    path = default_cell_path().parent / "frame-rail-kr210.toml"
    assert main(["cell", "check", str(path)]) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "beyond half the view" in err
    assert main(["cell", "check", "--strict", str(path)]) == 1


@pytest.mark.parametrize("name", ["upright-panel-irb2400", "floor-pan-m20ia"])
def test_the_other_shipped_cells_stay_within_view(name):
    assert span_doubts(load_cell(default_cell_path().parent / f"{name}.toml")) == ()
