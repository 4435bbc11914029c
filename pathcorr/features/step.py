"""Step (and lap) edge kernel: pivot = upper corner, angle = base surface line.

The profile is split into two robust lines; the upper surface is the one the sensor's ray
through the break between them meets first (:func:`_upper_at_break`). Points between the
upper surface's last inlier and the base surface's first
inlier are flank candidates. With at least two consistent flank points the pivot is the
intersection of the upper line and the flank line (exact for noise-free points). Otherwise
the flank is hidden (laser shadow or camera occlusion): the corner lies on the upper line
between the last upper sample and where the next ray would have hit, and the pivot is put
half a sample spacing beyond the last upper sample (error at most half a spacing). The
spacing is measured along the upper line from its inliers, so the rule is invariant under
rigid motions of the profile.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pathcorr.features import status as st
from pathcorr.features._fit import (
    CY,
    CZ,
    TY,
    TZ,
    fit_line,
    folded_angle,
    intersect,
    residual,
    sine_between,
)
from pathcorr.features._split import two_surfaces
from pathcorr.features.params import (
    P_KIND_A,
)

_SPACING_BACK = 8
"""Upper-surface inliers between the two samples that measure the sample spacing."""


_RAY_SINE = 0.26
"""sin of the largest angle (15 deg) assumed between the rays and the surface normals."""


@njit(cache=True, error_model="numpy")
def _flank(y, z, w, lo, hi, upper, lower, cut_u, cut_l, flank):
    """Fit the flank line to the points in ``(lo, hi)`` that lie between the two surfaces,
    dropping the worst point while the fit is inconsistent; returns the points used.

    Range noise moves a flank point mostly along the flank (rays run nearly parallel to
    it), so the consistency tolerance is the surfaces' cut-off scaled by the sine of the
    largest angle between ray and flank.
    """
    below_u = 1.0 if residual(upper, lower[CY], lower[CZ]) > 0.0 else -1.0
    above_l = 1.0 if residual(lower, upper[CY], upper[CZ]) > 0.0 else -1.0
    count = 0
    for i in range(lo + 1, hi):
        inside = (residual(upper, y[i], z[i]) * below_u > cut_u
                  and residual(lower, y[i], z[i]) * above_l > cut_l)
        w[i] = 1.0 if inside else 0.0
        count += 1 if inside else 0
    while count >= 2:
        fit_line(y, z, w, lo + 1, hi, flank)
        tol = max(cut_u, cut_l) * (abs(flank[TY] * upper[TY] + flank[TZ] * upper[TZ]) + _RAY_SINE)
        worst = -1
        worst_r = tol
        for i in range(lo + 1, hi):
            if w[i] > 0.0:
                r = abs(residual(flank, y[i], z[i]))
                if r > worst_r:
                    worst_r = r
                    worst = i
        if worst < 0 or count == 2:
            return count
        w[worst] = 0.0
        count -= 1
    return count


_SUPPORT = 4
"""Samples behind a surface's edge inlier, towards the surface, that must be mostly inliers."""


@njit(cache=True, error_model="numpy")
def _edge_inlier(w, lo, hi, step):
    """The inlier of the segment ``[lo, hi)`` farthest in direction ``step`` (+1 or -1) that
    the surface supports: of the :data:`_SUPPORT` samples behind it (towards the surface's
    body) at least half are inliers too. An outlier that lands on the extension of a surface
    beyond its edge (over the flank) is an isolated inlier behind a run of flank points; taken
    for the edge, it would move the pivot by up to the flank's width with nothing to show it.
    """
    i = hi - 1 if step > 0 else lo
    fallback = -1
    while lo <= i < hi:
        if w[i] > 0.0:
            if fallback < 0:
                fallback = i
            seen = 0
            inliers = 0
            j = i - step
            while lo <= j < hi and seen < _SUPPORT:
                seen += 1
                inliers += 1 if w[j] > 0.0 else 0
                j -= step
            if 2 * inliers >= seen:
                return i
        i -= step
    return fallback


