"""Kinematic feasibility of corrected poses for one application robot and program.

Every corrected TCP pose must be reachable within the joint limits, in the configuration
of the nominal solution and away from singularities:

* joints within ``lower .. upper`` and within :data:`TRUST` rad of the nominal solution
  (the same IK branch: shoulder and elbow stay as they were);
* axis 5 (the wrist, joint index :data:`WRIST`) keeps the sign it has at the nominal
  solution (no wrist flip);
* ``s * det J(q) >= SINGULARITY_RATIO * |det J(q_nominal)|`` with ``s`` the sign of the
  nominal determinant (``|det J|`` is the manipulability of a 6-axis arm; keeping its
  sign also keeps the configuration).

First a linearised check of all points at once: ``dq = J(q_nominal)^-1 dx`` with the
TCP Jacobians computed once per program (one einsum), and the determinant to first order;
only points the check cannot clear go to a CasADi NLP over the joint angles (ipopt),
warm-started at the nominal solution, which finds the corrected pose closest to the
wanted one in the estimate's metric subject to the rules above and the correction limits.
Its result is checked with pinocchio's FK before it is used.

Frames: ``T_base_tcp`` poses in the robot base; corrections in the program table's
frame, whose axes are ``R_frame_base @`` base axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from pathcorr.cell.model import Limits
from pathcorr.errors import KinematicsError, PlanningError
from pathcorr.geometry import correction_between, inverse, rotate_correction, skew
from pathcorr.kinematics.robot import Robot

from .casadi_chain import casadi_fk

SINGULARITY_RATIO = 0.2
"""Least manipulability of a corrected pose relative to its nominal pose."""
WRIST = 4
"""Joint index of axis 5, whose sign is the wrist configuration."""
TRUST = np.pi / 2
"""rad: largest change of any joint from its nominal value (one IK branch)."""
JOINT_MARGIN = np.radians(2.0)
"""rad: the linearised check sends a point to the NLP when a joint comes this close to a
limit (or to the trust bound, or axis 5 to zero)."""
LINEAR_DET = 2.0
"""The linearised check sends a point to the NLP when its first-order determinant falls
below ``LINEAR_DET * SINGULARITY_RATIO`` of the nominal one."""
REACHED = 1e-8
"""m or rad: an achieved correction this close to the wanted one counts as reached."""
_ACTIVE = 1e-6


def _tcp_jacobian(robot: Robot, q: np.ndarray, T_flange_tcp: np.ndarray) -> np.ndarray:
    """(6, 6) Jacobian of the TCP ``[v, w]`` in base axes."""
    J = robot.jacobian(q)
    lever = robot.fk(q)[:3, :3] @ T_flange_tcp[:3, 3]
    A = np.eye(6)
    A[:3, 3:] = -skew(lever)
    return A @ J


def _symbolic(robot: Robot, T_flange_tcp: np.ndarray) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """Symbolic joints ``q``, TCP position (3,), rotation (3, 3) and ``det J`` (flange)."""
    q = ca.SX.sym("q", robot.nq)
    T = casadi_fk(robot)(q)
    R = T[:3, :3]
    columns = []
    for i in range(robot.nq):
        S = ca.reshape(ca.jacobian(ca.vec(R), q[i]), 3, 3) @ R.T  # [w_i]x
        columns.append(ca.vertcat(S[2, 1], S[0, 2], S[1, 0]))
    J = ca.vertcat(ca.jacobian(T[:3, 3], q), ca.horzcat(*columns))
    p_tcp = T[:3, 3] + R @ ca.DM(T_flange_tcp[:3, 3])
    return q, p_tcp, R @ ca.DM(T_flange_tcp[:3, :3]), ca.det(J)


@dataclass(frozen=True)
class NlpResult:
    """Outcome of the NLP for one point.

    ``correction`` (6,) is the achieved correction (table frame, from pinocchio FK) when
    ``feasible``; ``reached`` when it equals the wanted one; ``limit`` names what stopped
    it otherwise; ``q`` (nq,) the joint solution.
    """

    feasible: bool
    reached: bool
    correction: np.ndarray
    limit: str
    q: np.ndarray


class Feasibility:
    """Kinematic model of one robot program: nominal solutions, Jacobians and the NLP."""

    def __init__(self, robot: Robot, T_base_tcp: np.ndarray, T_flange_tcp: np.ndarray,
                 home: np.ndarray, R_frame_base: np.ndarray, limits: Limits,
                 names: tuple[str, ...]) -> None:
        """Solve the nominal path (IK from ``home``, each point warm-started at the last)."""
        if robot.nq != 6:
            raise PlanningError(f"robot {robot.name!r}: the feasibility check needs 6 joints, "
                                f"got {robot.nq}")
        self.robot, self.limits, self.names = robot, limits, names
        self.T_base_tcp = np.asarray(T_base_tcp, dtype=float)
        self.T_flange_tcp = np.asarray(T_flange_tcp, dtype=float)
        self.R_frame_base = np.asarray(R_frame_base, dtype=float)
        T_tcp_flange = inverse(self.T_flange_tcp)
        q, qs = np.asarray(home, dtype=float), []
        for name, T in zip(names, self.T_base_tcp, strict=True):
            try:
                q = robot.ik(T @ T_tcp_flange, q)
            except KinematicsError as exc:
                raise PlanningError(f"robot {robot.name!r}: nominal path point {name!r} is not "
                                    f"reachable: {exc}") from exc
            qs.append(q)
        self.q = np.array(qs)
        J = np.array([_tcp_jacobian(robot, qi, self.T_flange_tcp) for qi in self.q])
        self.det = np.linalg.det(J)
        if np.any(np.abs(self.det) < 1e-12):
            i = int(np.argmin(np.abs(self.det)))
            raise PlanningError(f"robot {robot.name!r}: nominal path point {names[i]!r} is singular")
        self.J_inv = np.linalg.inv(J)
        self.q_lower = np.maximum(robot.lower, self.q - TRUST)
        self.q_upper = np.minimum(robot.upper, self.q + TRUST)
        wrist_up = self.q[:, WRIST] > 0.0
        self.q_lower[wrist_up, WRIST] = np.maximum(self.q_lower[wrist_up, WRIST], 0.0)
        self.q_upper[~wrist_up, WRIST] = np.minimum(self.q_upper[~wrist_up, WRIST], 0.0)
        self._build_nlp()

    def _build_nlp(self) -> None:
        q, p_tcp, R_tcp, det = _symbolic(self.robot, self.T_flange_tcp)
        self._det = ca.Function("det", [q], [det, ca.gradient(det, q)])
        self.det_grad = np.array([np.array(self._det(qi)[1]).ravel() for qi in self.q])
        P = ca.SX.sym("p", 3 + 9 + 6 + 36 + 8 + 2)
        p_n, R_n = P[0:3], ca.reshape(P[3:12], 3, 3)
        target, W = P[12:18], ca.reshape(P[18:54], 6, 6)
        a_prev, b_prev, a_next, b_next = P[54:57], P[57], P[58:61], P[61]
        det_sign, det_min = P[62], P[63]
        Rfb = ca.DM(self.R_frame_base)
        dR = R_tcp @ R_n.T
        d = Rfb @ (p_tcp - p_n)
        r = Rfb @ (0.5 * ca.vertcat(dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]))
        scale = ca.DM(np.repeat([self.limits.translation, self.limits.rotation], 3))
        e = (ca.vertcat(d, r) - target) / scale
        g = ca.vertcat(ca.sumsqr(d) / self.limits.translation**2,
                       (3.0 - ca.trace(dR)) / (2.0 * (1.0 - np.cos(self.limits.rotation))),
                       d, r, ca.sumsqr(d - a_prev) - b_prev**2, ca.sumsqr(d - a_next) - b_next**2,
                       det_sign * det - det_min)
        rot_box = self.limits.dof[3:] * np.sin(self.limits.rotation) / self.limits.rotation
        tight = 1.0 - 1e-9
        self._lbg = np.concatenate([[-np.inf, -np.inf], -self.limits.dof[:3] * tight, -rot_box * tight,
                                    [-np.inf, -np.inf, 0.0]])
        self._ubg = np.concatenate([[tight, tight], self.limits.dof[:3] * tight, rot_box * tight,
                                    [0.0, 0.0, np.inf]])
        options = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                   "ipopt.tol": 1e-10, "ipopt.max_iter": 200, "ipopt.bound_relax_factor": 0.0,
                   "ipopt.honor_original_bounds": "yes", "ipopt.mu_init": 1e-4,
                   "ipopt.warm_start_init_point": "yes"}  # starts at the nominal: close to the solution
        self._nlp = ca.nlpsol("feasibility", "ipopt", {"x": q, "p": P, "f": e.T @ W @ e, "g": g},
                              options)

    @property
    def n(self) -> int:
        """Number of path points."""
        return self.q.shape[0]

    def needs_nlp(self, dx: np.ndarray) -> np.ndarray:
        """(n,) bool: points whose corrections ``dx`` (n, 6) the linearised check cannot clear."""
        dq = np.einsum("nij,nj->ni", self.J_inv, rotate_correction(self.R_frame_base.T, dx))
        q = self.q + dq
        near = np.any((q - self.q_lower < JOINT_MARGIN) | (self.q_upper - q < JOINT_MARGIN), axis=1)
        det = self.det + np.einsum("ni,ni->n", self.det_grad, dq)
        weak = det / self.det < LINEAR_DET * SINGULARITY_RATIO
        return near | weak | np.any(np.abs(dq) > TRUST / 4, axis=1)

    def solve(self, i: int, wanted: np.ndarray, W: np.ndarray,
              before: tuple[np.ndarray, float] | None,
              after: tuple[np.ndarray, float] | None) -> NlpResult:
        """The reachable correction of point ``i`` closest to ``wanted`` (6,) (table frame).

        ``W`` (6, 6) the metric in limit units (:func:`planner.limits.limit_metric`);
        ``before`` / ``after``: a neighbour's translation (3,) m and the rate bound (m) to
        keep to it, or ``None``.
        """
        T_n = self.T_base_tcp[i]
        angle = np.linalg.norm(wanted[3:])
        axis = wanted[3:] / angle if angle > 0.0 else np.zeros(3)
        target = np.concatenate([wanted[:3], np.sin(angle) * axis])  # as the NLP measures rotation
        far = (np.zeros(3), 3.0 * self.limits.translation)
        a_prev, b_prev = before if before is not None else far
        a_next, b_next = after if after is not None else far
        det_min = SINGULARITY_RATIO * abs(self.det[i])
        p = np.concatenate([T_n[:3, 3], T_n[:3, :3].T.ravel(), target, W.T.ravel(),
                            a_prev, [b_prev], a_next, [b_next], [np.sign(self.det[i]), det_min]])
        sol = self._nlp(x0=self.q[i], p=p, lbx=self.q_lower[i], ubx=self.q_upper[i],
                        lbg=self._lbg, ubg=self._ubg)
        q = np.clip(np.array(sol["x"]).ravel(), self.q_lower[i], self.q_upper[i])
        T = self.robot.fk(q) @ self.T_flange_tcp
        c = rotate_correction(self.R_frame_base, correction_between(T_n, T))
        # The solution is used only as pinocchio's FK verifies it (ipopt's status is not trusted).
        det = float(self._det(q)[0]) * np.sign(self.det[i])
        slack = self._slack(c, before, after)
        feasible = bool(np.all(slack >= 0.0)) and det >= det_min * (1.0 - 1e-9)
        reached = feasible and bool(np.abs(c - wanted).max() <= REACHED)
        limit = "" if reached else self._active(i, q, det, det_min, slack)
        return NlpResult(feasible, reached, wanted if reached else c, limit, q)

    def _slack(self, c: np.ndarray, before: tuple[np.ndarray, float] | None,
               after: tuple[np.ndarray, float] | None) -> np.ndarray:
        """Slack (m or rad) of the correction limits at ``c``: translation, rotation, 6 DOF
        bounds, rate to ``before`` and ``after``; negative = violated."""
        lim = self.limits
        rate = [anchor[1] - np.linalg.norm(c[:3] - anchor[0]) if anchor is not None else np.inf
                for anchor in (before, after)]
        return np.concatenate([[lim.translation - np.linalg.norm(c[:3]),
                                lim.rotation - np.linalg.norm(c[3:])], lim.dof - np.abs(c), rate])

    def _active(self, i: int, q: np.ndarray, det: float, det_min: float, slack: np.ndarray) -> str:
        """What bounds the NLP solution ``q`` of point ``i`` (kinematic rules first)."""
        if np.any((q - self.robot.lower < _ACTIVE) | (self.robot.upper - q < _ACTIVE)):
            return "joint_limit"
        if np.any((q - self.q_lower[i] < _ACTIVE) | (self.q_upper[i] - q < _ACTIVE)):
            return "configuration"
        if det <= det_min * (1.0 + _ACTIVE):
            return "singularity"
        labels = ("translation", "rotation", "dof", "dof", "dof", "rotation", "rotation", "rotation",
                  "rate", "rate")
        scale = np.concatenate([[self.limits.translation, self.limits.rotation],
                                np.repeat([self.limits.translation, self.limits.rotation], 3),
                                [self.limits.translation] * 2])
        active = np.flatnonzero(slack / scale < _ACTIVE)
        return labels[active[0]] if active.size else "reach"
