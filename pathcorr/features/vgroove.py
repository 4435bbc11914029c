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
    fit_line,
    folded_angle,
    intersect,
    residual,
    robust_line,
    select,
    sine_between,
)
from pathcorr.features._groove import (
    attached,
    cut_pieces,
    merge_collinear,
    merge_tops,
    plausible_jump,
    ray_spacing,
)
from pathcorr.features._quality import angle_sigma, crossing_sigma, line_moments, support
from pathcorr.features._segment import segment_fit
from pathcorr.features.params import (
    P_KIND_A,
    P_KIND_B,
    P_KIND_C,
    P_MIN_INLIER_FRACTION,
    P_MIN_SEG,
    P_N_ITER,
    P_SIGMA_MIN,
    P_TUKEY_C,
)

_FOOT_SINE = math.sin(math.radians(10.0))
"""A bevel and the piece inside it meet at a foot only when their lines differ by 10 deg."""

_BREAK_WINDOW = 8
"""How far (points) the robust refinement may move a break between the groove's pieces: the
pieces are cut where the lines change; a short piece's line, started from its central half,
would let a wider window move its break deep into a neighbour."""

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
def _contiguous(y, z, w, idx, a, b, step, max_gap, buf):
    """Drop the inliers of ``[a, b)`` beyond the first jump between consecutive inliers that
    is not plausible on the bevel (:func:`plausible_jump`, with its distance per ray), scanning
    from the plate top's end (``step`` +1: from ``a``, -1: from ``b - 1``). Returns the
    inliers kept; ``buf[a:]`` is scratch."""
    spacing = ray_spacing(y, z, w, idx, a, b, step, buf)
    i = a if step > 0 else b - 1
    prev = -1
    count = 0
    broken = False
    while a <= i < b:
        if w[i] > 0.0:
            if broken or (prev >= 0 and not plausible_jump(
                    math.hypot(y[i] - y[prev], z[i] - z[prev]), abs(idx[i] - idx[prev]), spacing,
                    max_gap)):
                broken = True
                w[i] = 0.0
            else:
                prev = i
                count += 1
        i += step
    return count


