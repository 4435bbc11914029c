"""Step (and lap) edge kernel: pivot = upper corner, angle = base surface line.

The profile is split into two robust lines; the upper surface is the one the sensor's ray
through the break between them meets first (:func:`_upper_at_break`). Points between the
upper surface's last inlier and the base surface's first inlier are flank candidates. With
at least three consistent flank points (two on consecutive rays) the pivot is the
intersection of the upper line and the flank line (exact for noise-free points). Otherwise
the flank is hidden (laser shadow or camera occlusion) and the pivot is put half a sample
spacing beyond the last upper sample (the spacing measured along the upper line from its
inliers, so the rule is invariant under rigid motions of the profile). The corner lies
between the last upper sample and where the first base sample's ray or its sight line to
the camera crosses the upper line (:func:`_hidden_bound`); when the worst-case error this
leaves exceeds ``max_hidden_error`` (lost rays right at the corner) the profile is
``ok=False``: the corner could be anywhere in that interval."""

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
    fit_line,
    folded_angle,
    intersect,
    residual,
    sine_between,
)
from pathcorr.features._quality import (
    angle_sigma,
    crossing_sigma,
    from_fit,
    line_moments,
    noise_var,
    offset_var,
    support,
)
from pathcorr.features._split import two_surfaces
from pathcorr.features.params import (
    P_KIND_A,
    P_KIND_B,
    P_KIND_C,
    P_SIGMA_MIN,
)

_SPACING_BACK = 8
"""Upper-surface inliers between the two samples that measure the sample spacing."""


_RAY_SINE = 0.26
"""Margin added to the ray-flank sine in the flank's consistency tolerance."""


@njit(cache=True, error_model="numpy")
def _ray_sine(flank, oy, oz):
    """Sine of the angle between the flank and the ray from the emitter ``(oy, oz)`` to its
    centroid, plus :data:`_RAY_SINE` of margin, at most 1: how much of the range noise a flank
    point shows normal to the flank."""
    ry = flank[CY] - oy
    rz = flank[CZ] - oz
    sine = abs(ry * flank[TZ] - rz * flank[TY]) / max(np.hypot(ry, rz), 1e-300)
    return min(sine + _RAY_SINE, 1.0)


@njit(cache=True, error_model="numpy")
def _flank(y, z, w, lo, hi, upper, lower, cut_u, cut_l, flank, oy, oz):
    """Fit the flank line to the points in ``(lo, hi)`` that lie between the two surfaces,
    dropping the worst point while the fit is inconsistent; returns the points used.

    Range noise moves a point along its ray (from the emitter ``oy, oz``), so on the flank its
    component normal to the flank is the range noise times the sine of the angle between ray
    and flank: the consistency tolerance is the surfaces' cut-off scaled by that sine (plus
    :data:`_RAY_SINE` of margin).
    """
    count = 0
    for i in range(lo + 1, hi):
        inside = _between(upper, lower, cut_u, cut_l, y[i], z[i])
        w[i] = 1.0 if inside else 0.0
        count += 1 if inside else 0
    while count >= 2:
        fit_line(y, z, w, lo + 1, hi, flank)
        tol = max(cut_u, cut_l) * _ray_sine(flank, oy, oz)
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


_FLANK_MIN = 3
"""Consistent flank points for a visible flank, unless last upper sample, flank points and
first base sample lie on consecutive rays: any two points fit a line, and two outliers in a
shadow or a burst at the corner do often enough."""

_FLANK_SUPPORT = 4
"""Consistent flank points that let the corner lie behind the last upper sample (see
:func:`extract_step`): two or three could be outliers in a shadow."""

_SUPPORT = 4
"""Rays behind a surface's edge inlier, towards the surface, that must mostly hold inliers."""


