"""`pathcorr cell check` finds what the run would find: unreachable points, features the sensor
does not see, DOFs the training cannot see; each named with program, point, feature and field.
The truth for each case is the run itself (``pathcorr run`` on the same cell loses those points)."""

from pathcorr.cell.geometry_check import geometry_problems
from pathcorr.cell.loader import default_cell_path, load_cell
from pathcorr.cli import main

DEFAULT = default_cell_path().read_text(encoding="utf-8")
PILLAR_TILT = "tilt_deg = [-35.0, 0.0, 0.0]      # look into the T-joint's inside corner"


def cell_file(tmp_path, old: str, new: str):
    assert DEFAULT.count(old) == 1, old
    path = tmp_path / "c.toml"
    path.write_text(DEFAULT.replace(old, new), encoding="utf-8")
    return path


def test_the_shipped_default_cell_has_no_geometry_problem():
    assert geometry_problems(load_cell()) == ()


def test_a_feature_seen_from_behind_is_named_per_point(tmp_path):
    # the pillar's fillet seen from the wall's back (tilted the other way by 70 deg more)
    found = geometry_problems(load_cell(cell_file(tmp_path, PILLAR_TILT, "tilt_deg = [35.0, 0.0, 0.0]")))
    assert found and all(p.where.startswith("programs.measure: point 'B0") and "feature 'pillar'" in p.where
                         for p in found)
    assert all("tilt_deg" in p.message for p in found)


def test_an_unseen_dof_is_named_alone(tmp_path):
    # the sill's step edge trained along the seam too: x cannot be seen (issue 15's example)
    text = 'dofs = ["y", "z", "rx"]\nstep_mm = 4.0'
    wider = 'dofs = ["x", "y", "z", "rx"]\nstep_mm = 4.0'
    found = geometry_problems(load_cell(cell_file(tmp_path, text, wider)))
    sill = [p for p in found if "feature 'sill'" in p.where]
    assert len(sill) == 20 and all("cannot see x (rank 3 of 4)" in p.message for p in sill)


def test_an_unreachable_program_is_named_and_cell_check_fails(tmp_path, capsys):
    # the weld robot's base 3 m further away: none of its points is in reach
    path = cell_file(tmp_path, "xyz_mm = [2500.0, 0.0, 0.0]", "xyz_mm = [5500.0, 0.0, 0.0]")
    found = geometry_problems(load_cell(path))
    assert found and all(p.where.startswith("programs.weld: point ") for p in found)
    assert all("robot 'weld1' cannot reach it" in p.message and "robots.weld1.base" in p.message
               for p in found)
    assert main(["cell", "check", str(path)]) == 1
    out, err = capsys.readouterr()
    assert out == "" and err.count("pathcorr: error: ") == len(found)
