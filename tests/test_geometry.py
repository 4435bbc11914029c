"""Geometry: SE(3)/SO(3) exp and log against pinocchio and scipy, vendor conventions
(KUKA ABC, ABB quaternion) against scipy, corrections, and the GTSAM tangent order
against GTSAM itself."""

from __future__ import annotations

import gtsam
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pathcorr.geometry import (
    DOF_NAMES,
    GTSAM_PERMUTATION,
    abb_quaternion_from_rotation,
    apply_correction,
    correction_between,
    correction_from_mm_deg,
    correction_pose,
    correction_to_mm_deg,
    dof_indices,
    exp6,
    exp_so3,
    frame_along,
    from_gtsam_tangent,
    inverse,
    kuka_abc_from_rotation,
    log6,
    log_so3,
    make_pose,
    pose_from_abb,
    pose_from_kuka,
    pose_to_abb,
    pose_to_kuka,
    rot_x,
    rot_y,
    rot_z,
    rotate_correction,
    rotation_from_abb_quaternion,
    rotation_from_kuka_abc,
    skew,
    to_gtsam_tangent,
)

PROPERTY = settings(max_examples=50, deadline=None)

_unit = st.floats(-1.0, 1.0, allow_nan=False)
directions = (
    st.tuples(_unit, _unit, _unit)
    .map(np.array)
    .filter(lambda d: np.linalg.norm(d) > 0.1)
    .map(lambda d: d / np.linalg.norm(d))
)
vectors = st.tuples(_unit, _unit, _unit).map(lambda t: 2.0 * np.array(t))
"""Translations (m), components in [-2, 2]."""


def rotvecs(max_angle: float, min_angle: float = 0.0) -> st.SearchStrategy[np.ndarray]:
    """Rotation vectors (rad) with angle in [min_angle, max_angle]."""
    return st.builds(lambda n, a: a * n, directions, st.floats(min_angle, max_angle))


twists = st.builds(lambda v, w: np.concatenate([v, w]), vectors, rotvecs(np.pi - 0.1))
"""Twists [v, w] whose rotation angle is below pi - 0.1 (log6 is then its inverse)."""

poses = st.builds(
    lambda w, t: make_pose(Rotation.from_rotvec(w).as_matrix(), t), rotvecs(np.pi - 1e-3), vectors
)
"""Poses (4, 4) built with scipy, independent of the module under test."""

small_corrections = st.builds(
    lambda t, r: np.concatenate([0.01 * t, r]), vectors, rotvecs(0.2)
)
"""Corrections [x, y, z, rx, ry, rz]: up to 2 cm per axis, up to 0.2 rad."""

kuka_abc = st.tuples(
    st.floats(-179.0, 179.0), st.floats(-89.0, 89.0), st.floats(-179.0, 179.0)
).map(np.array)
"""KUKA A, B, C (deg) away from the wrap at 180 and from the gimbal lock."""


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def _angle_between(R1: np.ndarray, R2: np.ndarray) -> float:
    return float(Rotation.from_matrix(R1.T @ R2).magnitude())


# ------------------------------------------------------------------ SO(3)


@PROPERTY
@given(rotvecs(np.pi - 0.01))
def test_exp_log_so3_match_scipy(w):
    R_ref = Rotation.from_rotvec(w).as_matrix()
    np.testing.assert_allclose(exp_so3(w), R_ref, atol=1e-14)
    np.testing.assert_allclose(log_so3(R_ref), w, atol=1e-10)
    # One vector takes the scalar path, a stack the vectorised one: the same rotations.
    np.testing.assert_allclose(exp_so3(np.stack([w, -w, 1e-9 * w]))[0], exp_so3(w), atol=1e-15)
    np.testing.assert_allclose(exp_so3(np.stack([w, 1e-9 * w]))[1], exp_so3(1e-9 * w), atol=1e-15)


@PROPERTY
@given(rotvecs(1e-5))
def test_so3_near_zero(w):
    R_ref = Rotation.from_rotvec(w).as_matrix()
    np.testing.assert_allclose(exp_so3(w), R_ref, atol=1e-16)
    np.testing.assert_allclose(log_so3(exp_so3(w)), w, rtol=1e-9, atol=1e-20)


