"""LIN motion through program points with fly-by (approximate positioning) zones.

A measurement program moves LIN from point to point. With a zone radius ``r_i > 0`` the
robot does not reach point ``i``: it leaves the line ``r_i`` before the point and joins
the next line ``r_i`` after it, along a parabola (quadratic Bezier with the point as its
control point; paper section 4: "line sections connected with parabolas"). The sensor
trigger fires at the middle of the parabola (``u = 0.5``), where the robot is closest to
the point: at most ``r_i / 2`` away. Orientation blends the same way, on rotation vectors
relative to the point's orientation. The first and last points are reached exactly.

Timing: constant programmed speed along the path (the speed of the point approached),
acceleration ``ACCEL`` at start and end; in stop-and-go mode every segment starts and
ends at rest and the robot settles ``SETTLE`` s at each point before the trigger.
All poses are 4x4 in one frame (the nominal work-object frame), positions in m.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pathcorr.geometry import exp_so3, log_so3, make_pose

ACCEL = 2.0
"""Path acceleration at start and stop, m/s^2."""
SETTLE = 0.05
"""Settling time at an exact stop before the trigger, s."""

_GL_U, _GL_W = np.polynomial.legendre.leggauss(8)


@dataclass(frozen=True)
class Blend:
    """The parabola around one point: entry ``E``, the point ``P``, exit ``X`` (3,) each."""

    E: np.ndarray
    P: np.ndarray
    X: np.ndarray

    def position(self, u: float) -> np.ndarray:
        """Position (3,) at parameter ``u`` in [0, 1]."""
        return (1 - u) ** 2 * self.E + 2 * u * (1 - u) * self.P + u**2 * self.X

    def speed(self, u: float | np.ndarray) -> np.ndarray:
        """|dB/du| at ``u`` (scalar or (k,)), m per unit of u."""
        u = np.asarray(u, dtype=float)[..., None]
        d = 2 * (1 - u) * (self.P - self.E) + 2 * u * (self.X - self.P)
        return np.sqrt(np.sum(d * d, axis=-1))

    def length(self, u0: float, u1: float) -> float:
        """Arclength (m) from ``u0`` to ``u1`` (signed), by Gauss-Legendre quadrature."""
        mid, half = 0.5 * (u0 + u1), 0.5 * (u1 - u0)
        return float(half * (_GL_W @ self.speed(mid + half * _GL_U)))

    def parameter_at(self, ds: float) -> float:
        """Parameter ``u`` at signed arclength ``ds`` from the middle (``u = 0.5``); unclipped."""
        u = 0.5
        for _ in range(20):
            err = self.length(0.5, u) - ds
            if abs(err) < 1e-13:
                break
            u -= err / max(float(self.speed(u)), 1e-12)
        return u


@dataclass(frozen=True)
class FlyByPath:
    """A LIN path through ``T_points`` (n, 4, 4) with zone radii ``zones`` (n,) m."""

    T_points: np.ndarray
    zones: np.ndarray
    speeds: np.ndarray

    @cached_property
    def blends(self) -> list[Blend | None]:
        """The blend of each point (``None`` where the robot passes exactly)."""
        p = self.T_points[:, :3, 3]
        out: list[Blend | None] = [None]
        for i in range(1, len(p) - 1):
            back, fwd = p[i - 1] - p[i], p[i + 1] - p[i]
            r = min(self.zones[i], 0.5 * np.linalg.norm(back), 0.5 * np.linalg.norm(fwd))
            if r <= 0.0:
                out.append(None)
                continue
            back, fwd = back / np.linalg.norm(back), fwd / np.linalg.norm(fwd)
            out.append(Blend(p[i] + r * back, p[i], p[i] + r * fwd))
        return [*out, None] if len(p) > 1 else out

    def _orientation(self, i: int, position: np.ndarray, blend: Blend | None, u: float | None) -> np.ndarray:
        """Orientation near point ``i``: blended on the parabola, slerped on the lines."""
        R = self.T_points[:, :3, :3]
        if blend is None or u is None:
            return R[i]
        rv_e = log_so3(self._line_rotation(i - 1, i, blend.E) @ R[i].T)
        rv_x = log_so3(self._line_rotation(i, i + 1, blend.X) @ R[i].T)
        return exp_so3((1 - u) ** 2 * rv_e + u**2 * rv_x) @ R[i]

    def _line_rotation(self, a: int, b: int, position: np.ndarray) -> np.ndarray:
        """Orientation on the line from point ``a`` to ``b`` at ``position`` (slerp by fraction)."""
        pa, pb = self.T_points[a, :3, 3], self.T_points[b, :3, 3]
        f = float(np.clip((position - pa) @ (pb - pa) / ((pb - pa) @ (pb - pa)), 0.0, 1.0))
        Ra, Rb = self.T_points[a, :3, :3], self.T_points[b, :3, :3]
        return exp_so3(f * log_so3(Rb @ Ra.T)) @ Ra

    def pose_near(self, i: int, ds: float) -> np.ndarray:
        """Pose (4, 4) at signed arclength ``ds`` (m) from the trigger point of point ``i``.

        The trigger point is the middle of point ``i``'s parabola, or the point itself
        where there is none; ``ds`` beyond the parabola continues on the adjacent line.
        """
        blend = self.blends[i]
        p = self.T_points[:, :3, 3]
        if blend is None:
            j = i + 1 if ds >= 0 and i + 1 < len(p) else i - 1
            if ds == 0.0 or j < 0:
                return self.T_points[i].copy()
            d = (p[j] - p[i]) / np.linalg.norm(p[j] - p[i])
            pos = p[i] + abs(ds) * d
            a, b = (i, j) if j > i else (j, i)
            return make_pose(self._line_rotation(a, b, pos), pos)
        u = blend.parameter_at(ds)
        if 0.0 <= u <= 1.0:
            pos = blend.position(u)
            return make_pose(self._orientation(i, pos, blend, u), pos)
        end, nxt = (blend.X, i + 1) if u > 1.0 else (blend.E, i - 1)
        rest = abs(ds) - abs(blend.length(0.5, 1.0 if u > 1.0 else 0.0))
        d = (p[nxt] - p[i]) / np.linalg.norm(p[nxt] - p[i])
        pos = end + rest * d
        a, b = (i, nxt) if nxt > i else (nxt, i)
        return make_pose(self._line_rotation(a, b, pos), pos)

    def trigger_poses(self) -> np.ndarray:
        """Poses (n, 4, 4) where the trigger of each point fires (``ds = 0``)."""
        return np.stack([self.pose_near(i, 0.0) for i in range(len(self.T_points))])

    def segment_lengths(self) -> np.ndarray:
        """Path length (n - 1,) m actually travelled between consecutive trigger points."""
        p = self.T_points[:, :3, 3]
        blends = self.blends
        out = []
        for i in range(len(p) - 1):
            a, b = blends[i], blends[i + 1]
            line = np.linalg.norm(p[i + 1] - p[i])
            start = 0.0 if a is None else a.length(0.5, 1.0) - np.linalg.norm(a.X - a.P)
            end = 0.0 if b is None else b.length(0.0, 0.5) - np.linalg.norm(b.E - b.P)
            out.append(line + start + end)
        return np.array(out)

    def trigger_times(self) -> np.ndarray:
        """Time (n,) s at which each trigger fires, fly-by, starting at rest at point 0."""
        lengths = self.segment_lengths()
        v = self.speeds[1:]
        t = np.concatenate([[0.0], np.cumsum(lengths / v)])
        return t + 0.5 * self.speeds[1] / ACCEL * (t > 0)

    def flyby_time(self) -> float:
        """Motion time (s) of the whole program with fly-by, start and stop at rest."""
        return float(self.trigger_times()[-1] + 0.5 * self.speeds[-1] / ACCEL)

    def stop_and_go_times(self) -> np.ndarray:
        """Trigger times (n,) s with an exact stop and settling at every point."""
        p = self.T_points[:, :3, 3]
        seg = []
        for i in range(len(p) - 1):
            length, v = float(np.linalg.norm(p[i + 1] - p[i])), float(self.speeds[i + 1])
            seg.append(length / v + v / ACCEL if length > v * v / ACCEL else 2.0 * np.sqrt(length / ACCEL))
        return np.cumsum(np.concatenate([[0.0], seg])) + SETTLE * np.arange(1, len(p) + 1)

    def stop_and_go_time(self) -> float:
        """Motion time (s) of the whole program with an exact stop at every point."""
        return float(self.stop_and_go_times()[-1])