@njit(cache=True, error_model="numpy")
def _upper_at_break(y, z, w, breaks, ln, oy, oz):
    """Index (0 or 1) of the upper surface: the line the sensor's ray through the break meets
    first. ``(oy, oz)`` is the sensor origin in the centred coordinates.

    Decided locally, at the break between the two segments (the midpoint of the last inlier
    before it and the first after it), not by the infinite lines' distance to the origin:
    when the surfaces are not parallel and the base is steep, the line nearer the origin is
    not the one nearer the sensor at the edge, and the flank's foot would be taken for the
    corner. A line the ray runs along (no crossing in front of the sensor) is never upper.
    """
    a = -1
    for i in range(breaks[0], breaks[1]):
        if w[i] > 0.0:
            a = i
    b = -1
    for i in range(breaks[2] - 1, breaks[1] - 1, -1):
        if w[i] > 0.0:
            b = i
    dy = 0.5 * (y[a] + y[b]) - oy
    dz = 0.5 * (z[a] + z[b]) - oz
    s = np.empty(2)
    for k in range(2):
        n_dot_d = ln[k][TY] * dz - ln[k][TZ] * dy  # d residual / d s along the ray
        s[k] = -residual(ln[k], oy, oz) / n_dot_d if n_dot_d != 0.0 else np.inf
        if not s[k] > 0.0:
            s[k] = np.inf
    return 0 if s[0] <= s[1] else 1


@njit(cache=True, error_model="numpy")
def extract_step(y, z, idx, m, y0, z0, prm, w, buf, cum, breaks, lines, cuts, counts,
                 out):
    """Step / lap features of the centred points ``y, z`` [:m]; writes ``out[:2]`` pivot
    (profile coordinates, m) and ``out[2]`` angle (rad). Returns (status, detail, rms,
    inliers)."""
    code, detail, rms, total = two_surfaces(y, z, m, prm, w, buf, cum, breaks, lines, cuts, counts)
    if code != st.OK:
        return code, detail, rms, total
    ln = lines[:2]
    u = _upper_at_break(y, z, w, breaks, ln, -y0, -z0)
    lo_k = 1 - u
    upper = ln[u]
    lower = ln[lo_k]
    cut_u = cuts[u]
    cut_l = cuts[lo_k]
    step = 1 if u == 0 else -1  # index direction from the upper surface towards the edge
    last = _edge_inlier(w, breaks[u], breaks[u + 1], step)
    first = _edge_inlier(w, breaks[lo_k], breaks[lo_k + 1], -step)
    # Unit direction along the upper line pointing towards the edge.
    ey = upper[TY]
    ez = upper[TZ]
    if (y[last] - upper[CY]) * ey + (z[last] - upper[CZ]) * ez < 0.0:
        ey = -ey
        ez = -ez
    # Sample spacing per ray along the upper line, from an inlier a few samples back.
    ref = last
    seen = 0
    i = last - step
    while breaks[u] <= i < breaks[u + 1] and seen < _SPACING_BACK:
        if w[i] > 0.0:
            ref = i
            seen += 1
        i -= step
    s_last = (y[last] - upper[CY]) * ey + (z[last] - upper[CZ]) * ez
    h = abs(s_last - ((y[ref] - upper[CY]) * ey + (z[ref] - upper[CZ]) * ez))
    h /= max(abs(idx[last] - idx[ref]), 1)
    lo = min(last, first)
    hi = max(last, first)
    flank = lines[2]
    found = False
    n_flank = _flank(y, z, w, lo, hi, upper, lower, cut_u, cut_l, flank)
    if n_flank >= 2 and sine_between(upper, flank) > 0.17 and intersect(upper, flank, out):
        # The corner lies between the last upper sample's ray and the first flank ray.
        i = last + step
        while w[i] == 0.0:
            i += step
        rays = abs(idx[i] - idx[last])
        s_piv = (out[0] - upper[CY]) * ey + (out[1] - upper[CZ]) * ez - s_last
        found = -h <= s_piv <= (rays + 1.0) * h
    if not found:
        s_piv = s_last + 0.5 * h
        out[0] = upper[CY] + s_piv * ey
        out[1] = upper[CZ] + s_piv * ez
    height = abs(residual(lower, out[0], out[1]))
    if height < prm[P_KIND_A]:
        return st.NO_HEIGHT, height, rms, total
    out[0] += y0
    out[1] += z0
    out[2] = folded_angle(lower)
    return st.OK, 0.0, rms, total
