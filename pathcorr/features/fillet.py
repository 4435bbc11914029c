"""Fillet (T-joint inside corner) kernel: root = base line x wall line, angle = base line.

The profile is split into two robust lines; the root is their intersection, so it is exact
for noise-free points even where the corner itself is not sampled (shadowed). Roles are
decided at the root, from the fit itself:

- the corner must be an inside corner seen from the sensor: each surface's inliers lie on
  the sensor's side of the other surface's line (a ridge, the wall's top or a stray line
  is rejected);
- the base plate is the surface less inclined to the sensor's y axis, and only when the two
  differ by at least :data:`_ROLE_MARGIN`; otherwise the profile comes back ``ok=False``
  (roles ambiguous) instead of a guess;
- with ``base_side`` (+1 / -1: the side of the root the base plate lies on in profile y; the
  pipeline derives it from the cell's section and nominal pose) the base must lie on that
  side: seen from the wall's back, the T-joint's other inside corner (the wall's back face
  on the base plate) looks like a fillet too, mirrored, and its root is off by the wall's
  thickness. The profile alone cannot tell the two apart.

A root farther than ``max_gap`` from the nearest inlier of either line (the wall hides it,
or the "wall" is a stray line) is rejected."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pathcorr.features import status as st
from pathcorr.features._fit import (
    CY,
    CZ,
    TY,
    TZ,
    folded_angle,
    intersect,
    residual,
    sine_between,
)
from pathcorr.features._quality import angle_sigma, crossing_sigma, from_fit, support
from pathcorr.features._split import two_surfaces
from pathcorr.features.params import (
    P_KIND_A,
    P_KIND_B,
    P_KIND_C,
    P_SIGMA_MIN,
)

_ROLE_MARGIN = math.radians(10.0)
"""Least difference (rad) of the two surfaces' inclinations to the sensor's y axis for the
base to be chosen without ``base_side``."""


_NOISE_RATIO = 3.0
"""Largest ratio of the two surfaces' robust noise scales, each over the sine between its
line and the ray to its centroid (range noise shows normal to a surface scaled by that
sine). A ratio several times 1 is a third surface (the wall's top or back, a wide fillet
weld) among one surface's points, whose cut-off then takes the other surface's points next to
the root too (root 0.12-0.14 mm off, 3 of 8000 generated fillets)."""


@njit(cache=True, error_model="numpy")
def _range_noise_ratio(ln, cuts, oy, oz):
    """Ratio (>= 1) of the two lines' cut-offs in range terms: each over the sine between
    the line and the ray from the emitter ``(oy, oz)`` to its centroid (floored at 0.1)."""
    scaled = np.empty(2)
    for k in range(2):
        ry = ln[k][CY] - oy
        rz = ln[k][CZ] - oz
        sine = abs(ry * ln[k][TZ] - rz * ln[k][TY]) / max(math.hypot(ry, rz), 1e-300)
        scaled[k] = cuts[k] / max(sine, 0.1)
    return max(scaled[0], scaled[1]) / max(min(scaled[0], scaled[1]), 1e-300)


@njit(cache=True, error_model="numpy")
def _concave(ln, oy, oz):
    """True when each line's inlier centroid lies on the sensor's (``oy, oz``) side of the
    other line: an inside corner seen from the sensor."""
    for k in range(2):
        other = ln[1 - k]
        seen = residual(ln[k], oy, oz)
        if seen * residual(ln[k], other[CY], other[CZ]) <= 0.0:
            return False
    return True


@njit(cache=True, error_model="numpy")
def _base_role(ln, root, side):
    """(base index, status, detail): the base plate's line among the two; see the module."""
    incl0 = math.acos(min(abs(ln[0][TY]), 1.0))
    incl1 = math.acos(min(abs(ln[1][TY]), 1.0))
    if abs(incl0 - incl1) < _ROLE_MARGIN:
        return 0, st.AMBIGUOUS_ROLE, abs(incl0 - incl1)
    base = 0 if incl0 < incl1 else 1
    if side != 0.0 and (ln[base][CY] - root[0]) * side <= 0.0:
        return base, st.WRONG_SIDE, side
    return base, st.OK, 0.0


@njit(cache=True, error_model="numpy")
def _root_gap(y, z, breaks, w, root):
    """Largest over both segments of the distance (m) from the root to its nearest inlier."""
    gap = 0.0
    for k in range(2):
        near = np.inf
        for i in range(breaks[k], breaks[k + 1]):
            if w[i] > 0.0:
                near = min(near, math.hypot(y[i] - root[0], z[i] - root[1]))
        gap = max(gap, near)
    return gap


@njit(cache=True, error_model="numpy")
def extract_fillet(y, z, idx, m, y0, z0, prm, w, buf, cum, breaks, lines, cuts, counts,
                   moments, stats, out):
    """Fillet features of the centred points ``y, z`` [:m] into ``out`` (6,) (root in
    profile coordinates, m; base angle, rad; quality as in :func:`extract_step`). Returns
    (status, detail, rms, inliers)."""
    code, detail, rms, total = two_surfaces(y, z, m, prm, w, buf, cum, breaks, lines, cuts, counts,
                                           moments)
    if code != st.OK:
        return code, detail, rms, total
    ln = lines[:2]
    ratio = _range_noise_ratio(ln, cuts, -y0, -z0)
    if ratio > _NOISE_RATIO:
        return st.NOISE_MISMATCH, ratio, rms, total
    sine = sine_between(ln[0], ln[1])
    if sine < math.sin(prm[P_KIND_A]):
        return st.NO_ANGLE, math.asin(min(sine, 1.0)), rms, total
    if not intersect(ln[0], ln[1], out):
        return st.NO_INTERSECTION, 0.0, rms, total
    gap = _root_gap(y, z, breaks, w, out)
    if gap > prm[P_KIND_C]:
        return st.ROOT_GAP, gap, rms, total
    if not _concave(ln, -y0, -z0):
        return st.NOT_CONCAVE, 0.0, rms, total
    base, code, detail = _base_role(ln, out, prm[P_KIND_B])
    if code != st.OK:
        return code, detail, rms, total
    s_min = prm[P_SIGMA_MIN]
    for k in range(2):
        from_fit(counts[k], moments[k], stats[k])
    out[3] = crossing_sigma(ln[0], stats[0], ln[1], stats[1], out[0], out[1], s_min)
    out[4] = angle_sigma(stats[base], s_min)
    out[5] = support(y, z, w, m, breaks[1], out[0], out[1])
    out[0] += y0
    out[1] += z0
    out[2] = folded_angle(ln[base])
    return st.OK, 0.0, rms, total
