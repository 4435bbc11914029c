"""The K-segment robust fit: lines of consecutive segments and the breaks between them.

A profile is segmented into K straight segments in point order. Breaks are placed first (by
the caller), then refined by iteratively reweighted least squares with Tukey's biweight:
each round moves every break to the best biweighted two-line split within a window and
refits both lines from the same sums; the final lines are unweighted TLS fits of each
segment's inliers, so noise-free points give exact lines. Compiled with numba.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pathcorr.features._fit import (
    _REASSOC,
    CY,
    CZ,
    TY,
    TZ,
    _best_in_prefix,
    _line_from_moments,
    _line_from_prefix,
    robust_cuts,
    robust_line,
)


@njit(cache=True, error_model="numpy", fastmath=_REASSOC)
def _biweight_sums(y, z, a, b, line1, cut1, line2, cut2, out):
    """``out`` (6,) <- the sums of (w, w y, w z, w yy, w zz, w yz) over ``[a, b)``, ``w`` the
    Tukey biweight of the distance to the nearer of the two lines (cut-offs ``cut1``,
    ``cut2``, m); one reassociated (vectorised) pass."""
    c1y, c1z, t1y, t1z = line1[CY], line1[CZ], line1[TY], line1[TZ]
    c2y, c2z, t2y, t2z = line2[CY], line2[CZ], line2[TY], line2[TZ]
    inv1 = 1.0 / cut1
    inv2 = 1.0 / cut2
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    s4 = 0.0
    s5 = 0.0
    for i in range(a, b):
        yi = y[i]
        zi = z[i]
        u1 = ((zi - c1z) * t1y - (yi - c1y) * t1z) * inv1
        u2 = ((zi - c2z) * t2y - (yi - c2y) * t2z) * inv2
        v = max(1.0 - min(u1 * u1, u2 * u2), 0.0)
        wi = v * v
        wy = wi * yi
        wz = wi * zi
        s0 += wi
        s1 += wy
        s2 += wz
        s3 += wy * yi
        s4 += wz * zi
        s5 += wy * zi
    out[0] = s0
    out[1] = s1
    out[2] = s2
    out[3] = s3
    out[4] = s4
    out[5] = s5


@njit(cache=True, error_model="numpy")
def _window_prefix(y, z, a, b, cum, line1, cut1, line2, cut2, k_lo, k_hi):
    """Biweighted prefix sums of ``[a, b)`` (:func:`_biweight_sums`) where a
    split is looked for: ``cum[:, k]`` for ``k`` in ``[k_lo, k_hi]``, ``cum[:, 0]`` (zero) and
    ``cum[:, b - a]`` (the total); the stretches outside the window are summed in one
    vectorised pass each, without storing their prefixes."""
    n = b - a
    part = np.empty(6)
    for r in range(6):
        cum[r, 0] = 0.0
    _biweight_sums(y, z, a, a + k_lo, line1, cut1, line2, cut2, part)
    s0, s1, s2, s3, s4, s5 = part[0], part[1], part[2], part[3], part[4], part[5]
    c1y, c1z, t1y, t1z = line1[CY], line1[CZ], line1[TY], line1[TZ]
    c2y, c2z, t2y, t2z = line2[CY], line2[CZ], line2[TY], line2[TZ]
    inv1 = 1.0 / cut1
    inv2 = 1.0 / cut2
    cum[0, k_lo] = s0
    cum[1, k_lo] = s1
    cum[2, k_lo] = s2
    cum[3, k_lo] = s3
    cum[4, k_lo] = s4
    cum[5, k_lo] = s5
    for k in range(k_lo, k_hi):
        i = a + k
        yi = y[i]
        zi = z[i]
        u1 = ((zi - c1z) * t1y - (yi - c1y) * t1z) * inv1
        u2 = ((zi - c2z) * t2y - (yi - c2y) * t2z) * inv2
        v = max(1.0 - min(u1 * u1, u2 * u2), 0.0)
        wi = v * v
        wy = wi * yi
        wz = wi * zi
        s0 += wi
        s1 += wy
        s2 += wz
        s3 += wy * yi
        s4 += wz * zi
        s5 += wy * zi
        cum[0, k + 1] = s0
        cum[1, k + 1] = s1
        cum[2, k + 1] = s2
        cum[3, k + 1] = s3
        cum[4, k + 1] = s4
        cum[5, k + 1] = s5
    _biweight_sums(y, z, a + k_hi, b, line1, cut1, line2, cut2, part)
    cum[0, n] = s0 + part[0]
    cum[1, n] = s1 + part[1]
    cum[2, n] = s2 + part[2]
    cum[3, n] = s3 + part[3]
    cum[4, n] = s4 + part[4]
    cum[5, n] = s5 + part[5]


_WINDOW = 48
"""How far (points) a break may move per reweighting round."""

_CENTRAL = 256
"""Most points of a segment's central part that its starting line is fitted to."""


