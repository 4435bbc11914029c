"""Frames, poses and the correction 6-vector.

Conventions (see docs/architecture.md):

* A pose is a 4x4 homogeneous matrix ``T_a_b`` (float64) mapping points expressed in frame
  ``b`` into frame ``a``: ``p_a = T_a_b @ [p_b, 1]``. Composition: ``T_a_c = T_a_b @ T_b_c``.
* A twist ``xi`` is a 6-vector ``[v, w]`` (linear first, like pinocchio's ``log6``).
  :func:`exp6` / :func:`log6` are the SE(3) group exponential and logarithm.
* A *correction* is a 6-vector ``[x, y, z, rx, ry, rz]``: a plain translation (m) and a
  rotation vector (rad), both expressed in the axes of a named frame (the work-object frame
  unless stated), the rotation taken about the corrected point itself.
  :func:`apply_correction` is how every module applies one.
* GTSAM's Pose3 tangent is rotation first ``[w, v]``; :func:`to_gtsam_tangent` and
  :func:`from_gtsam_tangent` are the only conversions in the project.
* Vendor conventions robot programmers type: KUKA ``A, B, C`` (intrinsic Z-Y'-X'' Euler
  angles, degrees, ``R = Rz(A) Ry(B) Rx(C)``), ABB quaternion ``[q1, q2, q3, q4] = [w, x, y,
  z]``; positions in mm. These are used at the edges only.
"""

from __future__ import annotations

import math

import numpy as np

DOF_NAMES: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")
"""Names of the six correction degrees of freedom, in vector order."""

_EPS = 1e-12


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrices (..., 3, 3) of vectors (..., 3): ``skew(a) @ b == cross(a, b)``."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors ``w`` (..., 3) in rad (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    if w.ndim == 1:  # one vector, scalar math: the estimation calls this per iterate
        theta = math.sqrt(float(w @ w))
        a, b = (1.0, 0.5) if theta < 1e-8 else (math.sin(theta) / theta,
                                               (1.0 - math.cos(theta)) / theta**2)
        K = skew(w)
        return np.eye(3) + a * K + b * (K @ K)
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    K = skew(w)
    small = theta < 1e-8
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(t) / t)
    b = np.where(small, 0.5, (1.0 - np.cos(t)) / t**2)
    return np.eye(3) + a * K + b * (K @ K)


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) in rad of rotation matrices (..., 3, 3); angle in [0, pi]."""
    R = np.asarray(R, dtype=float)
    vee = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
    )
    cos_t = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    # atan2 keeps the angle precise at both ends, where arccos and arcsin lose digits.
    theta = np.arctan2(0.5 * np.linalg.norm(vee, axis=-1), cos_t)[..., None]
    small = theta < 1e-6
    near_pi = np.pi - theta < 1e-4
    sin_t = np.where(small | near_pi, 1.0, np.sin(theta))
    out = np.where(small, 0.5 * vee * (1.0 + theta**2 / 6.0), theta / (2.0 * sin_t) * vee)
    if np.any(near_pi):
        # Near pi vee vanishes: sym(R) - cos(t) I = (1 - cos(t)) a a^T exactly, so the axis
        # is its largest column, normalised; the sign comes from vee.
        A = 0.5 * (R + np.swapaxes(R, -1, -2)) - cos_t[..., None, None] * np.eye(3)
        k = np.argmax(np.diagonal(A, axis1=-2, axis2=-1), axis=-1)
        axis = np.take_along_axis(A, k[..., None, None], axis=-2)[..., 0, :]
        axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
        axis = np.where(np.sum(vee * axis, axis=-1, keepdims=True) < 0.0, -axis, axis)
        out = np.where(near_pi, theta * axis, out)
    return out


def _left_jacobian_so3(w: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(w))
    K = skew(w)
    if theta < 1e-6:
        return np.eye(3) + 0.5 * K + K @ K / 6.0
    return (
        np.eye(3)
        + ((1.0 - np.cos(theta)) / theta**2) * K
        + ((theta - np.sin(theta)) / theta**3) * K @ K
    )


def make_pose(R: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
    """Homogeneous 4x4 pose from a rotation (3, 3) and a translation (3,) in m."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def inverse(T_a_b: np.ndarray) -> np.ndarray:
    """Return ``T_b_a``, the inverse of rigid pose(s) (..., 4, 4)."""
    Rt = np.swapaxes(T_a_b[..., :3, :3], -1, -2)
    T = np.zeros(T_a_b.shape)
    T[..., :3, :3] = Rt
    T[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T_a_b[..., :3, 3])
    T[..., 3, 3] = 1.0
    return T


