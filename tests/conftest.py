"""Shared fixtures: the embedded default cell and its default job, each built once per session.

The robot models the tests use ship in ``tests/data/`` (``tests/robot_models.py``); the
third-party models beside the checkout are used only by tests marked ``shared``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest


def _freeze(value, seen: set[int]) -> None:
    """Make every numpy array reachable from ``value`` (dataclasses, tuples, lists, dicts) read-only."""
    if id(value) in seen:
        return
    seen.add(id(value))
    if isinstance(value, np.ndarray):
        value.flags.writeable = False
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for field in dataclasses.fields(value):
            _freeze(getattr(value, field.name), seen)
    elif isinstance(value, tuple | list):
        for item in value:
            _freeze(item, seen)
    elif isinstance(value, dict):
        for item in value.values():
            _freeze(item, seen)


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

    A :class:`pathcorr.simulation.job.JobResult` shared by every test that asks for it; its
    arrays are made read-only, so that a test (or the code under test) writing into them fails
    there instead of changing what the other tests see.
    """
    from pathcorr.simulation.job import run_job

    job = run_job(default_cell)
    _freeze(job, set())
    return job
