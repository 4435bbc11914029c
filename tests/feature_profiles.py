"""An independent generator of laser profiles for every feature kind (not the simulator).

Sections are drawn in a local frame (y along the profile, z towards the sensor, the base or
plate-top surface along y) with their own random geometry, then turned by the base angle and
placed in the sensor frame (emitter at the origin, z along the optical axis, away from the
sensor). The surfaces are not parallel prisms:

- ``step`` / ``lap``: the upper surface tilted against the base by up to +-5 deg, a flank
  leaning up to +-30 deg from the upper surface's normal (under the upper surface: hidden;
  outwards: visible unless the camera cannot see it), heights 0.5-5 mm; a lap has a gap of
  0-1 mm under the sheet edge in half the profiles;
- ``fillet``: a wall of 3-8 mm thickness at 85-95 deg to the base plate, whose back meets
  the base plate again (a T-joint's second inside corner), seen from its open side (base
  tilted 10-35 deg towards the sensor), edge-on or from the back (up to 40 deg: beyond 45
  deg the back corner's profile is the mirror image of a regular view, which no extractor
  can tell apart); ``base_side`` is the side the base plate lies on in the profile;
- ``vgroove``: bevels of independent angles (25-35 deg from the plates' normal), depths
  0.5-5 mm, root gaps 0-2 mm with root faces 0-2 mm and a backing, a height mismatch of the
  plates (hi-lo) up to +-0.5 mm.

Rays fan out from the emitter (evenly spaced at the nominal standoff); a point is kept where
the first hit faces the laser and the camera (in the laser plane at ``(camera_y, 0)``; for a
fillet on its open side) sees it unobstructed; then range noise along the ray, outliers (2 %,
+-5 mm along the ray), a burst of outliers near the feature point in a third of the profiles,
dropouts (5 %) and, in a third of the profiles, a block of 0.1-1.5 mm of lost rays within 2 mm
of the feature point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

KINDS = ("step", "lap", "fillet", "vgroove")
CAMERA_Y = 0.035
"""Camera position in the laser plane (m), as the project's sensors."""


@dataclass(frozen=True)
class Sensor:
    """Rays: ``n_points`` over ``fov`` (m) at ``standoff`` (m)."""

    n_points: int
    fov: float
    standoff: float = 0.1


SENSORS = {2048: Sensor(2048, 0.04), 640: Sensor(640, 0.025)}


def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _mirror(poly: np.ndarray) -> np.ndarray:
    """The section mirrored in y (vertex order reversed, so the material stays below)."""
    return (poly * [-1.0, 1.0])[::-1]


def _step(rng, lap: bool):
    """Local polyline (upper surface on +y) and the local feature point; base along y."""
    e = 0.05
    tau = math.radians(rng.uniform(-5.0, 5.0))
    lean = math.radians(rng.uniform(-30.0, 30.0))
    height = rng.uniform(0.5e-3, 5e-3)
    along = np.array([math.cos(tau), math.sin(tau)])
    down = _rot(tau + lean) @ [0.0, -1.0]  # lean > 0 turns the flank out from under the sheet
    corner = np.zeros(2)
    if not lap or rng.random() < 0.5:
        foot = corner + down * height / math.cos(lean)
        base_z = foot[1]
        poly = [corner + e * along, corner, foot, [-e, base_z]]
    else:
        gap = rng.uniform(1e-4, 1e-3)
        foot = corner + down * height / math.cos(lean)
        under = foot + 5e-4 * along
        base_z = min(foot[1], under[1]) - gap
        poly = [corner + e * along, corner, foot, under, [under[0], base_z], [-e, base_z]]
    return np.array(poly[::-1]), corner


def _fillet(rng):
    """Local polyline (base plate on +y of the root, wall rising on its -y side)."""
    e = 0.05
    alpha = math.radians(rng.uniform(85.0, 95.0))  # interior angle base - wall
    thick = rng.uniform(3e-3, 8e-3)
    wall_h = rng.uniform(8e-3, 25e-3)
    u = np.array([math.cos(alpha), math.sin(alpha)])
    n_in = np.array([math.sin(alpha), -math.cos(alpha)])  # wall face normal, towards the base
    top_in = wall_h * u
    top_out = top_in - thick * n_in
    back = -thick * n_in
    back = back - u * back[1] / u[1]
    poly = [[-e, 0.0], back, top_out, top_in, [0.0, 0.0], [e, 0.0]]
    return np.array(poly), np.zeros(2)


