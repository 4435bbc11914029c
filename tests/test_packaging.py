"""The installed distribution holds every package of the source tree and the default cell."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_of_the_tree_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("pathcorr", "estimation", "planner", "studies")
        for p in (ROOT / top).rglob("__init__.py")
    }
    assert found | {"pathcorr._cells"} == listed


def test_the_default_cell_is_found():
    from pathcorr.cell.loader import default_cell_path

    assert default_cell_path().is_file()
