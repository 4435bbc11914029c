"""Shared fixtures: the robot models in ../shared/robots and the embedded default cell."""

from __future__ import annotations

from pathlib import Path

import pytest

ROBOTS_DIR = Path(__file__).resolve().parents[2] / "shared" / "robots"
"""Real industrial URDFs and OPW parameter files, shared outside the repository."""


@pytest.fixture(scope="session")
def robots_dir() -> Path:
    """The shared robot models directory; skips the test when it is absent."""
    if not ROBOTS_DIR.is_dir():
        pytest.skip(f"shared robot models not found at {ROBOTS_DIR}")
    return ROBOTS_DIR


@pytest.fixture(scope="session")
def default_cell():
    """The embedded default cell (:class:`pathcorr.cell.model.Cell`), loaded once per session.

    Imported here rather than at module level so that a broken cell loader fails only the
    tests that use the cell, not the collection of every test file.
    """
    from pathcorr.cell.loader import load_cell

    return load_cell()