@njit(cache=True, error_model="numpy")
def segment_fit(y, z, breaks, lines, cuts, counts, n_iter, tukey_c, sigma_min, min_pts, w, buf,
                cum, moments, window=_WINDOW):
    """Robustly fit K lines to segments ``[breaks[k], breaks[k+1])`` and refine the breaks.

    Each round weights the points around every break by Tukey's biweight of their distance
    to the nearer of its two lines, moves the break to the best two-line split within
    ``window`` points and
    refits both lines from the same prefix sums. Finally every line is refit (unweighted
    TLS, twice) to its segment's inliers. ``breaks`` (K+1,) int is updated in place;
    ``lines`` (K, 4) receives the lines, ``cuts`` (K,) each segment's inlier cut-off (m,
    ``tukey_c`` robust scales), ``counts`` (K,) its inliers and ``w[:m]`` the inlier mask
    (1.0 / 0.0), ``moments`` (K, 2) each line's residual sum of squares and along-line spread
(m^2, about its centroid). ``buf`` (m,) and ``cum`` (6, m+1) are scratch. Returns (inliers,
rms m).
    """
    k_seg = lines.shape[0]
    for k in range(k_seg):  # start from each segment's central half, away from the breaks,
        # at most its central _CENTRAL points (contiguous: one vectorised pass per round)
        q = max((breaks[k + 1] - breaks[k]) // 4, (breaks[k + 1] - breaks[k] - _CENTRAL) // 2)
        robust_line(y, z, breaks[k] + q, breaks[k + 1] - q, 1, 2, tukey_c, sigma_min, buf,
                    lines[k])
    for _ in range(n_iter):
        robust_cuts(y, z, breaks, lines, tukey_c, sigma_min, buf, cuts)
        for k in range(1, k_seg):
            lo = breaks[k - 1]
            hi = breaks[k + 1]
            centre = breaks[k] - lo
            k_lo = max(min_pts, centre - window)
            k_hi = min(hi - lo - min_pts, centre + window)
            if k_lo > k_hi:
                continue
            _window_prefix(y, z, lo, hi, cum, lines[k - 1], cuts[k - 1], lines[k], cuts[k], k_lo,
                           k_hi)
            j = _best_in_prefix(cum, hi - lo, min_pts, centre, window, 1)
            if j >= 0:
                breaks[k] = lo + j
                _line_from_prefix(cum, 0, j, lines[k - 1])
                _line_from_prefix(cum, j, hi - lo, lines[k])
    robust_cuts(y, z, breaks, lines, tukey_c, sigma_min, buf, cuts)
    total = 0
    ss = 0.0
    for k in range(k_seg):  # twice: the refit line's own inliers (a mask taken from a line
        # pulled by points beyond the break would keep them)
        _inlier_fit(y, z, breaks[k], breaks[k + 1], lines[k], cuts[k], w)
        c, cost, spread = _inlier_fit(y, z, breaks[k], breaks[k + 1], lines[k], cuts[k], w)
        counts[k] = c
        moments[k, 0] = cost
        moments[k, 1] = spread
        total += c
        ss += cost
    return total, math.sqrt(ss / total) if total > 0 else np.inf


@njit(cache=True, error_model="numpy", fastmath=_REASSOC)
def _inlier_fit(y, z, a, b, line, cut, w):
    """Refit ``line`` (unweighted TLS) to the points of ``[a, b)`` within ``cut`` of it; the
    mask goes to ``w[a:b]``. Returns (inliers, sum of squared distances to the new line, spread
along it about the centroid), m^2.

    One pass of raw moments in the centred coordinates: exact to rounding for points on a
    line.
    """
    cy, cz, ty, tz = line[CY], line[CZ], line[TY], line[TZ]
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    s4 = 0.0
    s5 = 0.0
    for i in range(a, b):
        r = (z[i] - cz) * ty - (y[i] - cy) * tz
        wi = 1.0 if abs(r) <= cut else 0.0
        w[i] = wi
        wy = wi * y[i]
        wz = wi * z[i]
        s0 += wi
        s1 += wy
        s2 += wz
        s3 += wy * y[i]
        s4 += wz * z[i]
        s5 += wy * z[i]
    if s0 < 1.0:
        return 0, 0.0, 0.0
    my = s1 / s0
    mz = s2 / s0
    syy = s3 - s1 * my
    szz = s4 - s2 * mz
    syz = s5 - s1 * mz
    _line_from_moments(my, mz, syy, szz, syz, line)
    d = math.sqrt(0.25 * (syy - szz) * (syy - szz) + syz * syz)
    return int(s0 + 0.5), max(0.5 * (syy + szz) - d, 0.0), 0.5 * (syy + szz) + d