def _vgroove(rng):
    """Local polyline (plate tops at z = 0 and hi-lo) and the apex of the two bevel lines."""
    e = 0.05
    depth = rng.uniform(0.5e-3, 5e-3)
    bl, br = (math.radians(rng.uniform(25.0, 35.0)) for _ in range(2))
    g2 = 0.5 * rng.uniform(0.0, 2e-3) if rng.random() < 0.7 else 0.0
    face = rng.uniform(0.0, 2e-3)
    hilo = rng.uniform(-5e-4, 5e-4) if rng.random() < 0.5 else 0.0
    lb = np.array([-g2, -depth])  # bevel bottoms
    rb = np.array([g2, -depth + hilo])
    lt = np.array([-g2 - depth * math.tan(bl), 0.0])
    rt = np.array([g2 + depth * math.tan(br), hilo])
    if g2 == 0.0:
        poly = [[-e, 0.0], lt, lb, rb, rt, [e, hilo]]
    else:
        poly = [[-e, 0.0], lt, lb, lb - [0.0, face], rb - [0.0, face], rb, rt, [e, hilo]]
    d1 = lb - lt
    d2 = rb - rt
    t = np.linalg.solve(np.column_stack([d1, -d2]), rt - lt)[0]
    return np.array(poly), lt + t * d1


def _section(kind, rng):
    """(sensor polyline, feature point, base angle rad, base side in profile y or 0)."""
    side = 1.0 if rng.random() < 0.5 else -1.0
    if kind in ("step", "lap"):
        poly, point = _step(rng, kind == "lap")
        theta = math.radians(rng.uniform(-20.0, 20.0))
    elif kind == "fillet":
        poly, point = _fillet(rng)
        view = rng.random()  # open side (most), edge-on, from the back
        tilt = rng.uniform(10.0, 35.0) if view < 0.8 else rng.uniform(-40.0, 10.0)
        theta = -math.radians(tilt)
    else:
        poly, point = _vgroove(rng)
        theta = math.radians(rng.uniform(-20.0, 20.0))
    if side < 0.0:
        poly, point, theta = _mirror(poly), point * [-1.0, 1.0], -theta
    to_sensor = _rot(theta) @ np.diag([1.0, -1.0])  # local z (towards the sensor) is sensor -z
    return poly @ to_sensor.T, to_sensor @ point, theta, side


