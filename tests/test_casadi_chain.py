"""CasADi forward-kinematics chain against pinocchio, for URDF, OPW and perturbed robots.

The project's own models by default; the third-party ones too with ``pytest -m shared``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from test_robot import OPW_CASES, URDF_CASES, load_urdf_case, opw_case_params

from pathcorr.kinematics.robot import Robot
from planner.casadi_chain import casadi_fk


def _cases() -> list:
    """(kind, case) pairs; the shared cases keep their mark."""
    out = []
    for kind, cases in (("urdf", URDF_CASES), ("opw", OPW_CASES)):
        for case in cases:
            if isinstance(case, str):
                out.append(pytest.param((kind, case), id=f"{kind}-{case}"))
            else:
                out.append(pytest.param((kind, case.values[0]), marks=case.marks, id=f"{kind}-{case.id}"))
    return out


@pytest.fixture(scope="module", params=_cases())
def robot(request) -> Robot:
    kind, case = request.param
    if kind == "urdf":
        return load_urdf_case(case)
    params, name = opw_case_params(case)
    return Robot.from_opw(params, name=name)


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