def exp6(xi: np.ndarray) -> np.ndarray:
    """SE(3) exponential of a twist ``xi = [v, w]`` (6,), linear first; returns (4, 4)."""
    xi = np.asarray(xi, dtype=float)
    v, w = xi[:3], xi[3:]
    return make_pose(exp_so3(w), _left_jacobian_so3(w) @ v)


def log6(T: np.ndarray) -> np.ndarray:
    """SE(3) logarithm of a pose (4, 4); returns the twist ``[v, w]`` (6,), linear first."""
    w = log_so3(T[:3, :3])
    v = np.linalg.solve(_left_jacobian_so3(w), T[:3, 3])
    return np.concatenate([v, w])


def correction_pose(dx: np.ndarray) -> np.ndarray:
    """Pose(s) (..., 4, 4) of correction(s) ``[x, y, z, rx, ry, rz]`` (..., 6): ``[exp(r), t]``."""
    dx = np.asarray(dx, dtype=float)
    T = np.zeros(dx.shape[:-1] + (4, 4))
    T[..., :3, :3] = exp_so3(dx[..., 3:])
    T[..., :3, 3] = dx[..., :3]
    T[..., 3, 3] = 1.0
    return T


def apply_correction(T_f_tcp: np.ndarray, dx_f: np.ndarray) -> np.ndarray:
    """Apply correction(s) (..., 6) expressed in frame ``f`` to TCP pose(s) ``T_f_tcp`` (..., 4, 4).

    The translation ``dx_f[:3]`` (m) moves the TCP along the axes of ``f``; the rotation
    vector ``dx_f[3:]`` (rad, axes of ``f``) turns the TCP about its own origin.
    """
    dx_f = np.asarray(dx_f, dtype=float)
    T = np.array(T_f_tcp, dtype=float, copy=True)
    T[..., :3, :3] = exp_so3(dx_f[..., 3:]) @ T[..., :3, :3]
    T[..., :3, 3] += dx_f[..., :3]
    return T


def correction_between(T_f_nominal: np.ndarray, T_f_actual: np.ndarray) -> np.ndarray:
    """The correction(s) (..., 6) in frame ``f`` that :func:`apply_correction` maps nominal to actual."""
    dR = T_f_actual[..., :3, :3] @ np.swapaxes(T_f_nominal[..., :3, :3], -1, -2)
    return np.concatenate([T_f_actual[..., :3, 3] - T_f_nominal[..., :3, 3], log_so3(dR)], axis=-1)


def rotate_correction(R_g_f: np.ndarray, dx_f: np.ndarray) -> np.ndarray:
    """Express a correction (6,) or a stack (..., 6) given in frame ``f`` in frame ``g`` axes.

    Only the axes change (the rotation centre stays the corrected point), so both halves
    rotate with ``R_g_f`` (3, 3).
    """
    dx_f = np.asarray(dx_f, dtype=float)
    out = np.empty_like(dx_f)
    out[..., :3] = dx_f[..., :3] @ R_g_f.T
    out[..., 3:] = dx_f[..., 3:] @ R_g_f.T
    return out


def to_gtsam_tangent(xi_vw: np.ndarray) -> np.ndarray:
    """Reorder a linear-first 6-vector ``[v, w]`` into GTSAM's rotation-first ``[w, v]``."""
    xi_vw = np.asarray(xi_vw, dtype=float)
    return np.concatenate([xi_vw[..., 3:], xi_vw[..., :3]], axis=-1)


def from_gtsam_tangent(xi_wv: np.ndarray) -> np.ndarray:
    """Reorder GTSAM's rotation-first ``[w, v]`` into the project's linear-first ``[v, w]``."""
    xi_wv = np.asarray(xi_wv, dtype=float)
    return np.concatenate([xi_wv[..., 3:], xi_wv[..., :3]], axis=-1)


GTSAM_PERMUTATION: np.ndarray = np.r_[3, 4, 5, 0, 1, 2]
"""Index array: ``A_vw[:, GTSAM_PERMUTATION]`` reorders Jacobian columns ``[w, v]``-wise."""


def rot_x(a: float) -> np.ndarray:
    """Rotation matrix about x by ``a`` rad."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation matrix about y by ``a`` rad."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation matrix about z by ``a`` rad."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_kuka_abc(abc_deg: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) from KUKA ``A, B, C`` in degrees: ``Rz(A) @ Ry(B) @ Rx(C)``."""
    a, b, c = np.radians(np.asarray(abc_deg, dtype=float))
    return rot_z(a) @ rot_y(b) @ rot_x(c)


