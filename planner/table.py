"""The planner's output: one correction table per application program and run.

A :class:`CorrectionTable` holds one :class:`CorrectionRow` per path point of the program,
in path order. Corrections are 6-vectors ``[x, y, z, rx, ry, rz]`` (m, rad) in the axes of
the table's ``frame`` (``"wobj"``: the work object, ``"base"``: the robot base), the rotation
taken about the point itself (:func:`pathcorr.geometry.apply_correction`). Conversion to
mm, degrees and the vendor's pose forms happens only in :meth:`CorrectionTable.vendor_rows`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pathcorr.errors import PlanningError, unknown_choice
from pathcorr.geometry import (
    apply_correction,
    correction_pose,
    correction_to_mm_deg,
    pose_to_abb,
    pose_to_kuka,
)

STATUSES = ("ok", "clipped", "rejected", "flagged", "predicted", "unavailable")
"""Row statuses, in the order and meaning of the protocol's ``CorrectionStatus`` (docs/protocol.md)."""

LIMITS = ("", "translation", "rotation", "dof", "rate", "reach", "joint_limit", "singularity",
          "configuration")
"""What bounded a row's correction ("" = nothing): the translation ball, a translational
DOF bound ("dof"), the rotation ball or a rotational DOF bound ("rotation"), the rate limit,
or a kinematic rule (:mod:`planner.feasibility`). ``clipped_by`` is in rad (rotation
taken off) for "rotation" and in m (translation taken off) for all others."""

APPLIED = ("ok", "clipped", "predicted")
"""Statuses whose correction the robot applies."""
_STATUS_SET, _LIMIT_SET = frozenset(STATUSES), frozenset(LIMITS)


@dataclass(frozen=True, eq=False)
class CorrectionRow:
    """The correction of one path point.

    Attributes:
        name: path point name.
        index: 0-based index of the point in its program.
        status: one of :data:`STATUSES`.
        correction: (6,) m, rad in the table frame's axes, about the point; zeros when
            rejected or unavailable (and when flagged under ``on_reject = "nominal"``).
        sigma: m, predicted 1-sigma of the corrected position (largest principal axis of
            the translation covariance, including the robot's accuracy prior); kept on
            flagged rows (it is why they are flagged), 0 on rejected and unavailable rows.
        limit: one of :data:`LIMITS`.
        clipped_by: how much the limit took off: rad for "rotation", m otherwise; 0 if none.
        held: True when the row is the previous run's row, held under ``on_reject =
            "last_good"`` (its status and correction are that run's; its sigma adds the
            variation between work objects, :mod:`planner.hold`).
    """

    name: str
    index: int
    status: str
    correction: np.ndarray
    sigma: float
    limit: str = ""
    clipped_by: float = 0.0
    held: bool = False

    def __post_init__(self) -> None:
        if self.status not in _STATUS_SET:
            raise PlanningError(f"row {self.name!r}: " + unknown_choice("status", self.status, STATUSES))
        if self.limit not in _LIMIT_SET:
            raise PlanningError(f"row {self.name!r}: " + unknown_choice("limit", self.limit, LIMITS[1:]))
        c = np.array(self.correction, dtype=float)
        if c.shape != (6,) or not math.isfinite(c @ c):
            raise PlanningError(f"row {self.name!r}: correction must be 6 finite values, got {c!r}")
        c.flags.writeable = False
        object.__setattr__(self, "correction", c)

    @classmethod
    def many(cls, names: tuple[str, ...], status: list[str], correction: np.ndarray, sigma: list[float],
             limit: list[str], clipped_by: list[float]) -> list[CorrectionRow]:
        """Rows 0..n-1 of a table at once: the checks of one row, made for all together (the
        same errors), and the corrections (n, 6) as read-only views of one copy."""
        c = np.array(correction, dtype=float).reshape(-1, 6)
        n = len(names)
        if not (len(status) == len(sigma) == len(limit) == len(clipped_by) == c.shape[0] == n):
            raise PlanningError(f"rows: {n} names for {len(status)} statuses, {c.shape[0]} corrections")
        bad = (set(status) - _STATUS_SET, set(limit) - _LIMIT_SET, not np.all(np.isfinite(c)))
        if any(bad):  # the first bad row says what is wrong, as one row alone would
            for i in range(n):
                cls(names[i], i, status[i], c[i], sigma[i], limit[i], clipped_by[i])
        c.flags.writeable = False
        new, set_ = object.__new__, object.__setattr__
        out = [new(cls) for _ in range(n)]
        for i, (row, name, st, ci, si, li, a) in enumerate(zip(out, names, status, c, sigma, limit,
                                                                clipped_by, strict=True)):
            set_(row, "__dict__", {"name": name, "index": i, "status": st, "correction": ci, "sigma": si,
                                   "limit": li, "clipped_by": a, "held": False})
        return out

    def _key(self) -> tuple:
        return (self.name, self.index, self.status, self.correction.tobytes(), self.sigma, self.limit,
                self.clipped_by, self.held)

    def __eq__(self, other: object) -> bool:
        """Rows are equal when every field is (the correction element by element)."""
        return self._key() == other._key() if isinstance(other, CorrectionRow) else NotImplemented

    def __hash__(self) -> int:
        """Hash of all fields."""
        return hash(self._key())


