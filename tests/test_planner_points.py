"""Correction-point planning (planner/points/): criterion, selection, cell files.

The criterion is checked against independent computations (the dense Bayesian bound with
the per-point noise of pathcorr.correction.point_noise, the analytic prior), the selection against even
spacing and in a Monte-Carlo run of the simulator, the written cell files by loading them.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from estimation import EstimationProblem, bound
from pathcorr.cell.loader import default_cell_path, load_cell, parse_cell
from pathcorr.cli import main
from pathcorr.correction.pipeline import PRIOR_FLOOR
from pathcorr.correction.point_noise import correction_covariances
from pathcorr.errors import PlanningError
from pathcorr.geometry import skew
from pathcorr.simulation.montecarlo import monte_carlo
from planner.points import (
    BEST_EFFORT,
    best_effort,
    dumps_toml,
    evaluate,
    even_positions,
    feature_models,
    layout_cell,
    make_design,
    met_as_asked,
    plan_even,
    plan_points,
    plan_report,
    planned_cell_data,
    planned_cell_text,
    requirements_at,
    robot_floor,
    shortfalls,
)
from studies.common import at_tcp, judged_error, stack_needed

TARGET = 1.0e-3


@pytest.fixture(scope="module")
def models(default_cell):
    return feature_models(default_cell)


@pytest.fixture(scope="module")
def design(default_cell, models):
    return make_design(default_cell, target=TARGET, models=models)


@pytest.fixture(scope="module")
def planned(design):
    return plan_points(design)


def _judged_trace(req, cov_wobj: np.ndarray) -> np.ndarray:
    judged = np.swapaxes(req.axes, 1, 2) @ cov_wobj[:, :3, :3] @ req.axes
    return np.trace(judged, axis1=1, axis2=2)


def test_prediction_equals_the_dense_bound(design, models) -> None:
    """Posterior at correction points and between them = the dense linear-Gaussian bound
    with the noise of pathcorr.correction.point_noise.correction_covariances (no GTSAM, no OU bridge)."""
    positions = even_positions(design, 9.0)
    cell = layout_cell(design, positions)
    points = cell.measurement.points
    noise = correction_covariances(cell, tuple(models[p.feature][0] for p in points),
                                   np.stack([models[p.feature][1] for p in points]))
    queries = [(p.feature, p.at) for p in points]
    queries += [("sill", 0.2617), ("roof", 0.013), ("pillar", 0.11), ("roof", 1.1)]
    req = requirements_at(cell, [q[0] for q in queries], np.array([q[1] for q in queries]))
    n, extra = len(points), len(queries) - len(points)
    wobj = cell.workobject
    frames = [wobj.feature(f).frame_at(a) for f, a in queries[n:]]
    mask = np.zeros((n + extra, 6), dtype=bool)
    for i, p in enumerate(points):
        mask[i, [("x", "y", "z", "rx", "ry", "rz").index(d) for d in p.dofs]] = True
    problem = EstimationProblem(
        p_wobj=np.concatenate([[p.T_wobj_feature[:3, 3] for p in points], [T[:3, 3] for T in frames]]),
        feature=req.feature, arclength=req.arclength, dof_mask=mask, dx=np.zeros((n + extra, 6)),
        valid=np.arange(n + extra) < n,
        cov=np.concatenate([noise, np.broadcast_to(np.eye(6), (extra, 6, 6))]),
        R_wobj_train=np.concatenate([[p.R_wobj_train for p in points], [T[:3, :3] for T in frames]]),
        placement_sigma=np.maximum(wobj.placement_sigma, PRIOR_FLOOR),
        deviation_sigma=np.maximum(wobj.production_sigma, PRIOR_FLOOR),
        correlation_length=wobj.correlation_length)
    expected = _judged_trace(req, bound(problem))
    got = evaluate(design, positions, at=req).correction_rms ** 2
    np.testing.assert_allclose(got, expected, rtol=1e-6)


def test_no_points_give_the_prior(design) -> None:
    """Without correction points the error is the placement and deviation prior (analytic)."""
    cell = design.cell
    req = requirements_at(cell, ["sill", "roof", "pillar"], np.array([0.1, 0.5, 0.2]))
    got = evaluate(design, tuple(np.zeros(0) for _ in design.templates), at=req).correction_rms ** 2
    wobj = cell.workobject
    C = np.zeros((3, 6, 6))
    C[:, :3, :3] = C[:, 3:, 3:] = np.eye(3)
    C[:, :3, 3:] = -np.stack([skew(p) for p in req.p_feature])
    prior = C @ np.diag(wobj.placement_sigma**2) @ np.swapaxes(C, 1, 2) + np.diag(wobj.production_sigma**2)
    np.testing.assert_allclose(got, _judged_trace(req, prior), rtol=1e-9)


@pytest.fixture(scope="module")
def untimed(default_cell, models):
    """The default cell without trigger latency and jitter: the noise no longer depends on
    the motion direction, so a point added can only add information."""
    sensor = replace(default_cell.sensor, trigger_latency=0.0, trigger_jitter=0.0)
    return make_design(replace(default_cell, sensor=sensor), target=TARGET, models=models)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_another_point_never_increases_an_error(untimed, data) -> None:
    positions = []
    for t in untimed.templates:
        k = data.draw(st.integers(0, 4))
        positions.append(np.array(data.draw(st.lists(st.sampled_from(list(t.candidates)), min_size=k,
                                                     max_size=k, unique=True))))
    f = data.draw(st.integers(0, len(untimed.templates) - 1))
    free = [c for c in untimed.templates[f].candidates if c not in positions[f]]
    more = [p if i != f else np.append(p, data.draw(st.sampled_from(free))) for i, p in enumerate(positions)]
    before = evaluate(untimed, tuple(positions)).correction_rms
    after = evaluate(untimed, tuple(more)).correction_rms
    assert np.all(after <= before * (1 + 1e-9) + 1e-12)


def test_plan_meets_the_target_with_fewer_points_than_even_spacing(design, planned) -> None:
    even = plan_even(design, planned.attained)
    assert planned.attained.all() and planned.complete and even.complete
    assert np.all(planned.evaluation.error <= TARGET * (1 + 1e-9))
    assert planned.count < even.count
    assert planned.flyby_time <= even.flyby_time
    for t, pos in zip(design.templates, planned.positions, strict=True):
        assert np.all(np.isin(pos, t.candidates)) and np.all((pos >= t.lo) & (pos <= t.hi))
    assert [p.name for p in planned.cell.measurement.points][:2] == ["S01", "S02"]


def test_unreachable_tolerances_are_reported(default_cell, models) -> None:
    """At 95 % the weld robot's 0.5 mm absolute accuracy alone exceeds its 0.7 mm tolerance."""
    d = make_design(default_cell, models=models)
    weld = np.array(d.requirements.program) == "weld"
    floor = math.sqrt(-2 * math.log(0.05)) * 0.5e-3 / math.sqrt(3)  # chi-square, 2 DOFs, 95 %
    assert floor > 0.7e-3
    np.testing.assert_array_equal(d.reachable, ~weld)
    plan = plan_points(d)
    np.testing.assert_array_equal(plan.attained, ~weld)
    assert plan.complete and plan.count < len(default_cell.measurement.points)
    report = plan_report(plan)
    assert "66 application points cannot meet their tolerance" in report
    planned_row = re.search(r"^\s*planned\s.*$", report, re.MULTILINE).group(0)
    assert planned_row.rstrip().endswith(f"no (66 of {len(weld)} outside)")  # never "all met: yes"
    assert "not met: program 'weld', 66 of 66 points" in report and "accuracy alone" in report


