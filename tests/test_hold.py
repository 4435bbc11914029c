"""Held rows are honest (issue 15, item 4): the ``last_good`` rule of :mod:`planner.hold`.

Truths: the simulator's draws of work objects (placement and production deviations) for the
between-body covariance; the simulator's needed corrections for the errors of held rows
over a Monte-Carlo of work objects; hand-built rows for the tolerance and rate checks.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pathcorr.errors import PlanningError
from pathcorr.simulation.montecarlo import monte_carlo
from pathcorr.simulation.truth import draw_robots, draw_truth
from planner.distribute import distribute_program, plan_cell, point_estimates
from planner.hold import HoldCheck, between_bodies, hold_rows
from planner.safety import apply_on_reject
from planner.table import APPLIED, CorrectionRow, CorrectionTable


def quiet_bodies(cell, rate: float | None = None):
    """The default cell with 5x smaller work-object variation (held rows can be within the
    inspect robot's 2 mm tolerance) and optionally another rate limit (m/m) for inspect1."""
    wobj = replace(cell.workobject, placement_sigma=cell.workobject.placement_sigma / 5,
                   production_sigma=cell.workobject.production_sigma / 5)
    robots = tuple(replace(r, limits=replace(r.limits, rate=rate)) if r.name == "inspect1" and rate else r
                   for r in cell.robots)
    return replace(cell, workobject=wobj, robots=robots)


def test_between_body_covariance_is_the_simulators(default_cell):
    cell = default_cell
    rng = np.random.default_rng(4)
    robots = draw_robots(cell, rng)
    program = next(p for p in cell.applications if p.name == "weld")
    need = np.array([draw_truth(cell, rng, robots=robots).needed_corrections(program.points)[:, :3]
                     for _ in range(600)])
    B = between_bodies(cell.workobject, program.points, np.eye(3))
    empirical = np.einsum("kni,knj->nij", need, need) / len(need)  # zero mean by the tolerances
    ratio = np.trace(empirical, axis1=1, axis2=2) / np.trace(B, axis1=1, axis2=2)
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio
    top = np.linalg.eigvalsh(empirical)[:, -1] / np.linalg.eigvalsh(B)[:, -1]
    assert np.all((top > 0.8) & (top < 1.2)), top


def _row(i: int, status: str, x: float, sigma: float, held: bool = False) -> CorrectionRow:
    return CorrectionRow(f"P{i}", i, status, np.array([x, 0, 0, 0, 0, 0.0]), sigma, held=held)


def _table(rows) -> CorrectionTable:
    return CorrectionTable("r", "prog", "wobj", "generic", tuple(rows), 0.0)


def test_a_held_row_carries_the_between_body_variation_and_keeps_tolerance_and_rate():
    between = np.broadcast_to(np.diag([0.3e-3, 0.2e-3, 0.1e-3]) ** 2, (4, 3, 3))
    check = HoldCheck(between, np.full(3, 0.5e-3), tolerance=1.0e-3)
    last = _table([_row(0, "ok", 0.0, 0.3e-3), _row(1, "ok", 0.4e-3, 0.3e-3), _row(2, "ok", 0.2e-3, 0.3e-3),
                   _row(3, "ok", 0.0, 0.95e-3)])
    rows = [_row(0, "ok", 0.0, 0.3e-3), _row(1, "rejected", 0.0, 0.0), _row(2, "flagged", 0.0, 2e-3),
            _row(3, "rejected", 0.0, 0.0)]
    got = hold_rows(rows, last, check)
    assert got[1].held and got[1].correction[0] == 0.4e-3
    assert got[1].sigma == pytest.approx(np.sqrt(0.3e-3**2 + 2 * 0.3e-3**2), rel=1e-12)
    assert got[2].held and got[2].sigma == pytest.approx(np.sqrt(0.3e-3**2 + 2 * 0.3e-3**2), rel=1e-12)
    assert got[3] == rows[3]  # sqrt(0.95^2 + 2 0.3^2) mm = 1.04 mm: beyond the 1 mm tolerance
    # held again: the error is still c_new - c_origin + e_origin, the sigma stays
    again = hold_rows([rows[0], _row(1, "rejected", 0.0, 0.0), *rows[2:]], _table(got), check)
    assert again[1].held and again[1].sigma == got[1].sigma
    # a held row 0.6 mm from a fresh neighbour at 0: beyond the 0.5 mm rate bound, not held
    steep = _table([_row(0, "ok", 0.0, 0.3e-3), _row(1, "ok", 0.6e-3, 0.3e-3), *last.rows[2:]])
    got = hold_rows(rows, steep, check)
    assert got[1] == rows[1] and got[2].held  # row 2 (0.2 mm) keeps the rate against row 1's zeros
    x = np.array([r.correction[0] for r in got])
    applied = np.array([r.status in APPLIED for r in got])
    assert np.all(np.abs(np.diff(x))[applied[:-1] & applied[1:]] <= 0.5e-3)


def test_last_good_needs_the_check():
    with pytest.raises(PlanningError, match="last_good"):
        apply_on_reject([_row(0, "rejected", 0.0, 0.0)], "last_good", None)


def held_monte_carlo(cell, runs: int = 24, seed: int = 3, forced: float = 0.3,
                     tolerance: float | None = None) -> dict:
    """``runs`` work objects; inspect rows rejected at random (``forced``: a stand-in for
    failures that do not depend on this body's correction) hold the previous body's row by
    the rule (``tolerance`` replaces the robot's, m). Returns the held rows' observed and
    predicted 3-D RMS error against the simulator's truth, their sigmas, counts, and the
    largest applied neighbour step over the rate bound."""
    rng = np.random.default_rng([seed, 7])
    mc = monte_carlo(cell, runs, seed=seed, with_bound=False,
                     keep=lambda result, truth: (result.estimate, truth.applications["inspect"]))
    plan = next(p for p in plan_cell(cell).programs if p.program.name == "inspect")
    check = plan.hold_check() if tolerance is None else replace(plan.hold_check(), tolerance=tolerance)
    n = len(plan.names)
    last, origin = None, np.zeros((n, 3, 3))
    err2, pred, sigma, old, steps, dropped = [], [], [], [], [], 0
    for est, need in mc.results:
        measured = np.asarray(est.problem.valid) & ~np.asarray(est.outlier)
        fresh = distribute_program(plan, est, measured, None)
        _, cov = point_estimates(plan, est)
        hit = rng.random(n) < forced
        rows = [replace(r, status="rejected", correction=np.zeros(6), sigma=0.0) if f else r
                for r, f in zip(fresh.rows, hit, strict=True)]
        final = apply_on_reject(rows, "last_good", last, check)
        need_t = need[:, :3] @ plan.R_frame_wobj.T
        new_origin = cov[:, :3, :3].copy()  # the error covariance of each row's correction
        for i, r in enumerate(final):
            if r.held:
                e = r.correction[:3] - need_t[i]
                err2.append(e @ e)
                pred.append(np.trace(2 * check.between[i] + origin[i]))
                sigma.append(r.sigma)
                old.append(last.rows[i].sigma)  # what the row said before this rule
                new_origin[i] = origin[i]
            elif hit[i] and last is not None and last.rows[i].status in APPLIED:
                dropped += 1
        x = np.array([r.correction[:3] for r in final])
        applied = np.array([r.status in APPLIED for r in final])
        step = np.linalg.norm(np.diff(x, axis=0), axis=1) - check.rate_bound
        steps.append(step[applied[:-1] & applied[1:]])
        last, origin = CorrectionTable(fresh.robot, fresh.program, fresh.frame, fresh.vendor,
                                       tuple(final), 0.0, fresh.T_frame_tcp), new_origin
    return {"held": len(err2), "dropped": dropped, "observed": float(np.sqrt(np.mean(err2))),
            "predicted": float(np.sqrt(np.mean(pred))), "max_sigma": float(np.max(sigma, initial=0.0)),
            "sigma": float(np.sqrt(np.mean(np.square(sigma)))),
            "old_sigma": float(np.sqrt(np.mean(np.square(old)))),
            "tolerance": check.tolerance, "over_rate": float(np.max(np.concatenate(steps)))}


def _print(name: str, r: dict) -> None:
    print(f"{name}: held rows {r['held']}, dropped (tolerance or rate) {r['dropped']}, observed RMS "
          f"{r['observed'] * 1e3:.3f} mm, predicted {r['predicted'] * 1e3:.3f} mm, row sigma RMS "
          f"{r['sigma'] * 1e3:.3f} mm (before: {r['old_sigma'] * 1e3:.3f} mm), observed/predicted "
          f"{r['observed'] / r['predicted']:.3f}, largest applied step minus rate bound "
          f"{r['over_rate'] * 1e3:+.4f} mm")


@pytest.mark.slow
def test_held_rows_over_a_monte_carlo_of_work_objects_are_honest(default_cell):
    r = held_monte_carlo(quiet_bodies(default_cell))
    _print("inspect, rate 80 mm/m", r)
    assert r["held"] >= 40 and r["max_sigma"] <= r["tolerance"]
    assert 0.8 <= r["observed"] / r["predicted"] <= 1.25
    assert r["over_rate"] <= 1e-9


@pytest.mark.slow
def test_held_rows_keep_a_binding_rate_limit(default_cell):
    r = held_monte_carlo(quiet_bodies(default_cell, rate=0.005), runs=12)
    _print("inspect, rate 5 mm/m", r)
    assert r["dropped"] >= 5 and r["held"] >= 5
    assert r["over_rate"] <= 1e-9


if __name__ == "__main__":  # the numbers of docs/estimation.md's held rows, ~2 min
    from pathcorr.cell.loader import load_cell

    default = load_cell()
    _print("default cell, inspect", held_monte_carlo(default))
    _print("default cell, inspect, no tolerance", held_monte_carlo(default, tolerance=1.0))
    _print("variation / 5, inspect", held_monte_carlo(quiet_bodies(default)))
    _print("variation / 5, inspect, rate 5 mm/m", held_monte_carlo(quiet_bodies(default, rate=0.005)))