def kuka_abc_from_rotation(R: np.ndarray) -> np.ndarray:
    """KUKA ``A, B, C`` (3,) in degrees of a rotation (3, 3); ``B`` in [-90, 90].

    At the gimbal lock (``|B| = 90``) ``C`` is set to 0 and ``A`` carries the rotation.
    """
    sb = -R[2, 0]
    b = np.arcsin(np.clip(sb, -1.0, 1.0))
    if abs(sb) > 1.0 - 1e-12:
        a = np.arctan2(-R[0, 1], R[1, 1])
        c = 0.0
    else:
        a = np.arctan2(R[1, 0], R[0, 0])
        c = np.arctan2(R[2, 1], R[2, 2])
    return np.degrees(np.array([a, b, c]))


def abb_quaternion_from_rotation(R: np.ndarray) -> np.ndarray:
    """ABB quaternion ``[q1, q2, q3, q4] = [w, x, y, z]`` (4,) of a rotation, with ``w >= 0``."""
    m = np.asarray(R, dtype=float)
    tr = np.trace(m)
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s,
                      (m[1, 0] - m[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], _EPS))
        q = np.empty(4)
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0.0 else -q


def rotation_from_abb_quaternion(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) of an ABB quaternion ``[w, x, y, z]`` (normalised here)."""
    w, x, y, z = np.asarray(q_wxyz, dtype=float) / np.linalg.norm(q_wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_to_kuka(T: np.ndarray) -> np.ndarray:
    """KUKA frame ``[X, Y, Z, A, B, C]`` (mm, deg) of a pose (4, 4)."""
    return np.concatenate([T[:3, 3] * 1e3, kuka_abc_from_rotation(T[:3, :3])])


def pose_from_kuka(xyzabc: np.ndarray) -> np.ndarray:
    """Pose (4, 4) from a KUKA frame ``[X, Y, Z, A, B, C]`` (mm, deg)."""
    v = np.asarray(xyzabc, dtype=float)
    return make_pose(rotation_from_kuka_abc(v[3:]), v[:3] * 1e-3)


def pose_to_abb(T: np.ndarray) -> np.ndarray:
    """ABB ``[x, y, z, q1, q2, q3, q4]`` (mm, quaternion w first) of a pose (4, 4)."""
    return np.concatenate([T[:3, 3] * 1e3, abb_quaternion_from_rotation(T[:3, :3])])


def pose_from_abb(xyzq: np.ndarray) -> np.ndarray:
    """Pose (4, 4) from ABB ``[x, y, z, q1, q2, q3, q4]`` (mm, quaternion w first)."""
    v = np.asarray(xyzq, dtype=float)
    return make_pose(rotation_from_abb_quaternion(v[3:]), v[:3] * 1e-3)


def correction_to_mm_deg(dx: np.ndarray) -> np.ndarray:
    """Correction(s) (..., 6) in m, rad -> mm, deg (the units of tables and the protocol)."""
    dx = np.asarray(dx, dtype=float)
    return np.concatenate([dx[..., :3] * 1e3, np.degrees(dx[..., 3:])], axis=-1)


def correction_from_mm_deg(dx_mm_deg: np.ndarray) -> np.ndarray:
    """Correction(s) (..., 6) in mm, deg -> m, rad."""
    d = np.asarray(dx_mm_deg, dtype=float)
    return np.concatenate([d[..., :3] * 1e-3, np.radians(d[..., 3:])], axis=-1)


def dof_indices(dofs: tuple[str, ...] | list[str]) -> np.ndarray:
    """Indices (k,) of named DOFs in the correction vector; raises ``ValueError`` on unknown."""
    unknown = [d for d in dofs if d not in DOF_NAMES]
    if unknown:
        raise ValueError(f"unknown DOF {unknown[0]!r}; valid choices: {', '.join(DOF_NAMES)}")
    return np.array([DOF_NAMES.index(d) for d in dofs], dtype=int)


def frame_along(tangent: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Right-handed rotation (3, 3) with x along ``tangent`` and z as close to ``normal``.

    Columns are the frame's axes in the parent frame; raises ``ValueError`` if the two
    directions are parallel.
    """
    x = np.asarray(tangent, dtype=float)
    x = x / np.linalg.norm(x)
    n = np.asarray(normal, dtype=float)
    z = n - (n @ x) * x
    nz = np.linalg.norm(z)
    if nz < 1e-9:
        raise ValueError("tangent and normal are parallel: no frame along the feature")
    z /= nz
    return np.column_stack([x, np.cross(z, x), z])
