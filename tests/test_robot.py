"""Robot kinematics: the project's own URDF and OPW models (tests/robot_models.py), OPW
models against the paper's equations, IK, Jacobian, perturbed "true robots", bad input.

The same tests run on the third-party ROS-Industrial models in ``../shared/robots`` when
asked for: ``pytest -m shared`` (deselected by default; CI runs them when the directory
exists).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robot_models import NAMES, opw_parameters, urdf_path

from pathcorr.errors import KinematicsError
from pathcorr.geometry import log_so3, rot_y, rot_z
from pathcorr.kinematics.opw import OpwParameters
from pathcorr.kinematics.robot import Robot

ROBOTS_DIR = Path(__file__).resolve().parents[2] / "shared" / "robots"
"""Third-party robot models beside the checkout (not part of the project)."""
SHARED_URDFS = ("kuka_kr16_2.urdf", "kuka_kr210l150.urdf", "abb_irb2400.urdf")
SHARED_OPW_FILES = ("fanuc_m20ia_opw.yaml", "kuka_kr6r900_2_opw.yaml")


def shared_file(file: str) -> Path:
    """``../shared/robots/<file>``; skips (only ``-m shared`` tests call this) when it is absent."""
    path = ROBOTS_DIR / file
    if not path.is_file():
        pytest.skip(f"third-party robot model not found at {path}")
    return path


def _shared(values) -> list:
    return [pytest.param(v, marks=pytest.mark.shared, id=f"shared-{v}") for v in values]


URDF_CASES = [*NAMES, *_shared(SHARED_URDFS)]
"""Own robots by name, the third-party URDFs (marked shared) by file name."""
OPW_CASES = [*NAMES, *_shared(SHARED_OPW_FILES)]
"""Own OPW figures by name, the third-party OPW parameter files (marked shared) by file name."""


def load_urdf_case(case: str) -> Robot:
    """The robot of a :data:`URDF_CASES` entry."""
    return Robot.from_urdf(shared_file(case) if case.endswith(".urdf") else urdf_path(case))


def opw_case_params(case: str) -> tuple[OpwParameters, str]:
    """OPW parameters and robot name of an :data:`OPW_CASES` entry."""
    if case.endswith(".yaml"):
        return opw_params_from_yaml(shared_file(case)), case.removesuffix("_opw.yaml")
    return opw_parameters(case), case


_LENGTHS = ("a1", "a2", "b", "c1", "c2", "c3", "c4")


def _yaml_list(text: str, key: str) -> np.ndarray:
    items = re.search(rf"{key}:\s*\[([^\]]*)\]", text).group(1).split(",")
    values = []
    for item in items:
        deg = re.fullmatch(r"\s*deg\(\s*([-+.\deE]+)\s*\)\s*", item)
        values.append(np.radians(float(deg.group(1))) if deg else float(item))
    return np.array(values)


def opw_params_from_yaml(path: Path) -> OpwParameters:
    """OPW parameters of a ROS-Industrial ``opw_parameters_*.yaml`` file, limits +-pi."""
    text = path.read_text()
    lengths = {k: float(re.search(rf"^\s*{k}:\s*([-+.\deE]+)", text, re.M).group(1))
               for k in _LENGTHS}
    return OpwParameters(
        **lengths,
        offsets=_yaml_list(text, "opw_kinematics_joint_offsets"),
        signs=_yaml_list(text, "opw_kinematics_joint_sign_corrections"),
        lower=np.full(6, -np.pi), upper=np.full(6, np.pi),
    )


def opw_reference_fk(p: OpwParameters, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wrist centre (3,) and flange pose (4, 4) from Brandstötter et al. (2014), eq. for
    the forward kinematics, with ``theta = signs * q - offsets`` as in opw_kinematics."""
    t = p.signs * q - p.offsets
    phi = t[1] + t[2]
    cx1 = p.c2 * np.sin(t[1]) + p.c3 * np.sin(phi) + p.a2 * np.cos(phi) + p.a1
    cz1 = p.c2 * np.cos(t[1]) + p.c3 * np.cos(phi) - p.a2 * np.sin(phi)
    c = np.array([cx1 * np.cos(t[0]) - p.b * np.sin(t[0]),
                  cx1 * np.sin(t[0]) + p.b * np.cos(t[0]),
                  cz1 + p.c1])
    R = rot_z(t[0]) @ rot_y(phi) @ rot_z(t[3]) @ rot_y(t[4]) @ rot_z(t[5])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = c + p.c4 * R[:, 2]
    return c, T


