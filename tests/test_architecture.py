"""docs/architecture.md lists every module of the tree under its folder, and nothing else."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("pathcorr", "estimation", "planner", "studies", "benchmarks")
HEADING = re.compile(r"^### `([\w/]+)/`")
ROW = re.compile(r"^\| ([^|]+) \|")


def documented() -> set[str]:
    """Paths (from the root) of the modules the page's tables list, by their section."""
    out, folder = set(), None
    for line in (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8").splitlines():
        if m := HEADING.match(line):
            folder = m.group(1)
        elif line.startswith("## "):
            folder = None
        elif folder and (m := ROW.match(line)):
            out |= {f"{folder}/{name}" for name in re.findall(r"`([\w]+\.py)`", m.group(1))}
    return out


def in_tree() -> set[str]:
    return {str(p.relative_to(ROOT)) for top in FOLDERS for p in (ROOT / top).rglob("*.py")
            if p.name != "__init__.py"}


def test_every_module_is_listed_in_the_architecture_page():
    missing = sorted(in_tree() - documented())
    assert not missing, f"modules not listed in docs/architecture.md: {missing}"


def test_the_architecture_page_lists_no_module_that_does_not_exist():
    stale = sorted(documented() - in_tree())
    assert not stale, f"docs/architecture.md lists modules that do not exist: {stale}"


def test_the_parser_reads_sections():
    # guards against a parser that finds nothing and so passes the two tests above vacuously
    assert {"pathcorr/correction/station.py", "estimation/estimate.py",
            "planner/points/report.py", "benchmarks/recompute.py"} <= documented()
