"""Kinematics of one serial robot: a pinocchio model and its tip (flange) frame.

Joint values ``q`` are in rad, shape ``(nq,)``; poses are 4x4 numpy arrays in the robot
BASE frame (the model's world frame), mapping flange coordinates into it:
``T_base_flange``. Jacobians are linear first, ``[v, w]``, of the flange origin in base axes
(pinocchio ``LOCAL_WORLD_ALIGNED``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.stats import qmc

from pathcorr.errors import KinematicsError, unknown_choice
from pathcorr.kinematics.opw import OPW_TIP_FRAME, OpwParameters, build_opw_model

_AXIS_OF_TYPE = {
    "JointModelRX": np.array([1.0, 0.0, 0.0]),
    "JointModelRY": np.array([0.0, 1.0, 0.0]),
    "JointModelRZ": np.array([0.0, 0.0, 1.0]),
}
SUPPORTED_JOINT_TYPES: tuple[str, ...] = (*_AXIS_OF_TYPE, "JointModelRevoluteUnaligned")
"""Pinocchio joint types a :class:`Robot` may contain (1-DOF revolute joints)."""

_IK_DAMPING = 1e-3
_IK_MAX_STEP = 0.5  # rad, largest joint step norm per iteration


def joint_axis(model: pin.Model, joint_id: int) -> np.ndarray:
    """Unit rotation axis (3,) of revolute joint ``joint_id``, in the joint's own frame.

    Raises :class:`KinematicsError` naming the joint and its type if it is not one of
    :data:`SUPPORTED_JOINT_TYPES`.
    """
    joint = model.joints[joint_id]
    kind = joint.shortname()
    if kind in _AXIS_OF_TYPE:
        return _AXIS_OF_TYPE[kind].copy()
    if kind == "JointModelRevoluteUnaligned":
        axis = np.array(joint.extract().axis, dtype=float)
        return axis / np.linalg.norm(axis)
    raise KinematicsError(
        f"robot {model.name!r}: joint {model.names[joint_id]!r} has unsupported type {kind}; "
        f"supported types: {', '.join(SUPPORTED_JOINT_TYPES)}"
    )


def _positions(T: np.ndarray) -> np.ndarray:
    """Translations (n, 3) of poses (n, 4, 4)."""
    return T[:, :3, 3]


class Robot:
    """Kinematics-only robot: pinocchio model, tip frame, joint limits.

    Methods take arrays and return new arrays; the pinocchio ``Data`` workspace inside is
    an implementation detail (an instance is not safe to share between threads).
    """

    __slots__ = ("_data", "_limits", "_model", "_name", "_opw", "_tip_frame", "_tip_id")

    def __init__(self, model: pin.Model, tip_frame: str, name: str | None = None) -> None:
        """Wrap a copy of ``model``; ``tip_frame`` is the flange frame (e.g. ``tool0``).

        Every joint must be a 1-DOF revolute joint (see :data:`SUPPORTED_JOINT_TYPES`).
        """
        for j in range(1, model.njoints):
            joint_axis(model, j)
        if not model.existFrame(tip_frame):
            raise KinematicsError(
                f"robot {model.name!r}: "
                + unknown_choice("tip frame", tip_frame, [f.name for f in model.frames])
            )
        self._model = pin.Model(model)
        self._name = name if name is not None else model.name
        self._model.name = self._name
        self._data = self._model.createData()
        self._tip_frame = tip_frame
        self._tip_id = self._model.getFrameId(tip_frame)
        lower = np.array(self._model.lowerPositionLimit, dtype=float)
        upper = np.array(self._model.upperPositionLimit, dtype=float)
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))
                and np.all(lower <= upper)):
            raise KinematicsError(f"robot {self._name!r}: joint limits must be finite with "
                                  f"lower <= upper, got lower={lower}, upper={upper}")
        lower.flags.writeable = False
        upper.flags.writeable = False
        self._limits = (lower, upper)
        self._opw: OpwParameters | None = None

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_urdf(cls, path: str | Path, tip_frame: str = "tool0", name: str | None = None
                  ) -> Robot:
        """Load a URDF (kinematics only, meshes are not read); name defaults to the URDF's."""
        path = Path(path)
        if not path.is_file():
            raise KinematicsError(f"URDF file {str(path)!r} does not exist")
        try:
            model = pin.buildModelFromUrdf(str(path))
        except (ValueError, RuntimeError) as exc:
            raise KinematicsError(f"URDF file {str(path)!r} cannot be loaded: {exc}") from exc
        try:
            return cls(model, tip_frame, name)
        except KinematicsError as exc:
            raise KinematicsError(f"URDF file {str(path)!r}: {exc}") from exc

    @classmethod
    def from_opw(cls, params: OpwParameters, name: str = "opw") -> Robot:
        """Robot of OPW geometry (see :mod:`pathcorr.kinematics.opw`); tip frame ``tool0`` = OPW flange."""
        robot = cls(build_opw_model(params, name), OPW_TIP_FRAME, name)
        robot._opw = params
        return robot

    # ----------------------------------------------------------------- properties
    @property
    def name(self) -> str:
        """Name of the robot."""
        return self._name

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self._model.nq)

    @property
    def lower(self) -> np.ndarray:
        """Lower joint limits (nq,), rad (read-only)."""
        return self._limits[0]

    @property
    def upper(self) -> np.ndarray:
        """Upper joint limits (nq,), rad (read-only)."""
        return self._limits[1]

    @property
    def tip_frame(self) -> str:
        """Name of the flange frame."""
        return self._tip_frame

    @property
    def opw(self) -> OpwParameters | None:
        """The OPW parameters of a robot built by :meth:`from_opw` (analytic IK), else None."""
        return self._opw

    @property
    def model(self) -> pin.Model:
        """A copy of the pinocchio model (joint placements, axes, frames)."""
        return pin.Model(self._model)

    # ----------------------------------------------------------------- kinematics
    def _check_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise KinematicsError(
                f"robot {self._name!r}: joint vector must have shape ({self.nq},), got {q.shape}"
            )
        return q

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Flange pose ``T_base_flange`` (4, 4) at joint values ``q`` (nq,) rad."""
        q = self._check_q(q)
        pin.forwardKinematics(self._model, self._data, q)
        return pin.updateFramePlacement(self._model, self._data, self._tip_id).homogeneous

    def joint_frames(self, q: np.ndarray) -> np.ndarray:
        """Poses (nq, 4, 4) of the joint frames in the base frame at ``q`` (nq,) rad."""
        q = self._check_q(q)
        pin.forwardKinematics(self._model, self._data, q)
        return np.array([M.homogeneous for M in self._data.oMi[1:]])

    def fk_batch(self, Q: np.ndarray) -> np.ndarray:
        """Flange poses (n, 4, 4) for joint values ``Q`` (n, nq) rad."""
        Q = np.asarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != self.nq:
            raise KinematicsError(
                f"robot {self._name!r}: joint array must have shape (n, {self.nq}), got {Q.shape}"
            )
        return np.array([self.fk(q) for q in Q]).reshape(-1, 4, 4)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Jacobian (6, nq) of the flange origin velocity ``[v, w]`` in base axes."""
        q = self._check_q(q)
        return pin.computeFrameJacobian(
            self._model, self._data, q, self._tip_id, pin.LOCAL_WORLD_ALIGNED
        ).copy()

    def manipulability(self, q: np.ndarray) -> float:
        """Yoshikawa manipulability ``sqrt(det(J J^T))`` of the flange Jacobian at ``q``.

        Computed as the product of the singular values of ``J``, accurate near zero.
        """
        return float(np.prod(np.linalg.svd(self.jacobian(q), compute_uv=False)))

    def _pose_error(self, q: np.ndarray, T_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobian (6, nq) and error ``[p_t - p, log(R_t R^T)]`` (6,) in base axes."""
        J = pin.computeFrameJacobian(
            self._model, self._data, q, self._tip_id, pin.LOCAL_WORLD_ALIGNED
        )
        M = self._data.oMf[self._tip_id]
        err = np.concatenate([T_target[:3, 3] - M.translation,
                              pin.log3(T_target[:3, :3] @ M.rotation.T)])
        return J, err

    def ik(self, T_base_flange: np.ndarray, q0: np.ndarray, tol: float = 1e-10,
           max_iter: int = 100) -> np.ndarray:
        """Joint values (nq,) whose flange pose is ``T_base_flange`` (4, 4), near ``q0``.

        Damped least squares from ``q0``, each iterate clipped to the joint limits.
        Converged when the position error (m) and the rotation error (rad) are both below
        ``tol``; otherwise raises :class:`KinematicsError` with the final residual.
        """
        T_target = np.asarray(T_base_flange, dtype=float)
        if T_target.shape != (4, 4):
            raise KinematicsError(f"robot {self._name!r}: target pose must be (4, 4), "
                                  f"got {T_target.shape}")
        q = np.clip(self._check_q(q0), self.lower, self.upper)
        damping = _IK_DAMPING**2 * np.eye(6)
        for _ in range(max_iter):
            J, err = self._pose_error(q, T_target)
            if np.linalg.norm(err[:3]) <= tol and np.linalg.norm(err[3:]) <= tol:
                return q
            dq = J.T @ np.linalg.solve(J @ J.T + damping, err)
            step = np.linalg.norm(dq)
            if step > _IK_MAX_STEP:
                dq *= _IK_MAX_STEP / step
            q = np.clip(q + dq, self.lower, self.upper)
        _, err = self._pose_error(q, T_target)
        if np.linalg.norm(err[:3]) <= tol and np.linalg.norm(err[3:]) <= tol:
            return q
        raise KinematicsError(
            f"robot {self._name!r}: IK did not converge in {max_iter} iterations; residual "
            f"{np.linalg.norm(err[:3]):.3e} m, {np.linalg.norm(err[3:]):.3e} rad "
            f"(tolerance {tol:.1e})"
        )

    # ----------------------------------------------------------------- sampling, errors
    def random_q(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` joint vectors (n, nq) drawn uniformly within the joint limits."""
        return rng.uniform(self.lower, self.upper, size=(n, self.nq))

    def _with_errors(self, scale: float, d_trans: np.ndarray, d_rot: np.ndarray,
                     d_zero: np.ndarray) -> Robot:
        model = pin.Model(self._model)
        for j in range(1, model.njoints):
            error = pin.SE3(pin.exp3(scale * d_rot[j - 1]), scale * d_trans[j - 1])
            zero = pin.SE3(pin.exp3(scale * d_zero[j - 1] * joint_axis(model, j)), np.zeros(3))
            model.jointPlacements[j] = model.jointPlacements[j] * error * zero
        return Robot(model, self._tip_frame, f"{self._name}/perturbed")

    def perturbed(self, rng: np.random.Generator, absolute_accuracy: float, n_check: int = 200,
                  T_flange_tcp: np.ndarray | None = None) -> Robot:
        """A copy with random kinematic errors: the "true robot" behind a nominal model.

        Every joint placement gets a small translation and rotation error and every joint a
        zero-offset error (rotations drawn with std ``1 / reach`` relative to translations,
        ``reach`` being the summed link lengths), all scaled together so that the RMS of
        ``|p_true - p_nominal|`` of the TCP (``T_flange_tcp`` (4, 4), default the flange) over
        ``n_check`` configurations drawn within the limits equals ``absolute_accuracy`` (m).
        Deterministic for a given ``rng`` state.
        """
        if not absolute_accuracy >= 0.0:
            raise KinematicsError(f"absolute_accuracy must be >= 0 m, got {absolute_accuracy!r}")
        T_tcp = np.eye(4) if T_flange_tcp is None else np.asarray(T_flange_tcp, dtype=float)
        n_joints = self._model.njoints - 1
        reach = sum(float(np.linalg.norm(M.translation)) for M in self._model.jointPlacements)
        reach += float(np.linalg.norm(self._model.frames[self._tip_id].placement.translation))
        reach += float(np.linalg.norm(T_tcp[:3, 3]))
        d_trans = rng.standard_normal((n_joints, 3))
        d_rot = rng.standard_normal((n_joints, 3)) / reach
        d_zero = rng.standard_normal(n_joints) / reach
        halton = qmc.Halton(d=self.nq, scramble=True, seed=rng).random(n_check)
        Q = self.lower + halton * (self.upper - self.lower)
        p_nominal = _positions(self.fk_batch(Q) @ T_tcp)

        def rms(scale: float) -> tuple[float, Robot]:
            robot = self._with_errors(scale, d_trans, d_rot, d_zero)
            diff = _positions(robot.fk_batch(Q) @ T_tcp) - p_nominal
            return float(np.sqrt(np.mean(np.sum(diff**2, axis=1)))), robot

        if absolute_accuracy == 0.0:
            return self._with_errors(0.0, d_trans, d_rot, d_zero)
        scale = absolute_accuracy
        for _ in range(5):
            achieved, robot = rms(scale)
            if abs(achieved / absolute_accuracy - 1.0) < 1e-9:
                break
            scale *= absolute_accuracy / achieved
        return robot
