"""Robot configurations: analytic OPW IK, configuration flags, IK in a configuration, vendor codes."""

from dataclasses import replace

import numpy as np
import pytest
from robot_models import urdf_path

from pathcorr.cell.loader import load_cell
from pathcorr.cell.model import build_robot
from pathcorr.errors import KinematicsError
from pathcorr.kinematics.configuration import (
    Configuration,
    abb_confdata,
    configuration_of,
    ik_in_configuration,
    kuka_turn,
    turns_of,
)
from pathcorr.kinematics.opw import OpwParameters
from pathcorr.kinematics.opw_ik import opw_ik
from pathcorr.kinematics.robot import Robot

IRB2400_URDF = urdf_path("abb_irb2400")
"""The project's own IRB 2400 URDF (tests/data, from published OPW figures)."""


def _kr16() -> Robot:
    return build_robot(load_cell().measurement_robot)


def _lateral() -> Robot:
    """An OPW arm with every offset non-zero (b too) and mixed joint signs."""
    deg = np.radians
    return Robot.from_opw(OpwParameters(
        a1=0.15, a2=-0.11, b=0.07, c1=0.55, c2=0.7, c3=0.8, c4=0.1,
        offsets=deg([5.0, -90.0, 10.0, 0.0, 3.0, 0.0]), signs=[1, -1, 1, -1, 1, 1],
        lower=deg([-185.0, -150.0, -150.0, -350.0, -125.0, -350.0]),
        upper=deg([185.0, 150.0, 150.0, 350.0, 125.0, 350.0])), "lateral")


@pytest.mark.parametrize("make", [_kr16, _lateral])
def test_every_opw_solution_reaches_the_pose_and_has_its_own_configuration(make):
    robot = make()
    rng = np.random.default_rng(3)
    n_all = 0
    for q in robot.random_q(rng, 150):
        T = robot.fk(q)
        solutions = [s for s in opw_ik(robot.opw, T) if not np.any(np.isnan(s))]
        for s in solutions:
            assert np.abs(robot.fk(s) - T).max() < 1e-9
        flags = [configuration_of(robot, s).flags for s in solutions]
        assert len(set(flags)) == len(flags)
        # the solution the pose came from is among them (up to whole turns)
        wrapped = np.angle(np.exp(1j * (np.array(solutions) - q)))
        assert np.abs(wrapped).max(axis=1).min() < 1e-8
        n_all += len(solutions) == 8
    assert n_all > 30  # many poses have all eight solutions within reach


def test_ik_in_a_configuration_agrees_with_damped_least_squares_from_that_branch():
    robot = _kr16()
    rng = np.random.default_rng(5)
    for q in robot.random_q(rng, 60):
        T = robot.fk(q)
        seed = np.clip(q + rng.normal(0.0, 0.05, 6), robot.lower, robot.upper)
        dls = robot.ik(T, seed)
        c = configuration_of(robot, dls)
        analytic = ik_in_configuration(robot, T, c, seed)
        assert np.abs(analytic - dls).max() < 1e-8
        assert configuration_of(robot, analytic) == c


def test_requested_turns_are_obeyed_and_missing_solutions_name_the_point():
    robot = _kr16()
    q = np.radians([20.0, -80.0, 90.0, 170.0, 40.0, 100.0])
    T = robot.fk(q)
    c = configuration_of(robot, q)
    assert c.turns == (0, 0, 0, 0, 0, 0)
    other = replace(c, turns=(0, 0, 0, -1, 0, -1))  # joints 4 and 6 one turn down: -190, -260 deg
    q_other = ik_in_configuration(robot, T, other, q)
    assert turns_of(robot, q_other) == other.turns
    assert np.abs(robot.fk(q_other) - T).max() < 1e-9
    assert q_other[[3, 5]] == pytest.approx(q[[3, 5]] - 2 * np.pi)
    impossible = replace(c, turns=(0, 0, 0, 2, 0, 0))  # beyond +-350 deg
    with pytest.raises(KinematicsError, match="point 'P7'.*front/up/noflip"):
        ik_in_configuration(robot, T, impossible, q, "point 'P7'")


def test_free_turns_follow_the_seed():
    robot = _kr16()
    q = np.radians([0.0, -80.0, 90.0, 175.0, 40.0, 0.0])
    T = robot.fk(q)
    seed = q + np.radians([0.0, 0.0, 0.0, 10.0, 0.0, 0.0])  # seed of joint 4 at 185 deg (turn 1)
    q2 = ik_in_configuration(robot, T, configuration_of(robot, q).branch(), seed)
    assert np.abs(q2 - q).max() < 1e-9  # 175 deg is nearer the seed than -185 deg
    seed[3] = np.radians(-150.0)
    q3 = ik_in_configuration(robot, T, configuration_of(robot, q).branch(), seed)
    assert q3[3] == pytest.approx(q[3] - 2 * np.pi)


def test_vendor_codes_round_trip_and_match_the_usual_home_poses():
    for flags in np.ndindex(2, 2, 2):
        c = Configuration(*(1 - 2 * np.array(flags)))
        assert Configuration.from_kuka_status(c.kuka_status()) == c
        assert Configuration.from_abb(0, 0, 0, c.abb_cfx()).flags == c.flags
    kr16 = _kr16()
    home = load_cell().measurement_robot.home  # A5 = 80 deg: the usual KUKA Status 2
    assert configuration_of(kr16, home).kuka_status() == 2
    assert kuka_turn(home) == 0b000010  # A2 = -90 deg
    q = np.radians([-100.0, 10.0, 20.0, 200.0, -30.0, -300.0])
    cf1, cf4, cf6, cfx = abb_confdata(q, configuration_of(kr16, q))
    assert (cf1, cf4, cf6) == (-2, 2, -4)
    assert Configuration.from_abb(cf1, cf4, cf6, cfx).turns == (0, 0, 0, 1, 0, -1)
    assert turns_of(kr16, q) == (0, 0, 0, 1, 0, -1)
    with pytest.raises(KinematicsError, match="valid choices"):
        Configuration("front", "sideways", "noflip")


def test_urdf_robot_ik_in_configuration_checks_the_branch_it_reached():
    robot = Robot.from_urdf(IRB2400_URDF)
    q = np.radians([10.0, 20.0, 10.0, 30.0, 45.0, 20.0])
    T = robot.fk(q)
    c = configuration_of(robot, q)
    got = ik_in_configuration(robot, T, c, q + 0.05)
    assert np.abs(robot.fk(got) - T).max() < 1e-9
    flipped = Configuration(c.shoulder, c.elbow, -c.wrist)
    with pytest.raises(KinematicsError, match="point 'S03'.*not the requested"):
        ik_in_configuration(robot, T, flipped, q + 0.05, "point 'S03'")
