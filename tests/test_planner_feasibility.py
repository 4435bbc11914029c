"""Kinematic feasibility: linearised check against IK, the NLP against pinocchio FK/IK."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_planner_distribute import SMALL, FieldEstimate, applied_within_limits

from pathcorr.cell.model import build_robot
from pathcorr.errors import PlanningError
from pathcorr.geometry import apply_correction, correction_between, inverse, rotate_correction
from planner.distribute import distribute, plan_cell
from planner.limits import limit_metric


@pytest.fixture(scope="module")
def plan(default_cell):
    return plan_cell(default_cell, compile_sizes=())


def test_nominal_solutions_reach_the_path(default_cell, plan):
    for pp in plan.programs:
        f = pp.feasibility
        T = np.array([f.robot.fk(q) @ f.T_flange_tcp for q in f.q])
        np.testing.assert_allclose(T, f.T_base_tcp, atol=1e-9)
        assert np.all((f.q >= f.robot.lower) & (f.q <= f.robot.upper))


def test_linearised_joint_change_matches_ik(plan):
    """dq = J^-1 dx against the IK of the corrected pose, for 1 mm / 1 mrad corrections."""
    rng = np.random.default_rng(4)
    for pp in plan.programs:
        f = pp.feasibility
        dx = rng.normal(size=(f.n, 6)) * np.r_[[1e-3] * 3, [1e-3] * 3]
        dq = np.einsum("nij,nj->ni", f.J_inv, rotate_correction(f.R_frame_base.T, dx))
        for i in range(0, f.n, 5):
            T = apply_correction(f.T_base_tcp[i], rotate_correction(f.R_frame_base.T, dx[i]))
            q = f.robot.ik(T @ inverse(f.T_flange_tcp), f.q[i])
            np.testing.assert_allclose(dq[i], q - f.q[i], atol=0.02 * np.abs(q - f.q[i]).max())


def test_nlp_reaches_a_reachable_correction_exactly(plan):
    pp = plan.programs[1]
    f = pp.feasibility
    cov = np.broadcast_to(np.diag(np.r_[[1e-8] * 3, [1e-7] * 3]), (1, 6, 6))
    W = limit_metric(cov, pp.robot.limits)[0]
    for i in (0, f.n // 2, f.n - 1):
        wanted = np.r_[2e-3, -1e-3, 1.5e-3, 0.01, -0.005, 0.008]
        result = f.solve(i, wanted, W, None, None)
        assert result.feasible and result.reached and result.limit == ""
        np.testing.assert_array_equal(result.correction, wanted)
        T = f.robot.fk(result.q) @ f.T_flange_tcp  # pinocchio, not the CasADi chain
        achieved = rotate_correction(f.R_frame_base, correction_between(f.T_base_tcp[i], T))
        np.testing.assert_allclose(achieved, wanted, atol=1e-8)


def narrowed(cell, program: str, joint: int, margin: float):
    """The cell with the upper limit of ``joint`` of the program's robot just above its path."""
    prog = next(p for p in cell.applications if p.name == program)
    robot = cell.robot(prog.robot)
    q = plan_cell(dataclasses.replace(cell, applications=(prog,)), compile_sizes=()).programs[0].feasibility.q
    upper = np.array(robot.kinematics.upper, copy=True)
    upper[joint] = q[:, joint].max() + margin
    kinematics = dataclasses.replace(robot.kinematics, upper=upper)
    robots = tuple(dataclasses.replace(r, kinematics=kinematics) if r.name == robot.name else r
                   for r in cell.robots)
    return dataclasses.replace(cell, robots=robots, applications=(prog,)), int(q[:, joint].argmax())


def test_a_correction_beyond_a_joint_limit_is_returned_feasible_and_marked(default_cell):
    """Axis 2 of weld1 limited to 0.01 deg above the path: the correction needs 0.019 deg."""
    cell, k = narrowed(default_cell, "weld", joint=1, margin=np.radians(0.01))

    def shift_y(feature, s):
        d = np.zeros((feature.size, 6))
        d[:, 1] = 1e-3
        return d

    plan = plan_cell(cell, compile_sizes=())
    table = distribute(plan, FieldEstimate(cell, SMALL, deviation=shift_y))["weld"]
    row = table.rows[k]
    assert row.status == "clipped" and row.limit == "joint_limit"
    assert 1e-5 < row.clipped_by < 1e-3
    f = plan.programs[0].feasibility
    robot = build_robot(cell.robot("weld1"))  # an independent IK of the corrected pose
    T = apply_correction(f.T_base_tcp[k], rotate_correction(f.R_frame_base.T, row.correction))
    q = robot.ik(T @ inverse(f.T_flange_tcp), f.q[k])
    assert np.all(q <= robot.upper + 1e-9) and np.all(q >= robot.lower - 1e-9)
    assert q[1] > robot.upper[1] - 1e-6  # it uses the joint up to its limit
    others = [r for i, r in enumerate(table.rows) if r.limit == "joint_limit" and i != k]
    assert len(others) <= 3  # only the points next to the one at the limit
    applied_within_limits(cell, {"weld": table})


def test_an_unreachable_nominal_path_is_a_planning_error(default_cell):
    cell, _ = narrowed(default_cell, "weld", joint=1, margin=-np.radians(1.0))
    with pytest.raises(PlanningError, match="not reachable"):
        plan_cell(cell, compile_sizes=())
