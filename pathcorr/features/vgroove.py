"""V-groove kernel: apex = intersection of the two bevel lines, angle = plate-top line.

A robust single line through all points finds the plate tops; the longest run of points
deeper than ``min_depth`` below it is the groove, split at its best two-line break into the
two bevels. Four robust lines (top, bevel, bevel, top) then refine the three breaks. The
apex is exact for noise-free points whatever the root gap hides; it must lie at least
``min_depth`` below each plate top's line. The angle is the bisector of the two plate-top
lines fitted as parallel lines (:func:`_top_angle`), so a height mismatch between the plates does not tilt it.
"""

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
    _line_from_moments,
    best_split,
    fit_line,
    folded_angle,
    intersect,
    residual,
    robust_line,
    segment_fit,
    select,
    sine_between,
)
from pathcorr.features._quality import angle_sigma, crossing_sigma, line_moments, support
from pathcorr.features.params import (
    P_KIND_A,
    P_KIND_B,
    P_MIN_INLIER_FRACTION,
    P_MIN_SEG,
    P_N_ITER,
    P_SIGMA_MIN,
    P_TUKEY_C,
)

_RUN_GAP = 3
"""Shallow points (outliers, dropouts' neighbours) tolerated inside the groove run."""


@njit(cache=True, error_model="numpy")
def _groove_run(y, z, m, line, sign, min_depth):
    """(start, end inclusive, length) of the longest run of points deeper than
    ``min_depth`` below ``line`` (``sign`` orients depth away from the sensor)."""
    best_a = -1
    best_b = -1
    a = -1
    b = -1
    shallow = 0
    for i in range(m):
        if sign * residual(line, y[i], z[i]) > min_depth:
            if a < 0:
                a = i
            b = i
            shallow = 0
            if b - a > best_b - best_a:
                best_a = a
                best_b = b
        elif a >= 0:
            shallow += 1
            if shallow > _RUN_GAP:
                a = -1
    return best_a, best_b, best_b - best_a + 1 if best_a >= 0 else 0


@njit(cache=True, error_model="numpy")
def _mask_stats(y, z, breaks, lines, w):
    """(inliers, rms residual m) of the points masked in ``w`` to their segments' lines."""
    total = 0
    ss = 0.0
    for k in range(lines.shape[0]):
        for i in range(breaks[k], breaks[k + 1]):
            if w[i] > 0.0:
                r = residual(lines[k], y[i], z[i])
                ss += r * r
                total += 1
    return total, math.sqrt(ss / max(total, 1))


