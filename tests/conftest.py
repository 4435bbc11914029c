"""Shared fixtures: the embedded default cell and its default job, each built once per session.

The robot models the tests use ship in ``tests/data/`` (``tests/robot_models.py``); the
third-party models beside the checkout are used only by tests marked ``shared``.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def default_cell():
    """The embedded default cell (:class:`pathcorr.cell.model.Cell`), loaded once per session.

    Imported here rather than at module level so that a broken cell loader fails only the
    tests that use the cell, not the collection of every test file.
    """
    from pathcorr.cell.loader import load_cell

    return load_cell()


@pytest.fixture(scope="session")
def default_job(default_cell):
    """``run_job(default_cell)`` with the cell's own seed, fly-by (what ``pathcorr run`` does), once.

    A :class:`pathcorr.simulation.job.JobResult` shared by every test that asks for it: read it,
    never change its arrays in place (copy first).
    """
    from pathcorr.simulation.job import run_job

    return run_job(default_cell)
