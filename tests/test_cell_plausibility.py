"""Unit slips that load are found: `pathcorr cell check` warns, naming the field; --strict fails."""

import pytest

from pathcorr.cell.loader import default_cell_path, load_cell
from pathcorr.cell.plausibility import doubts
from pathcorr.cli import main

DEFAULT = default_cell_path().read_text(encoding="utf-8")


def cell_file(tmp_path, old: str, new: str):
    """The default cell with the first ``old`` after ``[section]`` replaced by ``new``."""
    section, _, rest = old.partition("|")
    start = DEFAULT.index(section)
    at = DEFAULT.index(rest, start)
    path = tmp_path / "c.toml"
    path.write_text(DEFAULT[:at] + new + DEFAULT[at + len(rest):], encoding="utf-8")
    return path


def test_the_default_cell_raises_no_doubt():
    assert doubts(load_cell()) == ()


SLIPS = [
    # (edit "[section]|old text", new text, field named, words of the message)
    ("[robots.weld1.limits]|translation_mm = 14.0", "translation_mm = 0.005",
     "robots.weld1.limits.translation_mm", "0.005 mm is outside the usual 0.05-100 mm"),
    ("[robots.weld1]\nrole|process_tolerance_mm = 0.7", "process_tolerance_mm = 0.0007",
     "robots.weld1.process_tolerance_mm", "below the robot's repeatability"),
    ("[workobject]|production_sigma_mm = [", "production_sigma_mm = [0.0008, 0.0008, 0.0008] #[",
     "workobject.production_sigma_mm", "below 1 um"),
    ("[robots.weld1.base]|xyz_mm = [", "xyz_mm = [2.5, 0.0, 0.0] #[",
     "robots.weld1.base.xyz_mm", "2.5 mm from the world origin while the cell spans"),
]


@pytest.mark.parametrize("edit, new, field, words", SLIPS)
def test_a_unit_slip_is_named(tmp_path, edit, new, field, words):
    found = doubts(load_cell(cell_file(tmp_path, edit, new)))
    assert [d.field for d in found] == [field], found
    assert words in found[0].message and "written in metres?" in found[0].message


def test_cell_check_warns_and_strict_fails(tmp_path, capsys):
    path = cell_file(tmp_path, *SLIPS[0][:2])
    assert main(["cell", "check", str(path)]) == 0
    out, err = capsys.readouterr()
    # the slip, and (planner.limit_span) the limit far below what the tolerances need
    assert "2 warnings" in out and f"warning: {path}: robots.weld1.limits.translation_mm: " in err
    assert "needs 9.9 mm at point" in err
    assert main(["cell", "check", "--strict", str(path)]) == 1
    out, err = capsys.readouterr()
    assert out == "" and f"error: {path}: robots.weld1.limits.translation_mm: " in err