@pytest.fixture(scope="module", params=URDF_CASES)
def urdf_robot(request) -> Robot:
    return load_urdf_case(request.param)


@pytest.fixture(scope="module", params=OPW_CASES)
def opw_case(request) -> tuple[OpwParameters, Robot]:
    params, name = opw_case_params(request.param)
    return params, Robot.from_opw(params, name=name)


def _pose_residual(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    return (float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])),
            float(np.linalg.norm(log_so3(T_a[:3, :3] @ T_b[:3, :3].T))))


# ------------------------------------------------------------------ models load
def test_kr16_tool0_at_zero():
    robot = Robot.from_urdf(urdf_path("kuka_kr16_2"))
    np.testing.assert_allclose(robot.fk(np.zeros(6))[:3, 3], [1.768, 0.0, 0.640], atol=1e-12)
    assert robot.name == "kuka_kr16_2"
    assert robot.tip_frame == "tool0"


@pytest.mark.shared
@pytest.mark.parametrize(("own", "file"), [("kuka_kr16_2", "kuka_kr16_2.urdf"),
                                           ("abb_irb2400", "abb_irb2400.urdf")])
def test_own_models_equal_the_ros_industrial_urdfs(own, file):
    """The project's models from published figures against the makers' ROS-Industrial URDFs."""
    ours, theirs = Robot.from_urdf(urdf_path(own)), Robot.from_urdf(shared_file(file))
    # the limits agree to the 1 mrad the IRB 2400 file rounds them to (3.49 for 200 deg)
    np.testing.assert_allclose(ours.lower, theirs.lower, rtol=0.0, atol=1e-3)
    np.testing.assert_allclose(ours.upper, theirs.upper, rtol=0.0, atol=1e-3)
    Q = ours.random_q(np.random.default_rng(9), 300)
    np.testing.assert_allclose(ours.fk_batch(Q), theirs.fk_batch(Q), rtol=0.0, atol=1e-9)


def test_urdfs_load(urdf_robot):
    assert urdf_robot.nq == 6
    assert urdf_robot.lower.shape == urdf_robot.upper.shape == (6,)
    assert np.all(urdf_robot.lower < urdf_robot.upper)
    T = urdf_robot.fk_batch(np.zeros((3, 6)))
    assert T.shape == (3, 4, 4)
    np.testing.assert_allclose(T[0][:3, :3] @ T[0][:3, :3].T, np.eye(3), atol=1e-12)


# ------------------------------------------------------------------ OPW
def test_opw_matches_paper_equations(opw_case):
    params, robot = opw_case
    rng = np.random.default_rng(1)
    for q in robot.random_q(rng, 50):
        _, T_ref = opw_reference_fk(params, q)
        np.testing.assert_allclose(robot.fk(q), T_ref, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-np.pi, np.pi), min_size=6, max_size=6))
def test_opw_wrist_centre_property(q):
    """The wrist centre, c4 behind the flange along its z axis, is the paper's C."""
    params = opw_parameters("kuka_kr6_r700_sixx")
    robot = Robot.from_opw(params)
    q = np.array(q)
    c_ref, _ = opw_reference_fk(params, q)
    T = robot.fk(q)
    np.testing.assert_allclose(T[:3, 3] - params.c4 * T[:3, 2], c_ref, atol=1e-12)