@pytest.mark.slow
def test_programs_that_cannot_be_met_get_a_best_effort_plan(default_cell, models) -> None:
    """At 0.5 mm the weld and clean robots' accuracy alone exceeds the tolerance (all their
    points are on the sill): they are planned for 1.1 x their robot alone, not dropped."""
    asked = make_design(default_cell, target=0.5e-3, models=models)
    program = np.array(asked.requirements.program)
    floor = math.sqrt(-2 * math.log(0.05)) * asked.requirements.robot_sigma  # chi-square, 2 DOFs, 95 %
    np.testing.assert_allclose(robot_floor(asked), floor)
    np.testing.assert_array_equal(~asked.reachable, np.isin(program, ["weld", "clean"]))
    plan = plan_points(best_effort(asked))
    sill = [t.name for t in asked.templates].index("sill")
    assert len(plan.positions[sill]) > 0
    hopeless = ~asked.reachable
    assert plan.attained[hopeless].all()
    assert np.all(plan.evaluation.error[hopeless] <= BEST_EFFORT * floor[hopeless] * (1 + 1e-9))
    met = met_as_asked(plan, asked)
    assert not met[hopeless].any()
    short = {s.program: s for s in shortfalls(plan, asked)}
    assert {"weld", "clean"} <= set(short) and "accuracy alone" in short["weld"].reason
    assert len(short["weld"].points) == int((program == "weld").sum())
    report = plan_report(plan, asked=asked)
    assert re.search(r"^\s*planned\s.*no \(\d+ of 99 outside\)\s*$", report, re.MULTILINE)


def test_cli_arguments_are_checked_in_their_units(capsys) -> None:
    for args, message in ((["--target-mm", "-1"], "--target-mm must be a tolerance > 0 mm, got -1"),
                          (["--target-mm", "nan"], "--target-mm must be a tolerance > 0 mm, got nan"),
                          (["--confidence", "1.5"], "--confidence must be a probability in (0, 1), got 1.5")):
        assert main(["plan", "points", *args]) == 1
        err = capsys.readouterr().err
        assert err.strip() == f"pathcorr: error: {message}"  # one line, no traceback


