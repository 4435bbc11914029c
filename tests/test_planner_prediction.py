"""What the planner keeps per program between runs, against computing it afresh each run.

Truths: :meth:`estimation.Estimate.predict` at the program's points (the cache must give
its answer bit for bit, for estimates linearised at different points and of different
runs), the tables of a plan without the cache, and :class:`planner.table.CorrectionRow`
built one at a time (its checks and errors).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pathcorr.errors import PlanningError
from planner.distribute import distribute, plan_cell
from planner.prediction import PredictionCache
from planner.table import CorrectionRow


@pytest.fixture(scope="module")
def plan(default_cell):
    return plan_cell(default_cell)


def _estimates(default_job, default_cell):
    """The job's estimate, one linearised elsewhere with another pose, and one of another run."""
    from pathcorr.simulation.job import run_job

    est = default_job.run.estimate
    moved = dataclasses.replace(est, theta=est.theta + 1e-3, deviations=est.deviations * 0.5,
                                linearisation_point=est.linearisation_point + 2e-3)
    return [est, moved, run_job(default_cell, seed=5).run.estimate, est]


def test_cached_prediction_is_the_estimates_own_bit_for_bit(plan, default_job, default_cell):
    programs = [p for p in plan.programs if np.any(p.correction_point < 0)]
    assert programs
    for est in _estimates(default_job, default_cell):
        for p in programs:
            free = p.correction_point < 0
            want = est.predict(p.feature[free], p.arclength[free], p.p_feature[free])
            got = p.prediction.predict(est)
            for a, b in zip(got, want, strict=True):
                assert a.shape == b.shape and a.tobytes() == b.tobytes(), p.program.name


def test_tables_with_and_without_the_cache_are_identical(plan, default_job, default_cell):
    bare = dataclasses.replace(plan, programs=tuple(dataclasses.replace(p, prediction=None)
                                                    for p in plan.programs))
    for est in _estimates(default_job, default_cell):
        a, b = distribute(plan, est), distribute(bare, est)
        assert a.keys() == b.keys()
        for name in a:
            assert a[name].rows == b[name].rows, name


def test_an_estimate_without_its_parts_is_asked_itself():
    class Field:
        def predict(self, feature, arclength, p_wobj):
            return np.tile(p_wobj[:, :1], (1, 6)), np.broadcast_to(np.eye(6), (len(feature), 6, 6))

    cache = PredictionCache(np.array([0, 1]), np.array([0.1, 0.2]), np.array([[1.0, 0, 0], [2.0, 0, 0]]))
    mean, cov = cache.predict(Field())
    assert np.array_equal(mean[:, 0], [1.0, 2.0]) and cov.shape == (2, 6, 6)


def test_rows_made_together_equal_rows_made_one_by_one_and_fail_alike():
    names, x = ("P1", "P2", "P3"), np.arange(18.0).reshape(3, 6) * 1e-4
    together = CorrectionRow.many(names, ["ok", "clipped", "rejected"], x, [1e-4, 2e-4, 0.0],
                                  ["", "rate", ""], [0.0, 1e-5, 0.0])
    alone = [CorrectionRow("P1", 0, "ok", x[0], 1e-4),
             CorrectionRow("P2", 1, "clipped", x[1], 2e-4, "rate", 1e-5),
             CorrectionRow("P3", 2, "rejected", x[2], 0.0)]
    assert together == alone
    assert not together[1].correction.flags.writeable
    with pytest.raises(PlanningError, match="row 'P2': unknown status 'fine'"):
        CorrectionRow.many(names, ["ok", "fine", "ok"], x, [0.0] * 3, [""] * 3, [0.0] * 3)
    bad = x.copy()
    bad[2, 4] = np.nan
    with pytest.raises(PlanningError, match="row 'P3': correction must be 6 finite values"):
        CorrectionRow.many(names, ["ok"] * 3, bad, [0.0] * 3, [""] * 3, [0.0] * 3)