def test_opw_parameters_validated():
    good = dict(a1=0.1, a2=-0.1, b=0.0, c1=0.6, c2=0.7, c3=0.75, c4=0.08,
                offsets=np.zeros(6), signs=np.ones(6), lower=-np.ones(6), upper=np.ones(6))
    assert OpwParameters(**good).signs.flags.writeable is False
    with pytest.raises(KinematicsError, match="signs"):
        OpwParameters(**{**good, "signs": [1, 1, 0, 1, 1, 1]})
    with pytest.raises(KinematicsError, match="offsets"):
        OpwParameters(**{**good, "offsets": np.zeros(5)})
    with pytest.raises(KinematicsError, match="lower < upper"):
        OpwParameters(**{**good, "lower": np.ones(6)})


# ------------------------------------------------------------------ IK
def _ik_round_trip(robot: Robot, seed: int, n: int = 25) -> None:
    rng = np.random.default_rng(seed)
    inner = 0.9 * robot.lower + 0.1 * robot.upper, 0.1 * robot.lower + 0.9 * robot.upper
    for _ in range(n):
        q_true = rng.uniform(*inner)
        T = robot.fk(q_true)
        q = robot.ik(T, q_true + rng.normal(0.0, 0.05, robot.nq))
        dp, dr = _pose_residual(robot.fk(q), T)
        assert dp < 1e-9 and dr < 1e-9
        assert np.all(q >= robot.lower) and np.all(q <= robot.upper)


def test_ik_round_trip_opw(opw_case):
    _ik_round_trip(opw_case[1], seed=2)


def test_ik_round_trip_urdf(urdf_robot):
    _ik_round_trip(urdf_robot, seed=3)


def test_ik_unreachable_reports_residual(urdf_robot):
    T = urdf_robot.fk(np.zeros(6))
    T[:3, 3] *= 10.0
    with pytest.raises(KinematicsError, match=r"residual .* m"):
        urdf_robot.ik(T, np.zeros(6), max_iter=30)


def test_ik_respects_joint_limits():
    """A pose reachable only with joint 1 beyond its limit is refused, not reached."""
    params = OpwParameters(a1=0.1, a2=-0.135, b=0.0, c1=0.615, c2=0.705, c3=0.755, c4=0.085,
                           offsets=np.array([0, 0, -np.pi / 2, 0, 0, 0]), signs=np.ones(6),
                           lower=np.full(6, -0.5), upper=np.full(6, 0.5))
    robot = Robot.from_opw(params)
    q_outside = np.array([0.8, 0.1, 0.1, 0.1, 0.3, 0.1])
    T = Robot.from_opw(OpwParameters(**{**params.__dict__, "lower": np.full(6, -3.0),
                                        "upper": np.full(6, 3.0)})).fk(q_outside)
    with pytest.raises(KinematicsError, match="did not converge"):
        robot.ik(T, np.array([0.45, 0.1, 0.1, 0.1, 0.3, 0.1]))


# ------------------------------------------------------------------ Jacobian
def test_jacobian_matches_finite_differences(urdf_robot):
    rng = np.random.default_rng(4)
    h = 1e-6
    for q in urdf_robot.random_q(rng, 5):
        J = urdf_robot.jacobian(q)
        J_fd = np.empty((6, urdf_robot.nq))
        for k in range(urdf_robot.nq):
            dq = np.zeros(urdf_robot.nq)
            dq[k] = h
            T_plus, T_minus = urdf_robot.fk(q + dq), urdf_robot.fk(q - dq)
            J_fd[:3, k] = (T_plus[:3, 3] - T_minus[:3, 3]) / (2 * h)
            J_fd[3:, k] = log_so3(T_plus[:3, :3] @ T_minus[:3, :3].T) / (2 * h)
        np.testing.assert_allclose(J, J_fd, atol=1e-7)
        s = np.linalg.svd(J_fd, compute_uv=False)
        assert urdf_robot.manipulability(q) == pytest.approx(np.prod(s), rel=1e-6)