@pytest.mark.slow
def test_cli_warns_and_exits_2_when_a_tolerance_cannot_be_met(tmp_path, capsys) -> None:
    out = tmp_path / "cell.toml"
    assert main(["plan", "points", "--target-mm", "0.5", "--write", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and captured.err.startswith("pathcorr: warning: ")
    assert "programs weld, clean" in captured.err
    assert "not met: program 'weld'" in captured.out
    assert len(load_cell(out).measurement.points) > 0  # the best-effort plan is written: no work lost


def test_written_cell_loads_with_the_planned_points(planned, tmp_path) -> None:
    source = default_cell_path()
    out = tmp_path / "planned.toml"
    out.write_text(planned_cell_text(source.read_text(encoding="utf-8"), planned, source.parent, tmp_path))
    cell = load_cell(out)
    assert len(cell.measurement.points) == planned.count
    for a, b in zip(cell.measurement.points, planned.cell.measurement.points, strict=True):
        assert (a.name, a.feature, a.dofs) == (b.name, b.feature, b.dofs)
        assert a.at == pytest.approx(b.at, abs=1e-12) and a.zone == pytest.approx(b.zone)
        assert a.speed == pytest.approx(b.speed)
        np.testing.assert_allclose(a.steps, b.steps)
        np.testing.assert_allclose(a.T_wobj_tcp, b.T_wobj_tcp, atol=1e-12)
    data = tomllib.loads(source.read_text(encoding="utf-8"))
    assert tomllib.loads(dumps_toml(data)) == data


MINIMAL = Path(__file__).resolve().parents[1] / "docs" / "cells.md"


def test_links_to_old_points_are_dropped_and_urdf_paths_follow(models) -> None:
    section = MINIMAL.read_text(encoding="utf-8").split("## A minimal cell")[1]
    text = section.split("```toml")[1].split("```")[0]
    data = tomllib.loads(text)
    assert data["programs"]["trace"]["points"][0]["correction_point"] == "E05"
    cell = parse_cell(data, "minimal.toml")
    d = make_design(cell, target=2e-3, models={"edge": models["roof"]})  # a y, z training
    plan = plan_points(d)
    new = planned_cell_data(data, plan, Path("/cells"), Path("/out/deep"))
    assert "correction_point" not in new["programs"]["trace"]["points"][0]
    assert len(parse_cell(tomllib.loads(dumps_toml(new)), "x.toml").measurement.points) == plan.count
    urdf = dict(data, robots={"r": {"kinematics": {"type": "urdf", "urdf": "robots/kr16.urdf"}}})
    moved = planned_cell_data(urdf, plan, Path("/cells"), Path("/out/deep"))
    assert moved["robots"]["r"]["kinematics"]["urdf"] == "../../cells/robots/kr16.urdf"


keys = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=6)
scalars = (st.integers(-(2**63), 2**63 - 1) | st.floats(allow_nan=False, allow_infinity=False)
           | st.booleans() | st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=8))
values = st.recursive(scalars | st.lists(scalars, max_size=3),
                      lambda inner: st.dictionaries(keys, inner, max_size=3)
                      | st.lists(st.dictionaries(keys, inner, max_size=3), min_size=1, max_size=2),
                      max_leaves=12)


@settings(max_examples=60, deadline=None)
@given(st.dictionaries(keys, values, max_size=4))
def test_toml_round_trip(data) -> None:
    assert tomllib.loads(dumps_toml(data, header="a\nb")) == data


def test_bad_requests_are_planning_errors(default_cell, models) -> None:
    with pytest.raises(PlanningError, match="confidence"):
        make_design(default_cell, confidence=1.0, models=models)
    with pytest.raises(PlanningError, match="target"):
        make_design(default_cell, target=-1e-3, models=models)
    with pytest.raises(PlanningError, match="no application points"):
        make_design(replace(default_cell, applications=()), models=models)
    with pytest.raises(PlanningError, match="no training model for feature 'roof'"):
        make_design(default_cell, models={"sill": models["sill"]})


def test_cli_plans_and_writes(planned, tmp_path, capsys) -> None:
    out = tmp_path / "cell.toml"
    assert main(["plan", "points", "--target-mm", "1.0", "--write", str(out)]) == 0
    text = capsys.readouterr().out
    assert int(re.search(r"^\s*planned\s+(\d+)\s", text, re.MULTILINE).group(1)) == planned.count
    assert f"wrote {out}: {planned.count} correction points" in text
    assert len(load_cell(out).measurement.points) == planned.count


@pytest.mark.slow
def test_planned_points_meet_the_target_in_monte_carlo(design, planned) -> None:
    """>= 95 % of the application points inside 1 mm in simulated runs of the planned cell:
    simulated sensor, eq. 8 and joint estimate, plus each robot's accuracy prior."""
    req, cell = design.requirements, planned.cell
    rng = np.random.default_rng(11)

    def keep(result, truth):
        mean, _ = result.estimate.predict(req.feature, req.arclength, req.p_feature)
        robot = req.robot_sigma[:, None] * rng.standard_normal((len(mean), 3))
        error = at_tcp(req, mean)
        error[:, :3] += robot
        return judged_error(req, error, stack_needed(cell, truth))

    mc = monte_carlo(cell, 60, seed=3, with_bound=False, keep=keep)
    inside = np.concatenate(mc.results) <= TARGET
    assert inside.mean() >= 0.95
