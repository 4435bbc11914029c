"""Joint cross-sections in the feature frame.

The feature frame has its origin at the feature point (step pivot, lap pivot, fillet root,
V-groove apex), x along the seam, z the normal of the reference surface pointing towards
the sensor and y = z cross x. A :class:`Section` is a polyline (k, 2) of [y, z] vertices in
metres in that frame's y-z plane; the surface is the polyline extruded along x.

Kinds and their parameters (SI units, every one with a default, see :func:`section_params`):

``step``
    ``height`` (m) of the flank, ``side`` (+1/-1: sign of y on which the upper surface lies),
    ``extent`` (m, half-width of the modelled surfaces). Upper surface ``z = 0``, flank in
    ``y = 0``, lower (base) surface ``z = -height``; the pivot is the upper corner.
``lap``
    ``thickness`` (m) of the upper sheet, ``gap`` (m) between the sheets (0: in contact),
    ``overlap`` (m, how far the gap reaches under the upper sheet), ``side``, ``extent``.
    The pivot is the top corner of the upper sheet's edge; the base surface is the lower
    sheet at ``z = -(thickness + gap)``.
``fillet``
    T-joint inside corner: ``wall_angle`` (rad, interior angle between base plate and wall),
    ``wall_height`` (m, length of the wall face), ``side`` (sign of y on which the base plate
    lies; the wall rises from the root towards that side for angles below 90 deg), ``extent``.
    The root is the corner between base plate ``z = 0`` and wall.
``vgroove``
    Butt joint with a V preparation: ``depth`` (m) of the bevels, ``angle`` (rad, included
    groove angle), ``gap`` (m, root gap), ``root_face`` (m, height of the vertical root faces
    above the backing), ``extent``. The feature point is the apex where the two bevel planes
    meet (the physical root when ``gap = 0``); the plate tops are at ``z = depth +
    gap / (2 tan(angle / 2))``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from pathcorr.errors import SensorError, unknown_choice

SECTION_KINDS: tuple[str, ...] = ("step", "lap", "fillet", "vgroove")
"""The joint cross-sections the simulator and the feature extraction know."""

_DEFAULTS: dict[str, dict[str, float]] = {
    "step": {"height": 0.003, "side": 1.0, "extent": 0.03},
    "lap": {"thickness": 0.002, "gap": 0.0, "overlap": 0.01, "side": 1.0, "extent": 0.03},
    "fillet": {"wall_angle": math.pi / 2, "wall_height": 0.02, "side": 1.0, "extent": 0.03},
    "vgroove": {
        "depth": 0.004,
        "angle": math.radians(60.0),
        "gap": 0.001,
        "root_face": 0.002,
        "extent": 0.03,
    },
}


@dataclass(frozen=True, eq=False)
class Section:
    """A joint cross-section: ``polyline`` (k, 2) [y, z] in m in the feature frame.

    ``params`` holds every parameter of the kind (defaults filled in), read-only.
    """

    kind: str
    polyline: np.ndarray
    params: Mapping[str, float]


def section_params(kind: str) -> dict[str, float]:
    """Default parameters (SI) of a section kind; raises :class:`SensorError` if unknown."""
    if kind not in _DEFAULTS:
        raise SensorError(unknown_choice("section kind", kind, SECTION_KINDS))
    return dict(_DEFAULTS[kind])


def _checked(kind: str, params: Mapping[str, float]) -> dict[str, float]:
    full = section_params(kind)
    for name, value in params.items():
        if name not in full:
            raise SensorError(unknown_choice(f"{kind} section parameter", name, tuple(full)))
        if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
            raise SensorError(f"{kind} section parameter {name!r} must be a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise SensorError(f"{kind} section parameter {name!r} must be finite, got {value!r}")
        full[name] = float(value)
    for name, value in full.items():
        if name == "side":
            if value not in (1.0, -1.0):
                raise SensorError(f"{kind} section parameter 'side' must be +1 or -1, got {value}")
        elif name in ("gap",):
            if value < 0.0:
                raise SensorError(f"{kind} section parameter 'gap' must be >= 0, got {value}")
        elif value <= 0.0:
            raise SensorError(f"{kind} section parameter {name!r} must be > 0, got {value}")
    return full


def _polyline(kind: str, p: dict[str, float]) -> np.ndarray:
    e = p["extent"]
    if kind == "step":
        s, h = p["side"], p["height"]
        return np.array([[s * e, 0.0], [0.0, 0.0], [0.0, -h], [-s * e, -h]])
    if kind == "lap":
        s, t, g, d = p["side"], p["thickness"], p["gap"], p["overlap"]
        if d >= e:
            raise SensorError(f"lap section: overlap {d} m must be below extent {e} m")
        if g == 0.0:
            return np.array([[s * e, 0.0], [0.0, 0.0], [0.0, -t], [-s * e, -t]])
        return np.array([[s * e, 0.0], [0.0, 0.0], [0.0, -t], [s * d, -t], [s * d, -t - g],
                         [-s * e, -t - g]])
    if kind == "fillet":
        s, a, h = p["side"], p["wall_angle"], p["wall_height"]
        if not 0.1 <= a <= math.pi - 0.1:
            raise SensorError(f"fillet section: wall_angle {a} rad must lie in [0.1, pi - 0.1]")
        return np.array([[s * e, 0.0], [0.0, 0.0], [s * h * math.cos(a), h * math.sin(a)]])
    half = 0.5 * p["angle"]
    if half >= 0.5 * math.pi - 0.05:
        raise SensorError(f"vgroove section: angle {p['angle']} rad must be below pi - 0.1")
    g2 = 0.5 * p["gap"]
    z_bottom = g2 / math.tan(half)
    z_top = z_bottom + p["depth"]
    w = g2 + p["depth"] * math.tan(half)
    if w >= e:
        raise SensorError(f"vgroove section: groove half-width {w} m must be below extent {e} m")
    if g2 == 0.0:
        return np.array([[-e, z_top], [-w, z_top], [0.0, 0.0], [w, z_top], [e, z_top]])
    z_backing = z_bottom - p["root_face"]
    return np.array([[-e, z_top], [-w, z_top], [-g2, z_bottom], [-g2, z_backing],
                     [g2, z_backing], [g2, z_bottom], [w, z_top], [e, z_top]])


def build_section(kind: str, params: Mapping[str, float] | None = None) -> Section:
    """Build a cross-section of ``kind`` from SI ``params`` (missing ones take defaults).

    Raises :class:`SensorError` for an unknown kind or parameter (listing the valid ones)
    or a value out of its domain.
    """
    full = _checked(kind, params or {})
    polyline = _polyline(kind, full)
    polyline.setflags(write=False)
    return Section(kind=kind, polyline=polyline, params=MappingProxyType(full))
