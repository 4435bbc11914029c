"""OPW robots (ortho-parallel base, spherical wrist) as pinocchio models.

Brandstötter, Angerer, Hofbaur (2014) describe a 6R industrial arm by seven lengths (m):

* ``c1``: height of joint 2 above the base, ``a1``: its forward offset, ``b``: its lateral
  offset (all in the frame turned by joint 1);
* ``c2``: upper-arm length (joint 2 to joint 3);
* ``c3``: forearm length (joint 3 to the wrist centre), ``a2``: the forearm's offset
  perpendicular to it;
* ``c4``: wrist centre to flange.

In the paper's zero position the arm points straight up along the base z axis; joints 1,
4, 6 turn about z and joints 2, 3, 5 about y of their frames. The model angle of joint
``i`` is, as in ROS-Industrial's ``opw_kinematics::forward``,
``theta_i = signs_i * q_i - offsets_i``, with ``q`` the joint values the robot reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pathcorr.errors import KinematicsError

OPW_TIP_FRAME = "tool0"
"""Name of the flange frame of a model built by :func:`build_opw_model`."""

_AXES = ("z", "y", "y", "z", "y", "z")
_UNIT = {"y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}
_JOINT_TYPES = {"y": pin.JointModelRY, "z": pin.JointModelRZ}


def _vector6(name: str, value: object) -> np.ndarray:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.shape != (6,) or not np.all(np.isfinite(arr)):
        raise KinematicsError(f"OPW parameter {name!r}: expected 6 finite values, got {value!r}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class OpwParameters:
    """Geometry of an OPW robot (Brandstötter et al. 2014), lengths in m, angles in rad.

    ``offsets`` (6,) and ``signs`` (6,) of +-1 map robot joint values to model angles,
    ``theta = signs * q - offsets``; ``lower``, ``upper`` (6,) are the robot's joint limits
    (rad, in robot joint values).
    """

    a1: float
    a2: float
    b: float
    c1: float
    c2: float
    c3: float
    c4: float
    offsets: np.ndarray
    signs: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        for name in ("a1", "a2", "b", "c1", "c2", "c3", "c4"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise KinematicsError(f"OPW parameter {name!r} must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("offsets", "signs", "lower", "upper"):
            object.__setattr__(self, name, _vector6(name, getattr(self, name)))
        if not np.all(np.abs(self.signs) == 1.0):
            raise KinematicsError(f"OPW parameter 'signs' must be +1 or -1, got {self.signs}")
        if not np.all(self.lower < self.upper):
            raise KinematicsError(
                f"OPW joint limits need lower < upper, got lower={self.lower}, upper={self.upper}"
            )


def _axis_rotation(axis: str, angle: float) -> np.ndarray:
    return pin.exp3(_UNIT[axis] * angle)


def build_opw_model(params: OpwParameters, name: str = "opw") -> pin.Model:
    """Pinocchio model (6 revolute joints) whose ``tool0`` frame is the OPW flange.

    Joint ``i`` is placed at its OPW location, turned by ``-offsets_i`` about its axis, and
    moves about ``signs_i`` times that axis, so its angle is ``signs_i * q_i - offsets_i``.
    The base frame is the OPW base frame (z along joint 1, x forward at ``theta_1 = 0``).
    """
    p = params
    translations = (
        np.zeros(3),
        np.array([p.a1, p.b, p.c1]),
        np.array([0.0, 0.0, p.c2]),
        np.array([p.a2, 0.0, p.c3]),
        np.zeros(3),
        np.zeros(3),
    )
    model = pin.Model()
    model.name = name
    parent = 0
    for i, (axis, t) in enumerate(zip(_AXES, translations, strict=True)):
        if p.signs[i] > 0:
            joint = _JOINT_TYPES[axis]()
        else:
            joint = pin.JointModelRevoluteUnaligned(-_UNIT[axis])
        placement = pin.SE3(_axis_rotation(axis, -p.offsets[i]), t)
        parent = model.addJoint(
            parent, joint, placement, f"joint_{i + 1}",
            np.full(1, np.inf), np.full(1, np.inf),
            p.lower[i : i + 1].copy(), p.upper[i : i + 1].copy(),
        )
    flange = pin.SE3(np.eye(3), np.array([0.0, 0.0, p.c4]))
    model.addFrame(pin.Frame(OPW_TIP_FRAME, parent, flange, pin.FrameType.OP_FRAME))
    return model
