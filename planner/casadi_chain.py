"""Forward kinematics of a :class:`pathcorr.kinematics.robot.Robot` as a CasADi function.

Built from the pinocchio model's own joint placements and axes (``pinocchio.casadi`` is
not packaged in the pip wheel), so it holds for any URDF or OPW robot whose joints on the
chain to the tip frame are 1-DOF revolute joints (``JointModelRX/RY/RZ`` or
``JointModelRevoluteUnaligned``).
"""

from __future__ import annotations

import re

import casadi as ca
import numpy as np

from pathcorr.kinematics.robot import Robot, joint_axis


def _rotation_about(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rotation matrix (3, 3) about a unit ``axis`` (3,) by a symbolic ``angle`` (rad)."""
    K = ca.SX(np.array([[0.0, -axis[2], axis[1]],
                        [axis[2], 0.0, -axis[0]],
                        [-axis[1], axis[0], 0.0]]))
    return ca.SX.eye(3) + ca.sin(angle) * K + (1.0 - ca.cos(angle)) * (K @ K)


def _homogeneous(R: ca.SX | np.ndarray, t: ca.SX | np.ndarray) -> ca.SX:
    return ca.vertcat(ca.horzcat(R, t), ca.SX(np.array([[0.0, 0.0, 0.0, 1.0]])))


def casadi_fk(robot: Robot) -> ca.Function:
    """CasADi function ``q (nq,) -> T_base_flange (4, 4)`` of the robot's tip frame.

    Joints not on the chain from the base to the tip frame do not enter the result.
    Raises :class:`pathcorr.errors.KinematicsError` naming any unsupported joint on it.
    """
    model = robot.model
    tip = model.frames[model.getFrameId(robot.tip_frame)]
    chain = []
    joint_id = tip.parentJoint
    while joint_id > 0:
        chain.append(joint_id)
        joint_id = model.parents[joint_id]
    q = ca.SX.sym("q", model.nq)
    T = ca.SX.eye(4)
    for j in reversed(chain):
        axis = joint_axis(model, j)
        M = model.jointPlacements[j]
        motion = _rotation_about(axis, q[model.joints[j].idx_q])
        T = T @ _homogeneous(M.rotation, M.translation) @ _homogeneous(motion, np.zeros(3))
    T = T @ ca.SX(tip.placement.homogeneous)
    name = "fk_" + re.sub(r"\W", "_", robot.name)
    return ca.Function(name, [q], [T], ["q"], ["T_base_flange"])
