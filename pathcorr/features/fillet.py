"""Fillet (T-joint inside corner) kernel: root = base line x wall line, angle = base line.

The profile is split into two robust lines; the root is their intersection, so it is exact
for noise-free points even where the corner itself is not sampled (shadowed). Which line is
the base plate comes from ``base_side`` (the side of the root it lies on, in profile y), or,
when that is 0, the line closer to perpendicular to the sensor's optical axis. A root
farther than ``max_gap`` from the nearest inlier of either line (the wall hides it, or the
"wall" is a stray line) is rejected.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pathcorr.features import status as st
from pathcorr.features._fit import (
    CY,
    TY,
    folded_angle,
    intersect,
    sine_between,
)
from pathcorr.features._split import two_surfaces
from pathcorr.features.params import (
    P_KIND_A,
    P_KIND_B,
    P_KIND_C,
)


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
                 out):
    """Fillet features of the centred points ``y, z`` [:m] into ``out`` (3,) (root in
    profile coordinates, m; base angle, rad). Returns (status, detail, rms, inliers)."""
    code, detail, rms, total = two_surfaces(y, z, m, prm, w, buf, cum, breaks, lines, cuts, counts)
    if code != st.OK:
        return code, detail, rms, total
    ln = lines[:2]
    sine = sine_between(ln[0], ln[1])
    if sine < math.sin(prm[P_KIND_A]):
        return st.NO_ANGLE, math.asin(min(sine, 1.0)), rms, total
    if not intersect(ln[0], ln[1], out):
        return st.NO_INTERSECTION, 0.0, rms, total
    gap = _root_gap(y, z, breaks, w, out)
    if gap > prm[P_KIND_C]:
        return st.ROOT_GAP, gap, rms, total
    side = prm[P_KIND_B]
    if side == 0.0:
        base = 0 if abs(ln[0][TY]) >= abs(ln[1][TY]) else 1
    else:
        base = 0 if (ln[0][CY] - out[0]) * side > 0.0 else 1
    out[0] += y0
    out[1] += z0
    out[2] = folded_angle(ln[base])
    return st.OK, 0.0, rms, total
