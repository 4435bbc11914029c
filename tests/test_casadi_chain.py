"""CasADi forward-kinematics chain against pinocchio, for URDF, OPW and perturbed robots."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from test_robot import OPW_FILES, ROBOTS_DIR, URDFS, opw_params_from_yaml

from pathcorr.kinematics.robot import Robot
from planner.casadi_chain import casadi_fk


def _robots() -> list[tuple[str, str]]:
    return [("urdf", f) for f in URDFS] + [("opw", f) for f in OPW_FILES]


@pytest.fixture(scope="module", params=_robots(), ids=lambda p: p[1])
def robot(request) -> Robot:
    if not ROBOTS_DIR.is_dir():
        pytest.skip(f"shared robot models not found at {ROBOTS_DIR}")
    kind, file = request.param
    if kind == "urdf":
        return Robot.from_urdf(ROBOTS_DIR / file)
    return Robot.from_opw(opw_params_from_yaml(ROBOTS_DIR / file), name=file)


def _assert_chain_matches(robot: Robot, seed: int) -> None:
    fk = casadi_fk(robot)
    for q in robot.random_q(np.random.default_rng(seed), 30):
        np.testing.assert_allclose(np.array(fk(q)), robot.fk(q), rtol=0.0, atol=1e-12)


def test_chain_matches_pinocchio(robot):
    _assert_chain_matches(robot, seed=10)


def test_chain_matches_perturbed_robot(robot):
    """Placements with rotation errors and zero offsets are carried into the chain."""
    true = robot.perturbed(np.random.default_rng(11), 1e-3)
    _assert_chain_matches(true, seed=12)
    q = np.full(robot.nq, 0.3)
    assert np.linalg.norm(np.array(casadi_fk(true)(q)) - robot.fk(q)) > 1e-5


def test_chain_derivative_matches_jacobian(robot):
    """CasADi's algorithmic derivative of the flange position equals pinocchio's J_v."""
    fk = casadi_fk(robot)
    q_sym = ca.SX.sym("q", robot.nq)
    position = fk(q_sym)[:3, 3]
    J_v = ca.Function("J_v", [q_sym], [ca.jacobian(position, q_sym)])
    for q in robot.random_q(np.random.default_rng(13), 5):
        np.testing.assert_allclose(np.array(J_v(q)), robot.jacobian(q)[:3], atol=1e-12)


def test_function_signature(robot):
    fk = casadi_fk(robot)
    assert fk.name_in() == ["q"] and fk.name_out() == ["T_base_flange"]
    assert fk.size_in(0) == (robot.nq, 1) and fk.size_out(0) == (4, 4)
