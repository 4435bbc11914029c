"""The configuration (branch and turns) of a 6R arm's joint solution, and IK in a configuration.

A flange pose has up to eight joint solutions on an OPW arm (and more turns of joints whose
range exceeds 360 deg). Which one the robot uses is part of a taught pose: the robot's
kinematic errors differ between branches, so a point trained in one configuration and
measured in another does not see the same errors (paper eq. 8 assumes it does).

Definitions (geometric, from the model's joint frames at ``q``; ``wc`` is the wrist centre,
the origin of joint 5's frame; ``x1``, ``y1`` the axes of joint 1's frame, the arm's plane
being its x-z plane):

* ``shoulder`` +1 "front" when ``wc`` lies on the +x1 side of axis 1, -1 "back" otherwise;
* ``elbow`` +1 "up" when ``(p3 - p2) x (wc - p3)`` points along +y1 (the forearm turned
  from the upper arm as at the usual home pose, elbow above the shoulder-wrist line for a
  front arm), -1 "down"; zero at the elbow singularity (upper arm and forearm aligned);
* ``wrist`` +1 "noflip" when ``q5 - q5_0`` (wrapped to (-pi, pi]) is >= 0, -1 "flip",
  ``q5_0`` being the joint value of the stretched (singular) wrist: ``signs5 * offsets5``
  on an OPW robot, 0 on a URDF robot (the ROS-Industrial convention; ABB and KUKA code
  the sign of axis 5);
* ``turns`` (nq,) ``floor((q_i + pi) / 2 pi)`` for joints whose range exceeds 360 deg, 0 for
  the others (their value is fixed by the pose within their limits).

Vendor codes (see docs/cells.md):

* KUKA ``Status``: bit 0 set when the wrist centre is behind axis 1 (overhead area), bit 1
  set when A3 >= phi (elbow up), bit 2 set when A5 < 0 (flip). KUKA ``Turn`` (bit i-1 set
  when A_i < 0) is a partition of the joint values by sign, not by turn: it is computed
  from joint values (:func:`kuka_turn`), not converted from ``turns``.
* ABB ``confdata``: ``cfx = 4 * back + 2 * (elbow down: wrist centre behind the lower arm)
  + (axis 5 negative)``; ``cf1``, ``cf4``, ``cf6`` are the quadrants ``floor(q / 90 deg)``
  of axes 1, 4, 6, which fix their turns: ``turn = floor((cf + 2) / 4)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pathcorr.errors import KinematicsError, unknown_choice
from pathcorr.kinematics.opw_ik import opw_ik
from pathcorr.kinematics.robot import Robot

SHOULDER = {1: "front", -1: "back"}
ELBOW = {1: "up", -1: "down"}
WRIST = {1: "noflip", -1: "flip"}
"""Names of the branch flags (cell files, reports)."""
WIRE_FORM = "front|back/up|down/noflip|flip[ t1,...,tn]"
"""The robot interface's form of a configuration (:attr:`Configuration.wire`), short for error replies."""

_TWO_PI = 2.0 * np.pi
_LIMIT_TOL = 1e-12  # rad, round-off allowed at a joint limit


def _flag(name: str, value: object, names: dict[int, str]) -> int:
    if isinstance(value, str):
        for k, v in names.items():
            if v == value:
                return k
        raise KinematicsError(unknown_choice(f"configuration {name}", value, list(names.values())))
    if value in (1, -1):
        return int(value)
    raise KinematicsError(f"configuration {name} must be +1 or -1 or one of "
                          f"{', '.join(names.values())}, got {value!r}")