@njit(cache=True, error_model="numpy")
def _between(upper, lower, cut_u, cut_l, py, pz):
    """True when point ``(py, pz)`` lies between the two surfaces, beyond both cut-offs."""
    below_u = 1.0 if residual(upper, lower[CY], lower[CZ]) > 0.0 else -1.0
    above_l = 1.0 if residual(lower, upper[CY], upper[CZ]) > 0.0 else -1.0
    return residual(upper, py, pz) * below_u > cut_u and residual(lower, py, pz) * above_l > cut_l


@njit(cache=True, error_model="numpy")
def _edge_inlier(y, z, w, idx, lo, hi, step, upper, lower, cut_u, cut_l):
    """The inlier of the segment ``[lo, hi)`` farthest in direction ``step`` (+1 or -1) that
    the surface supports: of the :data:`_SUPPORT` rays behind it (towards the surface's body)
    at least half hold inliers too, and no point between it and the next inlier behind it lies
    between the two surfaces (a flank point there puts the edge behind it). An outlier that
    lands on the extension of a surface beyond its edge (over the flank, or across lost rays)
    is an isolated inlier; taken for the edge, it would move the pivot by up to the flank's
    width with nothing to show it. Counted in rays, not samples: behind a block of lost rays
    there is no support.
    """
    i = hi - 1 if step > 0 else lo
    fallback = -1
    while lo <= i < hi:
        if w[i] > 0.0:
            if fallback < 0:
                fallback = i
            inliers = 0
            j = i - step
            while lo <= j < hi and abs(idx[j] - idx[i]) <= _SUPPORT:
                inliers += 1 if w[j] > 0.0 else 0
                j -= step
            clear = True
            j = i - step
            while lo <= j < hi and w[j] == 0.0:
                if _between(upper, lower, cut_u, cut_l, y[j], z[j]):
                    clear = False
                j -= step
            if clear and 2 * inliers >= _SUPPORT:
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
    a = breaks[1] - 1  # the last inlier before the break
    while a > breaks[0] and w[a] == 0.0:
        a -= 1
    b = breaks[1]  # the first inlier after it
    while b < breaks[2] - 1 and w[b] == 0.0:
        b += 1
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
def _crossing(upper, ey, ez, py, pz, qy, qz):
    """Position (m) along the upper line (direction ``ey, ez``) where the segment from
    ``(py, pz)`` to ``(qy, qz)`` crosses it; inf when it does not."""
    rp = residual(upper, py, pz)
    rq = residual(upper, qy, qz)
    if rp * rq >= 0.0:
        return np.inf
    lam = rp / (rp - rq)
    cy = py + lam * (qy - py)
    cz = pz + lam * (qz - pz)
    return (cy - upper[CY]) * ey + (cz - upper[CZ]) * ez


@njit(cache=True, error_model="numpy")
def _hidden_bound(upper, ey, ez, qy, qz, oy, oz, cam_y):
    """Farthest position (m, along the upper line) a hidden corner can have: the upper surface
    ends before the laser ray to the first base sample ``(qy, qz)`` crosses the upper line (else
    that ray would have hit it) and before that sample's sight line to the camera does (else
    the camera could not see the sample). ``(oy, oz)``: the emitter in centred coordinates."""
    by_ray = _crossing(upper, ey, ez, oy, oz, qy, qz)
    by_camera = _crossing(upper, ey, ez, oy + cam_y, oz, qy, qz)
    return min(by_ray, by_camera)


