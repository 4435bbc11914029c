"""Laser stripe sensor: spec, the cross-section in the laser plane, profile simulation.

Sensor frame: the laser plane is the y-z plane, the laser emitter sits at the origin and z
is the optical axis pointing away from the sensor. The camera sits in the laser plane at
``(y, z) = (camera_baseline, 0)``. A profile is a float array (n, 2) of [y, z] in m in the
sensor frame, one row per ray of the fan ordered by fan angle (by y), NaN rows for points
the sensor did not deliver.

Poses ``T_sensor_feature`` (4, 4) map feature-frame points into the sensor frame (see
:mod:`pathcorr.sensor.sections` for the feature frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from pathcorr.errors import SensorError
from pathcorr.sensor.sections import Section

_CHUNK = 64
"""Poses cast per vectorised block in :func:`simulate_profiles` (bounds memory)."""


@dataclass(frozen=True)
class SensorSpec:
    """A laser stripe sensor (SI units).

    ``fov_width`` (m) is the width of the fan at ``standoff_mid``; the measuring range is
    ``standoff_min..standoff_max`` (m, along z); ``n_points`` rays per profile, evenly spaced
    in y at ``standoff_mid``; ``noise_sigma`` (m) Gaussian range noise along the ray;
    ``dropout_fraction`` of points lost at random; ``outlier_fraction`` of points displaced
    along their ray by up to ``outlier_range`` (m, uniform: spatter, reflections);
    ``camera_baseline`` (m) the camera's y in the laser plane (occlusion).
    """

    fov_width: float = 0.04
    standoff_min: float = 0.08
    standoff_max: float = 0.12
    n_points: int = 2048
    noise_sigma: float = 2e-5
    dropout_fraction: float = 0.0
    outlier_fraction: float = 0.0
    outlier_range: float = 0.005
    camera_baseline: float = 0.035

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise SensorError(f"SensorSpec.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise SensorError(f"SensorSpec.{f.name} must be finite, got {value!r}")
        if self.fov_width <= 0.0:
            raise SensorError(f"SensorSpec.fov_width must be > 0 m, got {self.fov_width}")
        if not 0.0 < self.standoff_min < self.standoff_max:
            raise SensorError(
                "SensorSpec needs 0 < standoff_min < standoff_max, got "
                f"{self.standoff_min}, {self.standoff_max}")
        if int(self.n_points) != self.n_points or self.n_points < 2:
            raise SensorError(f"SensorSpec.n_points must be an integer >= 2, got {self.n_points}")
        for name in ("noise_sigma", "outlier_range"):
            if getattr(self, name) < 0.0:
                raise SensorError(f"SensorSpec.{name} must be >= 0 m, got {getattr(self, name)}")
        for name in ("dropout_fraction", "outlier_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise SensorError(
                    f"SensorSpec.{name} must lie in [0, 1], got {getattr(self, name)}")

    @property
    def standoff_mid(self) -> float:
        """Middle of the measuring range (m): where ``fov_width`` is defined."""
        return 0.5 * (self.standoff_min + self.standoff_max)


def ray_directions(spec: SensorSpec) -> np.ndarray:
    """Unit directions (n, 2) [y, z] of the fan's rays, ordered by y."""
    y = np.linspace(-0.5 * spec.fov_width, 0.5 * spec.fov_width, int(spec.n_points))
    d = np.stack([y, np.full_like(y, spec.standoff_mid)], axis=1)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _poses(T_sensor_feature: np.ndarray, batched: bool) -> np.ndarray:
    T = np.asarray(T_sensor_feature, dtype=float)
    want = "(N, 4, 4)" if batched else "(4, 4)"
    if T.ndim != (3 if batched else 2) or T.shape[-2:] != (4, 4):
        raise SensorError(f"T_sensor_feature must have shape {want}, got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise SensorError("T_sensor_feature must be finite")
    T = T.reshape(-1, 4, 4)
    R = T[:, :3, :3]
    if np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max(initial=0.0) > 1e-6:
        raise SensorError("T_sensor_feature must hold a rotation (orthonormal 3x3 block)")
    if np.abs(R[:, 0, 0]).min(initial=1.0) < 1e-6:
        raise SensorError("the seam (feature x) lies in the laser plane: no cross-section")
    return T


def _in_laser_plane(T: np.ndarray, points_f: np.ndarray) -> np.ndarray:
    """[y, z] (N, k, 2) in the sensor frame where the feature-frame lines through
    ``(x, y, z) = (s, points_f[j])`` (varying s: lines along the seam) cross ``x_s = 0``."""
    R, t = T[:, :3, :3], T[:, :3, 3]
    offset = R[:, 0, 1, None] * points_f[:, 0] + R[:, 0, 2, None] * points_f[:, 1] + t[:, 0, None]
    s = -offset / R[:, 0, 0, None]
    p_f = np.stack([s, np.broadcast_to(points_f[:, 0], s.shape),
                    np.broadcast_to(points_f[:, 1], s.shape)], axis=-1)
    p_s = np.einsum("nij,nkj->nki", R, p_f) + t[:, None, :]
    return p_s[..., 1:]


def laser_polyline(T_sensor_feature: np.ndarray, section: Section) -> np.ndarray:
    """The section as the laser plane cuts it: (k, 2) [y, z] in m, sensor frame.

    Each vertex is where its extrusion line (along the seam) crosses the laser plane, so the
    result is exact for oblique cuts. Raises :class:`SensorError` for a bad pose.
    """
    return _in_laser_plane(_poses(T_sensor_feature, False), section.polyline)[0]


def _fold_angle(dy: np.ndarray, dz: np.ndarray) -> np.ndarray:
    """Angle atan2(dz, dy) of a line direction folded into (-pi/2, pi/2]."""
    flip = (dy < 0.0) | ((dy == 0.0) & (dz < 0.0))
    return np.arctan2(np.where(flip, -dz, dz), np.where(flip, -dy, dy))


def _true_features(T: np.ndarray) -> np.ndarray:
    pivot = _in_laser_plane(T, np.zeros((1, 2)))[:, 0, :]
    n = T[:, :3, 2]  # reference-surface normal (feature z) in the sensor frame
    angle = _fold_angle(n[:, 2], -n[:, 1])
    return np.concatenate([pivot, angle[:, None]], axis=1)


def true_features(T_sensor_feature: np.ndarray, section: Section) -> np.ndarray:
    """Ground-truth feature values (3,) = (y, z, angle) for a pose, sensor frame.

    (y, z) (m) is where the feature line (the feature frame's x axis) crosses the laser
    plane; the angle (rad, in (-pi/2, pi/2]) is that of the base / reference surface
    (feature z = const planes, all parallel in every kind) as cut by the laser plane.
    ``section`` fixes the kind; the values depend on the pose alone.
    """
    del section  # every kind puts its feature at the origin and its surfaces normal to z
    return _true_features(_poses(T_sensor_feature, False))[0]


def _cross(ay, az, by, bz):
    return ay * bz - az * by


def _cast(poly: np.ndarray, d: np.ndarray, camera_y: float) -> np.ndarray:
    """Ranges (N, n) along the unit rays ``d`` (n, 2) to the first hit on the polylines
    ``poly`` (N, k, 2), NaN where a ray hits nothing or the camera cannot see the hit."""
    a = poly[:, None, :-1, :]  # (N, 1, k-1, 2)
    e = poly[:, None, 1:, :] - a
    dy, dz = d[None, :, None, 0], d[None, :, None, 1]
    den = _cross(dy, dz, e[..., 0], e[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _cross(a[..., 0], a[..., 1], e[..., 0], e[..., 1]) / den
        s = _cross(a[..., 0], a[..., 1], dy, dz) / den
    tol = 1e-12
    hit = (np.abs(den) > 1e-15) & (t > 0.0) & (s >= -tol) & (s <= 1.0 + tol)
    t = np.where(hit, t, np.inf)
    seg = np.argmin(t, axis=2)
    rng = np.take_along_axis(t, seg[..., None], axis=2)[..., 0]
    rng[~np.isfinite(rng)] = np.nan
    p = rng[..., None] * d[None]  # (N, n, 2) laser hits
    # The camera sees the lit side of the hit segment only.
    a_hit = np.take_along_axis(poly[:, :-1, :], seg[..., None].repeat(2, axis=2), axis=1)
    e_hit = np.take_along_axis(poly[:, 1:, :], seg[..., None].repeat(2, axis=2), axis=1) - a_hit
    side_laser = _cross(e_hit[..., 0], e_hit[..., 1], -a_hit[..., 0], -a_hit[..., 1])
    side_cam = _cross(e_hit[..., 0], e_hit[..., 1], camera_y - a_hit[..., 0], -a_hit[..., 1])
    visible = side_laser * side_cam > 0.0
    # ... and no segment may block the sight line camera -> hit.
    c = np.array([camera_y, 0.0])
    v = p[:, :, None, :] - c  # (N, n, 1, 2)
    ca = a - c
    with np.errstate(divide="ignore", invalid="ignore"):
        den_c = _cross(v[..., 0], v[..., 1], e[..., 0], e[..., 1])
        u = _cross(ca[..., 0], ca[..., 1], e[..., 0], e[..., 1]) / den_c
        s_c = _cross(ca[..., 0], ca[..., 1], v[..., 0], v[..., 1]) / den_c
    blocked = ((np.abs(den_c) > 1e-15) & (u > tol) & (u < 1.0 - 1e-9)
               & (s_c >= -tol) & (s_c <= 1.0 + tol)).any(axis=2)
    rng[~visible | blocked] = np.nan
    return rng


def simulate_profiles(T_sensor_feature: np.ndarray, section: Section, spec: SensorSpec,
                      rng: np.random.Generator) -> np.ndarray:
    """Simulated profiles (N, n, 2) for poses (N, 4, 4); randomness from ``rng`` only.

    Casts the fan, keeps the first hit the camera can see, adds Gaussian range noise along
    the ray, outliers (range displaced by up to ``outlier_range``), dropouts, and loses
    points whose measured z lies outside the measuring range (NaN rows). With all noise
    fields zero the points lie exactly on the surface.
    """
    T = _poses(T_sensor_feature, True)
    d = ray_directions(spec)
    n = d.shape[0]
    out = np.empty((T.shape[0], n, 2))
    for lo in range(0, T.shape[0], _CHUNK):
        block = T[lo:lo + _CHUNK]
        ranges = _cast(_in_laser_plane(block, section.polyline), d, spec.camera_baseline)
        shape = ranges.shape
        ranges = ranges + spec.noise_sigma * rng.standard_normal(shape)
        outlier = rng.random(shape) < spec.outlier_fraction
        ranges += np.where(outlier, rng.uniform(-spec.outlier_range, spec.outlier_range, shape),
                           0.0)
        ranges[rng.random(shape) < spec.dropout_fraction] = np.nan
        p = ranges[..., None] * d
        z = p[..., 1]
        with np.errstate(invalid="ignore"):
            p[(z < spec.standoff_min) | (z > spec.standoff_max)] = np.nan
        out[lo:lo + _CHUNK] = p
    return out


def simulate_profile(T_sensor_feature: np.ndarray, section: Section, spec: SensorSpec,
                     rng: np.random.Generator) -> np.ndarray:
    """Simulated profile (n, 2) for one pose (4, 4); see :func:`simulate_profiles`."""
    return simulate_profiles(_poses(T_sensor_feature, False), section, spec, rng)[0]