@dataclass(frozen=True)
class Configuration:
    """Branch flags (+1 or -1 each, see the module docstring) and per-joint turns.

    ``turns`` None leaves the turns free (an IK then takes the turn nearest its seed);
    otherwise a tuple of one int per joint (0 for joints whose range is at most 360 deg).
    """

    shoulder: int
    elbow: int
    wrist: int
    turns: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "shoulder", _flag("shoulder", self.shoulder, SHOULDER))
        object.__setattr__(self, "elbow", _flag("elbow", self.elbow, ELBOW))
        object.__setattr__(self, "wrist", _flag("wrist", self.wrist, WRIST))
        if self.turns is not None:
            object.__setattr__(self, "turns", tuple(int(t) for t in self.turns))

    @property
    def flags(self) -> tuple[int, int, int]:
        """``(shoulder, elbow, wrist)``."""
        return (self.shoulder, self.elbow, self.wrist)

    @property
    def label(self) -> str:
        """Human-readable form, e.g. ``front/up/noflip turns=[0, 0, 0, 0, 0, 1]``."""
        text = f"{SHOULDER[self.shoulder]}/{ELBOW[self.elbow]}/{WRIST[self.wrist]}"
        return text if self.turns is None else f"{text} turns={list(self.turns)}"

    def branch(self) -> Configuration:
        """The same flags with the turns left free."""
        return Configuration(self.shoulder, self.elbow, self.wrist)

    def matches(self, other: Configuration) -> bool:
        """Same flags, and the same turns where both fix them."""
        if self.flags != other.flags:
            return False
        return self.turns is None or other.turns is None or self.turns == other.turns

    @property
    def wire(self) -> str:
        """The robot interface's form: ``front/up/noflip`` or ``front/up/noflip 0,0,0,0,0,1``."""
        text = f"{SHOULDER[self.shoulder]}/{ELBOW[self.elbow]}/{WRIST[self.wrist]}"
        return text if self.turns is None else f"{text} {','.join(str(t) for t in self.turns)}"

    @classmethod
    def from_wire(cls, text: str) -> Configuration:
        """The configuration of its :attr:`wire` form; :class:`KinematicsError` names the valid words."""
        head, _, turns = text.strip().partition(" ")
        words = head.split("/")
        names = (SHOULDER, ELBOW, WRIST)
        if len(words) != 3 or any(w not in n.values() for w, n in zip(words, names, strict=False)):
            raise KinematicsError(f"configuration {text!r}: expected {WIRE_FORM}")
        try:
            turn_values = tuple(int(t) for t in turns.split(",")) if turns.strip() else None
        except ValueError:
            raise KinematicsError(f"configuration {text!r}: expected {WIRE_FORM} (turns: integers)") from None
        flag = [next(k for k, v in n.items() if v == w) for w, n in zip(words, names, strict=True)]
        return cls(*flag, turn_values)

    # ------------------------------------------------------------- vendor codes
    def kuka_status(self) -> int:
        """KUKA ``Status`` (bits 0-2; see the module docstring)."""
        return int(self.shoulder < 0) | (int(self.elbow > 0) << 1) | (int(self.wrist < 0) << 2)

    @classmethod
    def from_kuka_status(cls, status: int) -> Configuration:
        """Flags from a KUKA ``Status`` (turns free: KUKA's ``Turn`` is about signs, not turns)."""
        if not 0 <= int(status) <= 7:
            raise KinematicsError(f"KUKA Status must be 0..7 (bits 0-2), got {status!r}")
        s = int(status)
        return cls(-1 if s & 1 else 1, 1 if s & 2 else -1, -1 if s & 4 else 1)

    def abb_cfx(self) -> int:
        """ABB ``cfx`` (0..7; see the module docstring)."""
        return 4 * int(self.shoulder < 0) + 2 * int(self.elbow < 0) + int(self.wrist < 0)

    @classmethod
    def from_abb(cls, cf1: int, cf4: int, cf6: int, cfx: int) -> Configuration:
        """Flags from ``cfx`` and the turns of axes 1, 4, 6 from their quadrants (others 0)."""
        if not 0 <= int(cfx) <= 7:
            raise KinematicsError(f"ABB cfx must be 0..7, got {cfx!r}")
        x = int(cfx)
        turn = [(int(cf) + 2) // 4 for cf in (cf1, cf4, cf6)]
        return cls(-1 if x & 4 else 1, -1 if x & 2 else 1, -1 if x & 1 else 1,
                   (turn[0], 0, 0, turn[1], 0, turn[2]))


def multi_turn(robot: Robot) -> np.ndarray:
    """Which joints (nq,) bool have a range of more than 360 deg (their turn matters)."""
    return (robot.upper - robot.lower) > _TWO_PI


def turns_of(robot: Robot, q: np.ndarray) -> tuple[int, ...]:
    """``floor((q_i + pi) / 2 pi)`` for multi-turn joints, 0 for the others."""
    t = np.floor((np.asarray(q, dtype=float) + np.pi) / _TWO_PI).astype(int)
    return tuple(int(v) for v in np.where(multi_turn(robot), t, 0))


def configuration_of(robot: Robot, q: np.ndarray) -> Configuration:
    """The configuration of joint values ``q`` (nq,) rad of a 6R arm (module docstring)."""
    q = np.asarray(q, dtype=float)
    if robot.nq != 6:
        raise KinematicsError(f"robot {robot.name!r}: configurations are defined for 6 joints, "
                              f"the model has {robot.nq}")
    F = robot.joint_frames(q)
    R1, o1 = F[0, :3, :3], F[0, :3, 3]
    p2, p3, wc = F[1, :3, 3], F[2, :3, 3], F[4, :3, 3]
    x_wc = float(R1[:, 0] @ (wc - o1))
    n_elbow = float(np.cross(p3 - p2, wc - p3) @ R1[:, 1])
    q5_0 = 0.0 if robot.opw is None else robot.opw.signs[4] * robot.opw.offsets[4]
    return Configuration(1 if x_wc >= 0.0 else -1, 1 if n_elbow >= 0.0 else -1,
                         1 if np.angle(np.exp(1j * (q[4] - q5_0))) >= 0.0 else -1, turns_of(robot, q))


def kuka_turn(q: np.ndarray) -> int:
    """KUKA ``Turn`` of joint values ``q`` (nq,) rad: bit i-1 set when A_i < 0."""
    return int(sum(1 << i for i, v in enumerate(np.asarray(q, dtype=float)) if v < 0.0))


def abb_confdata(q: np.ndarray, configuration: Configuration) -> tuple[int, int, int, int]:
    """ABB ``(cf1, cf4, cf6, cfx)`` of joint values ``q`` (6,) rad in ``configuration``."""
    quadrant = np.floor(np.asarray(q, dtype=float)[[0, 3, 5]] / (np.pi / 2.0)).astype(int)
    return int(quadrant[0]), int(quadrant[1]), int(quadrant[2]), configuration.abb_cfx()


def _representative(robot: Robot, q: np.ndarray, turns: tuple[int, ...] | None,
                    seed: np.ndarray) -> np.ndarray | None:
    """``q`` with each joint shifted by whole turns into its limits (and its requested turn),
    nearest ``seed``; None if some joint has no such value."""
    multi = multi_turn(robot)
    out = np.empty_like(q)
    for j in range(len(q)):
        v = q[j] + _TWO_PI * np.arange(-3, 4)
        v = v[(v >= robot.lower[j] - _LIMIT_TOL) & (v <= robot.upper[j] + _LIMIT_TOL)]
        if turns is not None and multi[j]:
            v = v[np.floor((v + np.pi) / _TWO_PI).astype(int) == turns[j]]
        if len(v) == 0:
            return None
        out[j] = np.clip(v[np.argmin(np.abs(v - seed[j]))], robot.lower[j], robot.upper[j])
    return out


def ik_in_configuration(robot: Robot, T_base_flange: np.ndarray, configuration: Configuration,
                        q_seed: np.ndarray, what: str = "pose") -> np.ndarray:
    """Joint values (nq,) of flange pose ``T_base_flange`` (4, 4, base frame) in ``configuration``.

    OPW robots: the analytic solution with the requested flags (and turns; free turns: the
    one nearest ``q_seed``) within the joint limits. Other robots: damped least squares from
    ``q_seed`` (which should be in that configuration), checked afterwards. Raises
    :class:`KinematicsError` naming ``what`` (e.g. the point) when there is no such solution.
    """
    seed = np.asarray(q_seed, dtype=float)
    if robot.opw is not None:
        found = []
        for q in opw_ik(robot.opw, T_base_flange):
            if np.any(np.isnan(q)):
                continue
            q = _representative(robot, q, configuration.turns, seed)
            if q is not None and configuration_of(robot, q).matches(configuration):
                found.append(q)
        if not found:
            raise KinematicsError(f"{what}: robot {robot.name!r} has no joint solution in configuration "
                                  f"{configuration.label} within its joint limits")
        return min(found, key=lambda q: float(np.linalg.norm(q - seed)))
    try:
        q = robot.ik(T_base_flange, seed)
    except KinematicsError as exc:
        raise KinematicsError(f"{what}: {exc}") from exc
    got = configuration_of(robot, q)
    if not got.matches(configuration):
        raise KinematicsError(f"{what}: robot {robot.name!r}: IK from the seed reached configuration "
                              f"{got.label}, not the requested {configuration.label} (seed it in that "
                              "configuration)")
    return q


def ik_near_home(robot: Robot, T_base_flange: np.ndarray, q_home: np.ndarray,
                 what: str = "pose") -> np.ndarray:
    """Joint values (nq,) of ``T_base_flange`` (4, 4) by damped least squares from ``q_home``;
    where that fails on an OPW robot, the analytic solution (any configuration) nearest
    ``q_home`` within the joint limits. Errors name ``what``."""
    try:
        return robot.ik(T_base_flange, q_home)
    except KinematicsError as exc:
        if robot.opw is None:
            raise KinematicsError(f"{what}: {exc}") from exc
        found = [q for q in (_representative(robot, s, None, q_home) for s in opw_ik(robot.opw, T_base_flange)
                             if not np.any(np.isnan(s))) if q is not None]
        if not found:
            raise KinematicsError(f"{what}: {exc}; no analytic solution within the joint limits "
                                  "either") from exc
        return min(found, key=lambda q: float(np.linalg.norm(q - q_home)))


def walk_configured(robot: Robot, T_base_flange: np.ndarray, wanted: list[Configuration | None],
                    q_home: np.ndarray, names: list[str]) -> tuple[np.ndarray, tuple[Configuration, ...]]:
    """Joint values (N, nq), configurations and failures of a path of flange poses (N, 4, 4).

    ``wanted[i]`` fixes point ``i``'s configuration; None keeps the previous point's flags
    (the first point: those of its damped least-squares IK from ``q_home``, or on an OPW
    robot where that fails the analytic solution nearest ``q_home``). Turns left free follow
    the path (the turn nearest the previous point's joints), so the path never flips. A point
    the robot cannot reach costs that point only: NaN joints, the configuration it was asked
    for (None if none was known yet) and the reason in ``failed[i]`` ("" for a reached point);
    the path goes on from the previous point.
    """
    qs, configs, failed = [], [], []
    previous: Configuration | None = None
    q_prev = np.asarray(q_home, dtype=float)
    for i, T in enumerate(T_base_flange):
        want = wanted[i] if wanted[i] is not None else (previous.branch() if previous else None)
        try:
            if want is None:
                q = ik_near_home(robot, T, q_prev, f"point {names[i]!r}")
            else:
                q = ik_in_configuration(robot, T, want, q_prev, f"point {names[i]!r}")
        except KinematicsError as exc:
            qs.append(np.full_like(q_prev, np.nan))
            configs.append(want)
            failed.append(str(exc))
            continue
        previous = configuration_of(robot, q)
        qs.append(q)
        configs.append(previous)
        failed.append("")
        q_prev = q
    return np.array(qs), tuple(configs), tuple(failed)