@njit(cache=True, error_model="numpy")
def extract_step(y, z, idx, m, y0, z0, prm, w, buf, cum, breaks, lines, cuts, counts,
                 moments, stats, out):
    """Step / lap features of the centred points ``y, z`` [:m]; writes ``out[:2]`` pivot
    (profile coordinates, m), ``out[2]`` angle (rad) and ``out[3:6]`` the quality (pivot
    sigma m, angle sigma rad, support; :mod:`pathcorr.features._quality`). Returns (status,
    detail, rms, inliers)."""
    code, detail, rms, total = two_surfaces(y, z, m, prm, w, buf, cum, breaks, lines, cuts, counts,
                                           moments)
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
    last = _edge_inlier(y, z, w, idx, breaks[u], breaks[u + 1], step, upper, lower, cut_u, cut_l)
    first = _edge_inlier(y, z, w, idx, breaks[lo_k], breaks[lo_k + 1], -step, upper, lower, cut_u,
                         cut_l)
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
    from_fit(counts[u], moments[u], stats[0])
    from_fit(counts[lo_k], moments[lo_k], stats[1])
    s_min = prm[P_SIGMA_MIN]
    flank = lines[2]
    found = False
    near = first  # the hidden corner's bound: the base inlier nearest the edge whose next ray
    i = last + step  # holds a base inlier too (an outlier can land on the base line)
    while i != first:
        j = i + step
        if (breaks[lo_k] <= i < breaks[lo_k + 1] and breaks[lo_k] <= j < breaks[lo_k + 1]
                and w[i] > 0.0 and w[j] > 0.0 and abs(idx[j] - idx[i]) == 1):
            near = i
            break
        i += step
    n_flank = _flank(y, z, w, lo, hi, upper, lower, cut_u, cut_l, flank, -y0, -z0)
    if n_flank >= 2 and sine_between(upper, flank) > 0.17 and intersect(upper, flank, out):
        # The corner lies between the last upper sample's ray and the first flank ray; flank
        # points within the upper surface's cut-off of its line count as upper inliers, so
        # with a well-supported flank the last upper sample may lie beyond the corner by up
        # to the cut-off over the tangent of the angle between flank and upper surface.
        i = last + step
        while w[i] == 0.0:
            i += step
        rays = abs(idx[i] - idx[last])
        s_piv = (out[0] - upper[CY]) * ey + (out[1] - upper[CZ]) * ez - s_last
        back = h
        if n_flank >= _FLANK_SUPPORT:
            sine = sine_between(upper, flank)
            back += cut_u * abs(upper[TY] * flank[TY] + upper[TZ] * flank[TZ]) / sine
        # two flank points only on consecutive rays from the last upper to the first base sample
        tight = hi - lo - 1 == n_flank and abs(idx[first] - idx[last]) == n_flank + 1
        found = (n_flank >= _FLANK_MIN or tight) and -back <= s_piv <= (rays + 1.0) * h
        if found:
            line_moments(y, z, w, lo + 1, hi, flank, stats[2])
            # a flank of two or three points says little of its own noise: floor it at the
            # upper surface's range noise as the flank sees it
            floor = math.sqrt(noise_var(stats[0], s_min)) * _ray_sine(flank, -y0, -z0)
            out[3] = crossing_sigma(upper, stats[0], flank, stats[2], out[0], out[1], floor)
    if not found:
        s_piv = s_last + 0.5 * h
        out[0] = upper[CY] + s_piv * ey
        out[1] = upper[CZ] + s_piv * ez
        gap = _hidden_bound(upper, ey, ez, y[near], z[near], -y0, -z0, prm[P_KIND_C]) - s_last
        if not gap - 0.5 * h <= prm[P_KIND_B]:
            return st.CORNER_HIDDEN, gap - 0.5 * h, rms, total
        # the corner within a spacing of the last upper sample (uniform), unless the rays
        # right after it were lost: max_hidden_error bounds that worst case
        out[3] = math.sqrt(h * h / 12.0 + offset_var(upper, stats[0], out[0], out[1], s_min))
    height = abs(residual(lower, out[0], out[1]))
    if height < prm[P_KIND_A]:
        return st.NO_HEIGHT, height, rms, total
    out[4] = angle_sigma(stats[1], s_min)
    out[5] = support(y, z, w, m, last, out[0], out[1])
    out[0] += y0
    out[1] += z0
    out[2] = folded_angle(lower)
    return st.OK, 0.0, rms, total