@njit(cache=True, error_model="numpy")
def _clean_bevel(y, z, idx, a, b, step, line, cut, apex, inner, inner_cut, tukey_c, sigma_min,
                 max_gap, w, buf):
    """Refit a bevel to its inliers on the plate side of the apex, contiguous from its plate
    top's end (``step`` as in :func:`_contiguous`), and not within ``inner_cut`` of the line
    ``inner`` of the piece inside it (root face, backing or the other bevel) near their corner.

    Beyond the apex the bevel's extension can pass through root-face or backing points, and
    past a hidden stretch of the bevel's bottom the backing can cross its line near the apex;
    at its foot the inner piece's first points lie within the cut-off of the bevel's line
    (pulling it, with the apex up to a few mm away). Those are dropped, the cut-off is
    re-estimated from the remaining residuals and the line refit (two rounds). Returns the
    inlier count; ``w[a:b]`` holds the mask.
    """
    ty = line[TY]
    tz = line[TZ]
    if (line[CY] - apex[0]) * ty + (line[CZ] - apex[1]) * tz < 0.0:
        ty = -ty
        tz = -tz
    foot = np.empty(2)
    near = 0.0  # how far from the foot a point can lie within both cut-offs
    if sine_between(line, inner) > _FOOT_SINE and intersect(line, inner, foot):
        near = 2.0 * (cut + inner_cut) / sine_between(line, inner)
    count = 0
    for _ in range(2):
        for i in range(a, b):
            r = residual(line, y[i], z[i])
            keep = abs(r) <= cut and (y[i] - apex[0]) * ty + (z[i] - apex[1]) * tz > 0.0
            if keep and near > 0.0 and abs(residual(inner, y[i], z[i])) <= inner_cut:
                keep = math.hypot(y[i] - foot[0], z[i] - foot[1]) > near
            w[i] = 1.0 if keep else 0.0
        count = _contiguous(y, z, w, idx, a, b, step, max_gap, buf)
        if count < 2:
            return count
        q = a
        for i in range(a, b):
            if w[i] > 0.0:
                buf[q] = abs(residual(line, y[i], z[i]))
                q += 1
        fit_line(y, z, w, a, b, line)
        cut = tukey_c * max(1.4826 * select(buf, a, q, (q - a) // 2), sigma_min)
    return count


@njit(cache=True, error_model="numpy")
def _top_angle(y, z, w, a0, b0, a1, b1, stats):
    """Angle (rad) of the plate tops ``[a0, b0)`` and ``[a1, b1)``: the common direction of
    two parallel lines, one per top, each through its own inliers' centroid (the major axis
    of the pooled within-top scatter).

    Not one line through both tops' points: with a height mismatch between the plates (hi-lo)
    that line tilts by the offset over the tops' distance (0.5 mm over 20 mm: 1.4 deg).
    ``stats`` (3,) <- (inliers, pooled residual sum of squares, pooled spread) with one degree
    of freedom more than a single line's.
    """
    count = 0.0
    syy = 0.0
    szz = 0.0
    syz = 0.0
    for a, b in ((a0, b0), (a1, b1)):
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
def _noise_scale(y, z, a, b, m, top, sigma_min, buf):
    """Robust noise scale (m) of the plate tops, the points before ``a`` and after ``b``:
    1.4826 median |difference of consecutive points' residuals to ``top``| / sqrt(2), from at
    most 256 pairs. Differences cancel the offset of a plate that ``top`` does not fit (a
    height mismatch) and the tilt of one that it fits poorly."""
    stride = max(1, (a + m - b - 3) // 256)
    q = 0
    for lo, hi in ((0, a), (b + 1, m)):
        for i in range(lo, hi - 1, stride):
            buf[q] = abs(residual(top, y[i + 1], z[i + 1]) - residual(top, y[i], z[i]))
            q += 1
    if q == 0:
        return sigma_min
    return max(1.4826 * select(buf, 0, q, q // 2) / math.sqrt(2.0), sigma_min)


@njit(cache=True, error_model="numpy")
def extract_vgroove(y, z, idx, m, y0, z0, prm, w, buf, cum, breaks, lines, cuts, counts,
                    moments, stats, out):
    """V-groove features of the centred points ``y, z`` [:m] into ``out`` (6,) (apex in
    profile coordinates, m; top angle, rad; quality as in :func:`extract_step`). Returns
    (status, detail, rms, inliers). ``breaks`` needs ``MAX_PIECES + 3`` entries, ``lines``,
    ``cuts``, ``counts`` and ``moments`` ``MAX_PIECES + 2`` rows."""
    n_iter = int(prm[P_N_ITER])
    s_min = prm[P_SIGMA_MIN]
    top = lines[0]
    robust_line(y, z, 0, m, 1, n_iter + 1, prm[P_TUKEY_C], s_min, buf, top)
    sign = -1.0 if residual(top, -y0, -z0) > 0.0 else 1.0
    a, b, length = _groove_run(y, z, m, top, sign, prm[P_KIND_A])
    if length < 4 or a < 2 or m - b - 1 < 2:
        return st.NO_GROOVE, float(length), math.nan, 0
    scale = _noise_scale(y, z, a, b, m, top, s_min, buf)
    n_pieces = cut_pieces(y, z, a, b + 1, scale, prm[P_TUKEY_C], s_min, w, buf, cum, lines[1],
                          breaks[1:])
    n_pieces = merge_tops(y, z, m, breaks[1:], n_pieces, scale, prm[P_TUKEY_C], s_min, buf,
                          lines[1], lines[2])
    n_pieces = merge_collinear(y, z, breaks[1:], n_pieces, scale, prm[P_TUKEY_C], s_min, buf,
                               lines[1], lines[2])
    if n_pieces < 2:
        return st.BEVEL_HIDDEN, -1.0, math.nan, 0
    k_seg = n_pieces + 2
    breaks[0] = 0
    breaks[k_seg] = m
    kl = 1  # the bevels: the outermost pieces of the groove
    kr = k_seg - 2
    total, rms = segment_fit(y, z, breaks[:k_seg + 1], lines[:k_seg], cuts[:k_seg],
                             counts[:k_seg], n_iter, prm[P_TUKEY_C], s_min, 2, w, buf, cum,
                             moments[:k_seg], _BREAK_WINDOW)
    fewest = min(counts[0], counts[kl], counts[kr], counts[k_seg - 1])
    if fewest < prm[P_MIN_SEG]:
        return st.NO_SURFACE, float(fewest), rms, total
    if total < prm[P_MIN_INLIER_FRACTION] * m:
        return st.FEW_INLIERS, total / m, rms, total
    sine = sine_between(lines[kl], lines[kr])
    if sine < math.sin(prm[P_KIND_B]):
        return st.NO_ANGLE, math.asin(min(sine, 1.0)), rms, total
    if not intersect(lines[kl], lines[kr], out):
        return st.NO_INTERSECTION, 0.0, rms, total
    for k, step in ((kl, 1), (kr, -1)):
        k_in = k + step
        counts[k] = _clean_bevel(y, z, idx, breaks[k], breaks[k + 1], step, lines[k], cuts[k],
                                 out, lines[k_in].copy(), cuts[k_in], prm[P_TUKEY_C], s_min,
                                 prm[P_KIND_C], w, buf)
    if min(counts[kl], counts[kr]) < prm[P_MIN_SEG]:
        return st.NO_SURFACE, float(min(counts[kl], counts[kr])), rms, total
    corner = stats[0, :2]
    for k_top, k in ((0, kl), (k_seg - 1, kr)):
        gap = attached(y, z, w, idx, breaks, k_top, k, lines[k_top], lines[k],
                       max(cuts[k_top], cuts[k]), prm[P_KIND_C], corner, buf)
        if not gap <= prm[P_KIND_C]:
            return st.BEVEL_HIDDEN, gap, rms, total
    if not intersect(lines[kl], lines[kr], out):
        return st.NO_INTERSECTION, 0.0, rms, total
    total, rms = _mask_stats(y, z, breaks[:k_seg + 1], lines[:k_seg], w)
    depth = math.inf
    for k in (0, k_seg - 1):  # the apex lies below each plate top, away from the sensor
        sign = -1.0 if residual(lines[k], -y0, -z0) > 0.0 else 1.0
        depth = min(depth, sign * residual(lines[k], out[0], out[1]))
    if depth < prm[P_KIND_A]:
        return st.NO_GROOVE, 0.0, rms, total
    line_moments(y, z, w, breaks[kl], breaks[kl + 1], lines[kl], stats[1])
    line_moments(y, z, w, breaks[kr], breaks[kr + 1], lines[kr], stats[2])
    out[3] = crossing_sigma(lines[kl], stats[1], lines[kr], stats[2], out[0], out[1], s_min)
    out[5] = support(y, z, w, m, breaks[kl + 1], out[0], out[1])
    out[0] += y0
    out[1] += z0
    out[2] = _top_angle(y, z, w, breaks[0], breaks[1], breaks[k_seg - 1], m, stats[3])
    out[4] = angle_sigma(stats[3], s_min)
    return st.OK, 0.0, rms, total