@njit(cache=True, error_model="numpy")
def _clean_bevel(y, z, a, b, line, cut, apex, tukey_c, sigma_min, w, buf):
    """Refit a bevel to its inliers on the plate side of the apex.

    Beyond the apex the bevel's extension can pass through root-face or backing points;
    those are dropped, the cut-off is re-estimated from the remaining residuals and the
    line refit (two rounds). Returns the inlier count; ``w[a:b]`` holds the mask.
    """
    ty = line[TY]
    tz = line[TZ]
    if (line[CY] - apex[0]) * ty + (line[CZ] - apex[1]) * tz < 0.0:
        ty = -ty
        tz = -tz
    count = 0
    for _ in range(2):
        count = 0
        q = a
        for i in range(a, b):
            r = residual(line, y[i], z[i])
            keep = abs(r) <= cut and (y[i] - apex[0]) * ty + (z[i] - apex[1]) * tz > 0.0
            w[i] = 1.0 if keep else 0.0
            if keep:
                buf[q] = abs(r)
                q += 1
                count += 1
        if count < 2:
            return count
        fit_line(y, z, w, a, b, line)
        cut = tukey_c * max(1.4826 * select(buf, a, q, (q - a) // 2), sigma_min)
    return count


@njit(cache=True, error_model="numpy")
def _top_angle(y, z, w, breaks, stats):
    """Angle (rad) of the plate tops: the common direction of two parallel lines, one per
    top, each through its own inliers' centroid (the major axis of the pooled within-top
    scatter).

    Not one line through both tops' points: with a height mismatch between the plates (hi-lo)
    that line tilts by the offset over the tops' distance (0.5 mm over 20 mm: 1.4 deg).
    ``stats`` (3,) <- (inliers, pooled residual sum of squares, pooled spread) with one degree
    of freedom more than a single line's.
    """
    count = 0.0
    syy = 0.0
    szz = 0.0
    syz = 0.0
    for a, b in ((breaks[0], breaks[1]), (breaks[3], breaks[4])):
        sw = 0.0
        sy = 0.0
        sz = 0.0
        for i in range(a, b):
            sw += w[i]
            sy += w[i] * y[i]
            sz += w[i] * z[i]
        if sw <= 0.0:
            continue
        count += sw
        my = sy / sw
        mz = sz / sw
        for i in range(a, b):
            dy = y[i] - my
            dz = z[i] - mz
            syy += w[i] * dy * dy
            szz += w[i] * dz * dz
            syz += w[i] * dy * dz
    line = np.empty(4)
    _line_from_moments(0.0, 0.0, syy, szz, syz, line)
    d = math.sqrt(0.25 * (syy - szz) * (syy - szz) + syz * syz)
    stats[0] = count - 1.0
    stats[1] = max(0.5 * (syy + szz) - d, 0.0)
    stats[2] = 0.5 * (syy + szz) + d
    return folded_angle(line)


@njit(cache=True, error_model="numpy")
def extract_vgroove(y, z, idx, m, y0, z0, prm, w, buf, cum, breaks, lines, cuts, counts,
                    moments, stats, out):
    """V-groove features of the centred points ``y, z`` [:m] into ``out`` (6,) (apex in
    profile coordinates, m; top angle, rad; quality as in :func:`extract_step`). Returns
    (status, detail, rms, inliers)."""
    n_iter = int(prm[P_N_ITER])
    top = lines[0]
    robust_line(y, z, 0, m, 1, n_iter + 1, prm[P_TUKEY_C], prm[P_SIGMA_MIN], buf, top)
    sign = -1.0 if residual(top, -y0, -z0) > 0.0 else 1.0
    a, b, length = _groove_run(y, z, m, top, sign, prm[P_KIND_A])
    if length < 4:
        return st.NO_GROOVE, float(length), math.nan, 0
    j = best_split(y, z, a, b + 1, 2, cum, 1)
    if j < 0 or a < 2 or m - b - 1 < 2:
        return st.NO_GROOVE, float(length), math.nan, 0
    breaks[0] = 0
    breaks[1] = a
    breaks[2] = j
    breaks[3] = b + 1
    breaks[4] = m
    total, rms = segment_fit(y, z, breaks, lines, cuts, counts, n_iter, prm[P_TUKEY_C],
                             prm[P_SIGMA_MIN], 2, w, buf, cum, moments)
    fewest = min(counts[0], counts[1], counts[2], counts[3])
    if fewest < prm[P_MIN_SEG]:
        return st.NO_SURFACE, float(fewest), rms, total
    if total < prm[P_MIN_INLIER_FRACTION] * m:
        return st.FEW_INLIERS, total / m, rms, total
    sine = sine_between(lines[1], lines[2])
    if sine < math.sin(prm[P_KIND_B]):
        return st.NO_ANGLE, math.asin(min(sine, 1.0)), rms, total
    if not intersect(lines[1], lines[2], out):
        return st.NO_INTERSECTION, 0.0, rms, total
    for k in (1, 2):
        counts[k] = _clean_bevel(y, z, breaks[k], breaks[k + 1], lines[k], cuts[k], out,
                                 prm[P_TUKEY_C], prm[P_SIGMA_MIN], w, buf)
    if min(counts[1], counts[2]) < prm[P_MIN_SEG]:
        return st.NO_SURFACE, float(min(counts[1], counts[2])), rms, total
    if not intersect(lines[1], lines[2], out):
        return st.NO_INTERSECTION, 0.0, rms, total
    total, rms = _mask_stats(y, z, breaks, lines, w)
    depth = math.inf
    for k in (0, 3):  # the apex lies below each plate top, on the side away from the sensor
        sign = -1.0 if residual(lines[k], -y0, -z0) > 0.0 else 1.0
        depth = min(depth, sign * residual(lines[k], out[0], out[1]))
    if depth < prm[P_KIND_A]:
        return st.NO_GROOVE, 0.0, rms, total
    s_min = prm[P_SIGMA_MIN]
    for k in (1, 2):
        line_moments(y, z, w, breaks[k], breaks[k + 1], lines[k], stats[k])
    out[3] = crossing_sigma(lines[1], stats[1], lines[2], stats[2], out[0], out[1], s_min)
    out[5] = support(y, z, w, m, breaks[2], out[0], out[1])
    out[0] += y0
    out[1] += z0
    out[2] = _top_angle(y, z, w, breaks, stats[3])
    out[4] = angle_sigma(stats[3], s_min)
    return st.OK, 0.0, rms, total