def test_manipulability_vanishes_at_wrist_singularity(opw_case):
    params, robot = opw_case
    q = np.array([0.3, 0.2, -0.4, 0.7, 0.0, -0.2])
    q[4] = params.offsets[4] * params.signs[4]  # theta_5 = 0: axes 4 and 6 aligned
    assert robot.manipulability(q) < 1e-12
    q[4] += 0.5
    assert robot.manipulability(q) > 1e-3


# ------------------------------------------------------------------ perturbed
@pytest.mark.parametrize("accuracy", [1e-3, 2e-4])
@pytest.mark.parametrize("tcp_offset", [None, 0.3])
def test_perturbed_rms_error(accuracy, tcp_offset):
    nominal = Robot.from_urdf(urdf_path("kuka_kr16_2"))
    T_flange_tcp = None if tcp_offset is None else pin.SE3(
        np.eye(3), np.array([0.05, 0.0, tcp_offset])).homogeneous
    true = nominal.perturbed(np.random.default_rng(5), accuracy, T_flange_tcp=T_flange_tcp)
    Q = nominal.random_q(np.random.default_rng(6), 2000)
    T_tcp = np.eye(4) if T_flange_tcp is None else T_flange_tcp
    diff = (true.fk_batch(Q) @ T_tcp)[:, :3, 3] - (nominal.fk_batch(Q) @ T_tcp)[:, :3, 3]
    rms = np.sqrt(np.mean(np.sum(diff**2, axis=1)))
    assert rms == pytest.approx(accuracy, rel=0.05)


def test_perturbed_deterministic(urdf_robot):
    q = np.array([0.1, -0.5, 0.4, 0.3, 0.6, -0.2])
    T_before = urdf_robot.fk(q)
    a = urdf_robot.perturbed(np.random.default_rng(7), 5e-4)
    b = urdf_robot.perturbed(np.random.default_rng(7), 5e-4)
    c = urdf_robot.perturbed(np.random.default_rng(8), 5e-4)
    for M_a, M_b in zip(a.model.jointPlacements, b.model.jointPlacements, strict=True):
        np.testing.assert_array_equal(M_a.homogeneous, M_b.homogeneous)
    np.testing.assert_array_equal(a.fk(q), b.fk(q))
    assert np.linalg.norm(a.fk(q)[:3, 3] - c.fk(q)[:3, 3]) > 1e-6
    np.testing.assert_array_equal(urdf_robot.fk(q), T_before)


# ------------------------------------------------------------------ bad input
def test_missing_urdf_names_path(tmp_path):
    path = tmp_path / "no_such_robot.urdf"
    with pytest.raises(KinematicsError, match="no_such_robot.urdf"):
        Robot.from_urdf(path)


def test_broken_urdf_names_path(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='x'><link")
    with pytest.raises(KinematicsError, match="broken.urdf"):
        Robot.from_urdf(path)


def test_unknown_tip_frame_lists_frames():
    with pytest.raises(KinematicsError, match=r"unknown tip frame 'flange0'.*tool0"):
        Robot.from_urdf(urdf_path("kuka_kr16_2"), tip_frame="flange0")


def test_unsupported_joint_type_named():
    model = pin.Model()
    model.name = "gantry"
    j = model.addJoint(0, pin.JointModelPZ(), pin.SE3.Identity(), "rail_z")
    model.addFrame(pin.Frame("tool0", j, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    with pytest.raises(KinematicsError, match=r"'rail_z'.*JointModelPZ"):
        Robot(model, "tool0")


def test_bad_joint_vector_shape(urdf_robot):
    with pytest.raises(KinematicsError, match=r"shape \(6,\)"):
        urdf_robot.fk(np.zeros(5))
    with pytest.raises(KinematicsError, match=r"shape \(n, 6\)"):
        urdf_robot.fk_batch(np.zeros(6))