def _first_hits(poly, dirs):
    """Ray parameter (m) and segment index of each ray's first hit (inf, -1 where none)."""
    a = poly[:-1]
    e = poly[1:] - a
    det = dirs[:, None, 1] * e[None, :, 0] - dirs[:, None, 0] * e[None, :, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (a[None, :, 1] * e[None, :, 0] - a[None, :, 0] * e[None, :, 1]) / det
        u = (dirs[:, None, 0] * a[None, :, 1] - dirs[:, None, 1] * a[None, :, 0]) / det
    hit = (np.abs(det) > 1e-15) & (u >= 0.0) & (u <= 1.0) & (t > 0.0)
    t = np.where(hit, t, np.inf)
    seg = np.argmin(t, axis=1)
    best = t[np.arange(len(dirs)), seg]
    return best, np.where(np.isfinite(best), seg, -1)


def _blocked(poly, points, seg, camera):
    """(n,) bool: the sight line point -> camera crosses a segment other than the point's own."""
    a = poly[:-1]
    e = poly[1:] - a
    v = camera - points  # (n, 2)
    det = v[:, None, 0] * e[None, :, 1] - v[:, None, 1] * e[None, :, 0]
    d = a[None, :, :] - points[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (d[..., 0] * e[None, :, 1] - d[..., 1] * e[None, :, 0]) / det
        u = (d[..., 0] * v[:, None, 1] - d[..., 1] * v[:, None, 0]) / det
    cross = (np.abs(det) > 1e-18) & (s > 1e-9) & (s < 1.0) & (u >= 0.0) & (u <= 1.0)
    cross[np.arange(len(points)), seg] = False
    return cross.any(axis=1)


def _visible_hits_numpy(poly, dirs, camera):
    """Ray parameter (m) of each ray's first hit and whether the hit is kept: it faces the
    laser and the camera, and the sight line to the camera is clear (numpy reference of
    :func:`_visible_hits`)."""
    t, seg = _first_hits(poly, dirs)
    valid = seg >= 0
    p = dirs * np.where(valid, t, 0.0)[:, None]
    e = poly[1:] - poly[:-1]
    normal = np.column_stack([e[:, 1], -e[:, 0]])[np.maximum(seg, 0)]  # towards the sensor
    valid &= np.einsum("ij,ij->i", dirs, normal) < 0.0
    valid &= np.einsum("ij,ij->i", camera - p, normal) > 0.0
    valid &= ~_blocked(poly, p, np.maximum(seg, 0), camera)
    return t, valid


@njit(cache=True)
def _visible_hits(poly, dirs, camera):
    """:func:`_visible_hits_numpy` compiled, one loop per ray (about 20 times faster)."""
    n = dirs.shape[0]
    k = poly.shape[0] - 1
    t_out = np.full(n, np.inf)
    valid = np.zeros(n, dtype=np.bool_)
    for r in range(n):
        d0 = dirs[r, 0]
        d1 = dirs[r, 1]
        best = np.inf
        seg = -1
        for s in range(k):
            a0 = poly[s, 0]
            a1 = poly[s, 1]
            e0 = poly[s + 1, 0] - a0
            e1 = poly[s + 1, 1] - a1
            det = d1 * e0 - d0 * e1
            if abs(det) > 1e-15:
                t = (a1 * e0 - a0 * e1) / det
                u = (d0 * a1 - d1 * a0) / det
                if 0.0 <= u <= 1.0 and t > 0.0 and t < best:
                    best = t
                    seg = s
        t_out[r] = best
        if seg < 0:
            continue
        p0 = d0 * best
        p1 = d1 * best
        n0 = poly[seg + 1, 1] - poly[seg, 1]  # normal towards the sensor
        n1 = -(poly[seg + 1, 0] - poly[seg, 0])
        v0 = camera[0] - p0
        v1 = camera[1] - p1
        if not (d0 * n0 + d1 * n1 < 0.0 and v0 * n0 + v1 * n1 > 0.0):
            continue
        clear = True
        for s in range(k):
            if s == seg:
                continue
            e0 = poly[s + 1, 0] - poly[s, 0]
            e1 = poly[s + 1, 1] - poly[s, 1]
            det = v0 * e1 - v1 * e0
            if abs(det) > 1e-18:
                q0 = poly[s, 0] - p0
                q1 = poly[s, 1] - p1
                sa = (q0 * e1 - q1 * e0) / det
                u = (q0 * v1 - q1 * v0) / det
                if 1e-9 < sa < 1.0 and 0.0 <= u <= 1.0:
                    clear = False
                    break
        valid[r] = clear
    return t_out, valid


def profiles(kind: str, count: int, sensor: Sensor, rng: np.random.Generator, noise: float = 2e-5,
             outliers: float = 0.02, dropouts: float = 0.05, bursts: float = 1 / 3,
             blocks: float = 1 / 3):
    """``count`` profiles (count, n, 2) [y, z] m, their truth (count, 3) [y, z, angle] and
    the base side (count,) (the side of the root the base plate lies on, for ``fillet``).

    ``bursts`` / ``blocks``: the fractions of profiles with a burst of outliers near the
    feature point / a block of lost rays near it."""
    n = sensor.n_points
    out = np.full((count, n, 2), np.nan)
    truth = np.empty((count, 3))
    sides = np.empty(count)
    ys = np.linspace(-sensor.fov / 2, sensor.fov / 2, n)
    dirs = np.column_stack([ys, np.full(n, sensor.standoff)])
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    for k in range(count):
        poly, point, theta, side = _section(kind, rng)
        # a fillet is measured with the camera on its open side (docs/sensor.md)
        camera = np.array([CAMERA_Y * (side if kind == "fillet" else 1.0), 0.0])
        shift = np.array([rng.uniform(-0.25, 0.25) * sensor.fov, sensor.standoff + rng.uniform(-0.01, 0.01)])
        poly = poly + shift
        point = point + shift
        t, valid = _visible_hits(poly, dirs, camera)
        r = t + rng.normal(0.0, noise, n)
        wild = rng.random(n) < outliers
        at = point[0] * sensor.standoff / point[1]  # where the feature point's ray is in ys
        near = np.abs(ys - at) < 1e-3
        if rng.random() < bursts:
            wild |= near & (rng.random(n) < 0.1)
        r = np.where(wild, r + rng.uniform(-5e-3, 5e-3, n), r)
        lost = rng.random(n) < dropouts
        if rng.random() < blocks:
            centre = at + rng.uniform(-2e-3, 2e-3)
            lost |= np.abs(ys - centre) < 0.5 * rng.uniform(1e-4, 1.5e-3)
        keep = valid & ~lost
        out[k, keep] = dirs[keep] * r[keep, None]
        truth[k] = [point[0], point[1], math.atan2(math.sin(theta), math.cos(theta))]
        sides[k] = side
    return out, truth, sides


def silent_errors(values: np.ndarray, ok: np.ndarray, truth: np.ndarray, pivot_bound: float = 1e-4,
                  angle_bound: float = math.radians(0.25)) -> np.ndarray:
    """Indices of the profiles reported ``ok`` whose feature point is more than
    ``pivot_bound`` (m) or whose angle is more than ``angle_bound`` (rad) wrong."""
    pivot = np.linalg.norm(values[:, :2] - truth[:, :2], axis=1)
    angle = np.abs(values[:, 2] - truth[:, 2])
    return np.flatnonzero(ok & ((pivot > pivot_bound) | (angle > angle_bound)))
