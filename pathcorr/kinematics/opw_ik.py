"""Analytic inverse kinematics of OPW robots: all eight solutions.

Brandstötter, Angerer, Hofbaur (2014), "An analytical solution of the inverse kinematics
problem of industrial serial manipulators with an ortho-parallel basis and a spherical
wrist". The flange pose fixes the wrist centre ``c = p - c4 R e_z``; joint 1 has two
solutions (wrist centre in front of or behind axis 1), joints 2 and 3 two each (elbow up or
down), the wrist two (``theta5`` positive or negative, with ``theta4``, ``theta6`` turned
by pi). Model angles ``theta`` are converted to robot joint values with
``q = signs * (theta + offsets)`` (the inverse of :mod:`pathcorr.kinematics.opw`).
"""

from __future__ import annotations

import numpy as np

from pathcorr.kinematics.opw import OpwParameters

N_SOLUTIONS = 8
"""Number of OPW IK solutions (shoulder x elbow x wrist)."""


def _acos(x: float) -> float:
    """``arccos`` that is NaN outside [-1, 1] (beyond reach) and clips round-off at the edge."""
    if abs(x) > 1.0 + 1e-12:
        return float("nan")
    return float(np.arccos(np.clip(x, -1.0, 1.0)))


def opw_ik(params: OpwParameters, T_base_flange: np.ndarray) -> np.ndarray:
    """All eight joint solutions (8, 6) rad of flange pose ``T_base_flange`` (4, 4), base frame.

    Rows are ordered ``[shoulder, elbow] x wrist``: rows 0-3 have ``theta5 >= 0``, rows 4-7
    the same arm with the wrist flipped. A row is NaN where the wrist centre is out of reach
    of that shoulder/elbow branch. Joint values are wrapped to (-pi, pi]; joint limits are
    not applied (see :func:`pathcorr.kinematics.configuration.ik_in_configuration`).
    """
    p = params
    T = np.asarray(T_base_flange, dtype=float)
    R = T[:3, :3]
    c = T[:3, 3] - p.c4 * R[:, 2]
    cx, cy, cz = c
    nx1 = np.sqrt(max(cx * cx + cy * cy - p.b * p.b, 0.0)) - p.a1
    tmp1, tmp2 = np.arctan2(cy, cx), np.arctan2(p.b, nx1 + p.a1)
    theta1 = (tmp1 - tmp2, tmp1 + tmp2 - np.pi)
    tmp3 = cz - p.c1
    s1_2 = nx1 * nx1 + tmp3 * tmp3
    tmp4 = nx1 + 2.0 * p.a1
    s2_2 = tmp4 * tmp4 + tmp3 * tmp3
    kappa_2 = p.a2 * p.a2 + p.c3 * p.c3
    c2_2 = p.c2 * p.c2
    s1, s2 = np.sqrt(s1_2), np.sqrt(s2_2)
    t13 = _acos((s1_2 + c2_2 - kappa_2) / (2.0 * s1 * p.c2))
    t14 = np.arctan2(nx1, tmp3)
    t15 = _acos((s2_2 + c2_2 - kappa_2) / (2.0 * s2 * p.c2))
    t16 = np.arctan2(tmp4, tmp3)
    theta2 = (-t13 + t14, t13 + t14, -t15 - t16, t15 - t16)
    t9 = 2.0 * p.c2 * np.sqrt(kappa_2)
    phi = np.arctan2(p.a2, p.c3)
    a3_i = _acos((s1_2 - c2_2 - kappa_2) / t9)
    a3_ii = _acos((s2_2 - c2_2 - kappa_2) / t9)
    theta3 = (a3_i - phi, -a3_i - phi, a3_ii - phi, -a3_ii - phi)
    out = np.empty((N_SOLUTIONS, 6))
    for k in range(4):
        t1, t2, t3 = theta1[k // 2], theta2[k], theta3[k]
        s1_, c1_ = np.sin(t1), np.cos(t1)
        s23, c23 = np.sin(t2 + t3), np.cos(t2 + t3)
        m = R[0, 2] * s23 * c1_ + R[1, 2] * s23 * s1_ + R[2, 2] * c23
        t5 = np.arctan2(np.sqrt(max(1.0 - m * m, 0.0)), m)
        t4 = np.arctan2(R[1, 2] * c1_ - R[0, 2] * s1_,
                        R[0, 2] * c23 * c1_ + R[1, 2] * c23 * s1_ - R[2, 2] * s23)
        t6 = np.arctan2(R[0, 1] * s23 * c1_ + R[1, 1] * s23 * s1_ + R[2, 1] * c23,
                        -R[0, 0] * s23 * c1_ - R[1, 0] * s23 * s1_ - R[2, 0] * c23)
        out[k] = (t1, t2, t3, t4, t5, t6)
        out[k + 4] = (t1, t2, t3, t4 + np.pi, -t5, t6 - np.pi)
    q = p.signs * (out + p.offsets)
    return np.where(np.isnan(q), np.nan, np.angle(np.exp(1j * q)))