def test_skew_is_cross_product():
    a, b = np.array([0.3, -1.2, 2.0]), np.array([-0.7, 0.4, 1.1])
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-15)


def test_elementary_rotations_match_scipy():
    for rot, axis in ((rot_x, "x"), (rot_y, "y"), (rot_z, "z")):
        np.testing.assert_allclose(
            rot(0.7), Rotation.from_euler(axis, 0.7).as_matrix(), atol=1e-15
        )


def test_log_so3_at_pi_returns_the_axis_up_to_sign():
    """At pi the angle comes from arccos(-1 + rounding): ~2e-8 rad is its precision."""
    rng = np.random.default_rng(11)
    for n in rng.normal(size=(50, 3)):
        n /= np.linalg.norm(n)
        R = exp_so3(np.pi * n)
        w = log_so3(R)
        assert np.linalg.norm(w) == pytest.approx(np.pi, abs=1e-7)
        assert abs(w @ n) == pytest.approx(np.pi, abs=1e-7)
        np.testing.assert_allclose(exp_so3(w), R, atol=1e-7)


def test_log_so3_just_outside_the_near_pi_branch():
    """pi - angle in [1e-3, 1e-1]: the general branch, accurate to 1e-9 rad."""
    rng = np.random.default_rng(12)
    for eps in (1e-3, 1e-2, 1e-1):
        for n in rng.normal(size=(20, 3)):
            w = (np.pi - eps) * n / np.linalg.norm(n)
            np.testing.assert_allclose(log_so3(exp_so3(w)), w, atol=1e-9)


def test_log_so3_near_pi_is_accurate():
    rng = np.random.default_rng(13)
    for eps in (1e-6, 1e-5, 5e-5, 9e-5):
        for n in rng.normal(size=(20, 3)):
            w = (np.pi - eps) * n / np.linalg.norm(n)
            np.testing.assert_allclose(log_so3(exp_so3(w)), w, atol=1e-8)


# ------------------------------------------------------------------ SE(3)


@PROPERTY
@given(twists)
def test_log6_inverts_exp6(xi):
    np.testing.assert_allclose(log6(exp6(xi)), xi, atol=1e-9)


@PROPERTY
@given(poses)
def test_exp6_inverts_log6(T):
    np.testing.assert_allclose(exp6(log6(T)), T, atol=1e-9)


@PROPERTY
@given(twists)
def test_exp6_log6_match_pinocchio(xi):
    T_pin = pin.exp6(pin.Motion(xi[:3], xi[3:])).homogeneous
    np.testing.assert_allclose(exp6(xi), T_pin, atol=1e-9)
    np.testing.assert_allclose(log6(T_pin), pin.log6(pin.SE3(T_pin)).vector, atol=1e-9)