@dataclass(frozen=True)
class CorrectionTable:
    """The corrections of one application program for one run.

    Attributes:
        robot, program: names as in the cell.
        frame: "wobj" or "base": the axes of every row's correction.
        vendor: "kuka", "abb" or "generic": the form :meth:`vendor_rows` adds.
        rows: one row per path point, in path order.
        solve_time: s, wall time of planning this table.
        T_frame_tcp: (n, 4, 4) nominal TCP pose of each point in the table frame (for the
            corrected poses of :meth:`vendor_rows`); ``None`` leaves those out.
    """

    robot: str
    program: str
    frame: str
    vendor: str
    rows: tuple[CorrectionRow, ...]
    solve_time: float
    T_frame_tcp: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.T_frame_tcp is not None and np.shape(self.T_frame_tcp) != (len(self.rows), 4, 4):
            raise PlanningError(f"table {self.program!r}: T_frame_tcp must be ({len(self.rows)}, 4, 4), "
                                f"got {np.shape(self.T_frame_tcp)}")

    @property
    def corrections(self) -> np.ndarray:
        """(n, 6) m, rad: every row's correction."""
        return np.array([r.correction for r in self.rows]).reshape(-1, 6)

    @property
    def statuses(self) -> tuple[str, ...]:
        """Every row's status."""
        return tuple(r.status for r in self.rows)

    def vendor_rows(self) -> list[dict]:
        """Rows as robot programmers read them: mm, degrees and the vendor's pose form.

        Every dict has ``point``, ``index``, ``status``, ``limit``, ``held``, ``correction_mm_deg``
        ``[dX, dY, dZ, dRX, dRY, dRZ]``, ``sigma_mm`` and ``clipped_by`` with its unit in
        ``clipped_by_unit`` ("mm" or "deg"). KUKA adds ``correction_kuka`` (the correction as
        a frame ``[X, Y, Z, A, B, C]``: its translation and the A, B, C of its rotation) and
        ``pose_kuka`` (the corrected pose); ABB adds ``correction_abb`` and ``pose_abb``
        ``[x, y, z, q1, q2, q3, q4]``. The poses need :attr:`T_frame_tcp`.
        """
        out = []
        for row in self.rows:
            rotational = row.limit == "rotation"
            d = {
                "point": row.name,
                "index": row.index,
                "status": row.status,
                "limit": row.limit,
                "held": row.held,
                "correction_mm_deg": correction_to_mm_deg(row.correction).tolist(),
                "sigma_mm": row.sigma * 1e3,
                "clipped_by": float(np.degrees(row.clipped_by) if rotational else row.clipped_by * 1e3),
                "clipped_by_unit": "deg" if rotational else "mm",
            }
            T_corr = correction_pose(row.correction)
            T_pose = None if self.T_frame_tcp is None else apply_correction(self.T_frame_tcp[row.index],
                                                                            row.correction)
            if self.vendor == "kuka":
                d["correction_kuka"] = pose_to_kuka(T_corr).tolist()
                if T_pose is not None:
                    d["pose_kuka"] = pose_to_kuka(T_pose).tolist()
            elif self.vendor == "abb":
                d["correction_abb"] = pose_to_abb(T_corr).tolist()
                if T_pose is not None:
                    d["pose_abb"] = pose_to_abb(T_pose).tolist()
            out.append(d)
        return out
