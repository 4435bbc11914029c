"""The safety rule on the default cell: flagged and rejected points and each on_reject."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_planner_distribute import SMALL, FieldEstimate, applied_within_limits

from planner.distribute import distribute, plan_cell
from planner.table import APPLIED

FLAGGED = (0.2, 0.3)   # m of sill where the estimate is too uncertain for welding
BEYOND = (0.8, 0.95)   # m of sill where it asks for 3 mm more than the translation limit


def uncertain(feature, s):
    sigma = np.tile(np.r_[[1e-4] * 3, [2e-4] * 3], (feature.size, 1))
    sigma[(feature == 0) & (s > FLAGGED[0]) & (s < FLAGGED[1]), :3] = 2e-3
    return sigma


def bump(feature, s):
    d = np.zeros((feature.size, 6))
    d[(feature == 0) & (s > BEYOND[0]) & (s < BEYOND[1]), 1] = 8e-3
    return d


def weld_with(cell, on_reject: str):
    """The default cell with only the weld program, its robot using ``on_reject``."""
    weld = next(p for p in cell.applications if p.name == "weld")
    robots = tuple(dataclasses.replace(r, on_reject=on_reject) if r.name == weld.robot else r
                   for r in cell.robots)
    return dataclasses.replace(cell, robots=robots, applications=(weld,))


def regions(cell):
    points = next(p for p in cell.applications if p.name == "weld").points
    on_sill = np.array([p.feature == "sill" for p in points])
    at = np.array([p.at for p in points])
    return (on_sill & (at > FLAGGED[0]) & (at < FLAGGED[1]),
            on_sill & (at > BEYOND[0] + 0.02) & (at < BEYOND[1] - 0.02))


@pytest.fixture(scope="module")
def default_plan(default_cell):
    return plan_cell(default_cell)


@pytest.fixture(scope="module", params=["nominal", "stop", "last_good"])
def setup(request, default_cell):
    cell = weld_with(default_cell, request.param)
    if request.param == "last_good":  # bodies that repeat to 1/20 of the default: held rows within 0.7 mm
        wobj = cell.workobject
        cell = dataclasses.replace(cell, workobject=dataclasses.replace(
            wobj, placement_sigma=wobj.placement_sigma / 20, production_sigma=wobj.production_sigma / 20))
    return request.param, cell, plan_cell(cell, compile_sizes=(1, 2, 4, 8, 16))


def test_bad_points_never_carry_a_wild_correction(setup):
    on_reject, cell, plan = setup
    good = distribute(plan, FieldEstimate(cell, SMALL))
    bad = FieldEstimate(cell, SMALL, sigma=uncertain, deviation=bump)
    table = distribute(plan, bad, on_reject_last=good)["weld"]
    flagged, beyond = regions(cell)
    statuses = np.array(table.statuses)
    sigma = np.array([r.sigma for r in table.rows])
    x = table.corrections
    if on_reject == "last_good":
        check = plan.programs[0].hold_check()
        for i in np.flatnonzero(flagged | beyond):
            previous = good["weld"].rows[i]
            assert not previous.held
            if table.rows[i].held:  # the previous row with the variation between bodies added
                assert table.rows[i] == dataclasses.replace(previous, sigma=check.held_sigma(i, previous),
                                                            held=True)
                assert previous.sigma < table.rows[i].sigma <= check.tolerance
            else:  # dropped: it would break the rate with an applied neighbour
                assert table.rows[i].status not in APPLIED
    else:
        assert not x[flagged | beyond].any()
        assert set(statuses[beyond]) == {"rejected"}
        assert set(statuses[flagged]) == ({"flagged"} if on_reject == "nominal" else {"rejected"})
        if on_reject == "nominal":
            assert np.all(sigma[flagged] > cell.robot("weld1").process_tolerance)
            assert all(table.rows[i].limit == "" and table.rows[i].clipped_by == 0.0
                       for i in np.flatnonzero(flagged))
    rest = ~(flagged | beyond)
    assert set(statuses[rest]) <= {"ok", "clipped", "rejected"}
    assert any(r.held for r in table.rows) == (on_reject == "last_good")
    applied_within_limits(cell, {"weld": table})


def test_last_good_without_a_good_row_stays_rejected(default_cell):
    cell = weld_with(default_cell, "last_good")
    plan = plan_cell(cell, compile_sizes=(1, 2, 4, 8, 16))
    bad = FieldEstimate(cell, SMALL, deviation=bump)
    first = distribute(plan, bad)  # no previous run
    second = distribute(plan, bad, on_reject_last=first)["weld"]
    _, beyond = regions(cell)
    for i in np.flatnonzero(beyond):
        assert second.rows[i].status == "rejected" and not second.rows[i].held
        assert not second.rows[i].correction.any()


@pytest.mark.parametrize("seed", range(4))
def test_random_wild_estimates_stay_within_limits(default_cell, default_plan, seed):
    """Large random deviation fields: every applied row of every robot within its limits."""
    rng = np.random.default_rng(seed)
    knots = np.linspace(0.0, 1.3, 14)
    values = rng.normal(size=(3, knots.size, 6)) * np.r_[[4e-3] * 3, [0.03] * 3]

    def field(feature, s):
        return np.array([[np.interp(si, knots, values[fi, :, k]) for k in range(6)]
                         for fi, si in zip(feature, s, strict=True)])

    theta = rng.normal(size=6) * np.r_[[2e-3] * 3, [2e-3] * 3]
    tables = distribute(default_plan, FieldEstimate(default_cell, theta, deviation=field))
    applied_within_limits(default_cell, tables)
    assert any(s != "ok" for t in tables.values() for s in t.statuses)