def test_exp6_pure_translation_and_known_screw():
    np.testing.assert_allclose(exp6([0.1, -0.2, 0.3, 0, 0, 0]), make_pose(t=[0.1, -0.2, 0.3]))
    # A screw about z through the origin: v along z only, so the translation stays v.
    T = exp6([0.0, 0.0, 0.5, 0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(T[:3, :3], rot_z(np.pi / 2), atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, 0.5], atol=1e-15)


@PROPERTY
@given(poses, poses)
def test_inverse_composes_to_identity(T_a_b, T_b_c):
    np.testing.assert_allclose(T_a_b @ inverse(T_a_b), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(inverse(T_a_b) @ T_a_b, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(inverse(T_a_b), np.linalg.inv(T_a_b), atol=1e-12)
    np.testing.assert_allclose(
        inverse(T_a_b @ T_b_c), inverse(T_b_c) @ inverse(T_a_b), atol=1e-12
    )


# ------------------------------------------------------------------ KUKA and ABB


@PROPERTY
@given(kuka_abc)
def test_kuka_abc_matches_scipy_intrinsic_zyx(abc):
    R_ref = Rotation.from_euler("ZYX", abc, degrees=True).as_matrix()
    np.testing.assert_allclose(rotation_from_kuka_abc(abc), R_ref, atol=1e-14)
    np.testing.assert_allclose(
        _wrap_deg(kuka_abc_from_rotation(R_ref) - abc), 0.0, atol=1e-8
    )
    np.testing.assert_allclose(
        kuka_abc_from_rotation(R_ref), Rotation.from_matrix(R_ref).as_euler("ZYX", degrees=True),
        atol=1e-8,
    )


@PROPERTY
@given(rotvecs(np.pi))
def test_kuka_abc_round_trip_of_any_rotation(w):
    R = Rotation.from_rotvec(w).as_matrix()
    abc = kuka_abc_from_rotation(R)
    assert -90.0 <= abc[1] <= 90.0
    assert np.all(np.abs(abc[[0, 2]]) <= 180.0)
    assert _angle_between(rotation_from_kuka_abc(abc), R) < 1e-6


def test_kuka_gimbal_lock():
    """At B = +-90 only A - C (B = 90) or A + C (B = -90) is defined; C comes out 0."""
    for b, combined in ((90.0, lambda a, c: a - c), (-90.0, lambda a, c: a + c)):
        for a, c in ((30.0, 0.0), (10.0, 40.0), (-120.0, 75.0)):
            R = Rotation.from_euler("ZYX", [a, b, c], degrees=True).as_matrix()
            abc = kuka_abc_from_rotation(R)
            assert abc[2] == 0.0
            assert abc[1] == pytest.approx(b, abs=1e-6)
            assert _wrap_deg(abc[0] - combined(a, c)) == pytest.approx(0.0, abs=1e-6)
            assert _angle_between(rotation_from_kuka_abc(abc), R) < 1e-6


@PROPERTY
@given(rotvecs(np.pi))
def test_abb_quaternion_matches_scipy(w):
    R = Rotation.from_rotvec(w).as_matrix()
    q = abb_quaternion_from_rotation(R)
    q_ref = Rotation.from_matrix(R).as_quat(scalar_first=True)
    q_ref = q_ref if q_ref[0] >= 0.0 else -q_ref
    assert q[0] >= 0.0
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    if q_ref[0] > 1e-9:  # at w = 0 both signs are valid
        np.testing.assert_allclose(q, q_ref, atol=1e-9)
    np.testing.assert_allclose(rotation_from_abb_quaternion(q), R, atol=1e-9)


def test_abb_quaternion_known_values_and_normalisation():
    # 90 deg about z: [cos 45, 0, 0, sin 45]; a scaled quaternion means the same rotation.
    s = np.sqrt(0.5)
    np.testing.assert_allclose(abb_quaternion_from_rotation(rot_z(np.pi / 2)), [s, 0, 0, s])
    np.testing.assert_allclose(rotation_from_abb_quaternion([3 * s, 0, 0, 3 * s]), rot_z(np.pi / 2),
                               atol=1e-15)
    # 180 deg about x (trace -1 branch).
    q = abb_quaternion_from_rotation(rot_x(np.pi))
    np.testing.assert_allclose(np.abs(q), [0, 1, 0, 0], atol=1e-15)


@PROPERTY
@given(kuka_abc, vectors)
def test_pose_kuka_round_trip_in_mm(abc, t):
    xyzabc = np.concatenate([t * 1e3, abc])
    T = pose_from_kuka(xyzabc)
    np.testing.assert_allclose(T[:3, 3], t, atol=1e-15)
    np.testing.assert_allclose(
        T[:3, :3], Rotation.from_euler("ZYX", abc, degrees=True).as_matrix(), atol=1e-14
    )
    back = pose_to_kuka(T)
    np.testing.assert_allclose(back[:3], xyzabc[:3], atol=1e-9)
    np.testing.assert_allclose(_wrap_deg(back[3:] - abc), 0.0, atol=1e-8)


@PROPERTY
@given(poses)
def test_pose_abb_round_trip_in_mm(T):
    xyzq = pose_to_abb(T)
    np.testing.assert_allclose(xyzq[:3], T[:3, 3] * 1e3, atol=1e-12)
    assert xyzq[3] >= 0.0
    np.testing.assert_allclose(pose_from_abb(xyzq), T, atol=1e-9)
    np.testing.assert_allclose(pose_to_abb(pose_from_abb(xyzq)), xyzq, atol=1e-9)


# ------------------------------------------------------------------ corrections


@PROPERTY
@given(poses, small_corrections)
def test_apply_correction_and_correction_between_are_inverse(T_f_tcp, dx):
    T_actual = apply_correction(T_f_tcp, dx)
    np.testing.assert_allclose(correction_between(T_f_tcp, T_actual), dx, atol=1e-10)


@PROPERTY
@given(poses, poses)
def test_correction_between_then_apply_reaches_actual(T_nominal, T_actual):
    dx = correction_between(T_nominal, T_actual)
    np.testing.assert_allclose(apply_correction(T_nominal, dx), T_actual, atol=1e-9)


@PROPERTY
@given(poses, small_corrections)
def test_apply_correction_turns_about_the_tcp(T_f_tcp, dx):
    """Rotation about the TCP origin, then the translation in f axes, built independently."""
    p = T_f_tcp[:3, 3]
    about_tcp = (
        make_pose(t=p + dx[:3])
        @ make_pose(Rotation.from_rotvec(dx[3:]).as_matrix())
        @ make_pose(t=-p)
    )
    np.testing.assert_allclose(apply_correction(T_f_tcp, dx), about_tcp @ T_f_tcp, atol=1e-12)
    # From the identity, the corrected pose is the correction's own pose.
    np.testing.assert_allclose(apply_correction(np.eye(4), dx), correction_pose(dx), atol=1e-15)
    # The TCP origin moves by the translation only, whatever the rotation.
    np.testing.assert_allclose(apply_correction(T_f_tcp, dx)[:3, 3], p + dx[:3], atol=1e-15)


@PROPERTY
@given(poses, poses, small_corrections)
def test_rotate_correction_changes_only_the_axes(T_g_f, T_f_tcp, dx_f):
    """Correcting in f then mapping to g equals correcting the g pose with dx in g axes."""
    dx_g = rotate_correction(T_g_f[:3, :3], dx_f)
    np.testing.assert_allclose(
        T_g_f @ apply_correction(T_f_tcp, dx_f),
        apply_correction(T_g_f @ T_f_tcp, dx_g),
        atol=1e-12,
    )
    # The corrected pose in g yields dx_g back, and a stack rotates row by row.
    np.testing.assert_allclose(
        correction_between(T_g_f @ T_f_tcp, T_g_f @ apply_correction(T_f_tcp, dx_f)), dx_g,
        atol=1e-10,
    )
    stack = np.stack([dx_f, 2.0 * dx_f, -dx_f])
    np.testing.assert_allclose(
        rotate_correction(T_g_f[:3, :3], stack), np.stack([dx_g, 2.0 * dx_g, -dx_g]), atol=1e-15
    )


def test_correction_units():
    dx = np.array([1e-3, -2e-3, 3e-3, np.radians(1.0), np.radians(-0.5), 0.0])
    np.testing.assert_allclose(correction_to_mm_deg(dx), [1.0, -2.0, 3.0, 1.0, -0.5, 0.0])
    stack = np.stack([dx, 2 * dx])
    assert correction_to_mm_deg(stack).shape == (2, 6)
    np.testing.assert_allclose(correction_from_mm_deg(correction_to_mm_deg(stack)), stack,
                               atol=1e-18)


# ------------------------------------------------------------------ GTSAM


@PROPERTY
@given(twists)
def test_gtsam_expmap_agrees_with_exp6(xi):
    np.testing.assert_allclose(
        gtsam.Pose3.Expmap(to_gtsam_tangent(xi)).matrix(), exp6(xi), atol=1e-9
    )
    np.testing.assert_allclose(
        from_gtsam_tangent(gtsam.Pose3.Logmap(gtsam.Pose3(exp6(xi)))), xi, atol=1e-9
    )
    np.testing.assert_array_equal(from_gtsam_tangent(to_gtsam_tangent(xi)), xi)
    np.testing.assert_array_equal(to_gtsam_tangent(xi), xi[GTSAM_PERMUTATION])


def test_gtsam_tangent_order_and_stacks():
    xi = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    np.testing.assert_array_equal(to_gtsam_tangent(xi), [4, 5, 6, 1, 2, 3])
    np.testing.assert_array_equal(from_gtsam_tangent([4, 5, 6, 1, 2, 3]), xi)
    stack = np.stack([xi, 10 * xi])
    np.testing.assert_array_equal(to_gtsam_tangent(stack), stack[:, GTSAM_PERMUTATION])


@PROPERTY
@given(poses, twists)
def test_gtsam_adjoint_in_project_order(T, xi):
    """T exp6(xi) T^-1 = exp6(Ad_T xi), with GTSAM's [w, v] AdjointMap reordered."""
    ad_wv = gtsam.Pose3(T).AdjointMap()
    ad_vw = ad_wv[GTSAM_PERMUTATION][:, GTSAM_PERMUTATION]
    np.testing.assert_allclose(
        exp6(ad_vw @ xi), T @ exp6(xi) @ inverse(T), atol=1e-8
    )
    np.testing.assert_allclose(
        from_gtsam_tangent(ad_wv @ to_gtsam_tangent(xi)), ad_vw @ xi, atol=1e-12
    )


def test_gtsam_jacobian_columns_reorder_with_permutation():
    """Finite-difference Jacobian of T exp6(xi) p in [v, w] columns vs GTSAM's [w, v] one."""
    T = make_pose(Rotation.from_rotvec([0.3, -0.5, 0.8]).as_matrix(), [0.4, 1.1, -0.2])
    p = np.array([0.25, -0.6, 0.9])
    h = 1e-6
    A_vw = np.empty((3, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        A_vw[:, j] = ((T @ exp6(e) @ np.r_[p, 1])[:3] - (T @ exp6(-e) @ np.r_[p, 1])[:3]) / (2 * h)
    H_wv = np.zeros((3, 6), order="F")
    gtsam.Pose3(T).transformFrom(p, H_wv, np.zeros((3, 3), order="F"))
    np.testing.assert_allclose(A_vw[:, GTSAM_PERMUTATION], H_wv, atol=1e-8)


# ------------------------------------------------------------------ frames and DOFs


@PROPERTY
@given(directions, directions)
def test_frame_along_is_right_handed(tangent, normal):
    assume(abs(tangent @ normal) < 0.99)
    R = frame_along(3.0 * tangent, 0.5 * normal)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(np.cross(R[:, 0], R[:, 1]), R[:, 2], atol=1e-12)
    np.testing.assert_allclose(R[:, 0], tangent, atol=1e-12)
    # z is the unit vector orthogonal to x that comes closest to the normal.
    z_best = normal - (normal @ tangent) * tangent
    np.testing.assert_allclose(R[:, 2], z_best / np.linalg.norm(z_best), atol=1e-9)


def test_frame_along_known_frame_and_parallel_error():
    R = frame_along([0.0, 2.0, 0.0], [0.0, 0.3, 1.0])
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    for normal in ([1.0, 0.0, 0.0], [-2.0, 0.0, 0.0]):
        with pytest.raises(ValueError, match="parallel"):
            frame_along([1.0, 0.0, 0.0], normal)


def test_dof_indices():
    assert DOF_NAMES == ("x", "y", "z", "rx", "ry", "rz")
    np.testing.assert_array_equal(dof_indices(("y", "z", "rx")), [1, 2, 3])
    np.testing.assert_array_equal(dof_indices(["rz", "x"]), [5, 0])
    assert dof_indices(()).shape == (0,)
    assert dof_indices(()).dtype.kind == "i"
    with pytest.raises(ValueError, match=r"unknown DOF 'a'; valid choices: x, y, z, rx, ry, rz"):
        dof_indices(["x", "a"])
