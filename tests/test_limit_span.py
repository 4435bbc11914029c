"""`cell check` warns when a robot's correction limits are tighter than its tolerances need."""

import numpy as np
import pytest

from pathcorr.cell.loader import default_cell_path, load_cell
from pathcorr.cli import main
from planner.limit_span import correction_sigmas, limit_doubts
from planner.outcome import STOP_EXIT

DEFAULT = default_cell_path().read_text(encoding="utf-8")
TIGHT = DEFAULT.replace("translation_mm = 14.0\nrotation_deg = 2.0\ndof_mm = [14.0, 12.0, 12.0]",
                        "translation_mm = 5.0\nrotation_deg = 2.0\ndof_mm = [5.0, 4.0, 4.0]")


def test_the_shipped_cells_limits_admit_their_tolerances():
    for path in sorted(default_cell_path().parent.glob("*.toml")):
        if "line" not in path.name:
            assert limit_doubts(load_cell(path)) == (), path.name


def test_a_pure_translation_tolerance_needs_its_own_sigma_at_every_point(tmp_path):
    # no rotation and no production deviation: the needed correction over bodies is the placement
    # translation itself, 1 mm per axis, at every path point and in any table frame (a rotation
    # of an isotropic covariance)
    still = "placement_sigma_deg = [0.0, 0.0, 0.0]"
    text = (DEFAULT.replace("placement_sigma_deg = [0.15, 0.15, 0.15]", still)
            .replace("production_sigma_mm = [0.4, 0.4, 0.4]", "production_sigma_mm = [0.0, 0.0, 0.0]"))
    assert text.count(still) == 1
    path = tmp_path / "c.toml"
    path.write_text(text, encoding="utf-8")
    cell = load_cell(path)
    for program in cell.applications:
        axes, largest = correction_sigmas(cell, program)
        np.testing.assert_allclose(axes, 1e-3, rtol=1e-9)
        np.testing.assert_allclose(largest, 1e-3, rtol=1e-9)


def test_a_limit_that_stops_ordinary_bodies_is_named_with_what_it_needs(tmp_path, capsys):
    path = tmp_path / "tight.toml"
    path.write_text(TIGHT, encoding="utf-8")
    (doubt,) = limit_doubts(load_cell(path))
    assert doubt.field == "robots.weld1.limits.dof_mm[2]"
    assert "program 'weld' needs 9.9 mm at point 'WR27' against the limit 4.0 mm" in doubt.message
    assert "on_reject = stop" in doubt.message
    assert main(["cell", "check", "--strict", str(path)]) == 1
    assert "robots.weld1.limits.dof_mm[2]" in capsys.readouterr().err


@pytest.mark.parametrize("seed", [2])
def test_the_warned_limit_does_stop_bodies_and_the_widened_one_does_not(tmp_path, seed):
    # the warning's claim against the simulator: with the old 4 mm limit seed 2's body stops the
    # line (weld rows rejected), with the shipped limit the same body runs
    path = tmp_path / "tight.toml"
    path.write_text(TIGHT, encoding="utf-8")
    assert main(["run", "--cell", str(path), "--seed", str(seed), "--no-archive"]) == STOP_EXIT
    assert main(["run", "--seed", str(seed), "--no-archive"]) == 0
