"""Compiled robust line kernels (numba, ``cache=True``, single-threaded): TLS lines, the
prefix-sum two-line split, medians, Tukey-IRLS lines, intersections.

Lines are total least squares (TLS) fits. A split is placed by the TLS cost of every split
position of a range at once (prefix sums). The K-segment robust fit that refines the breaks
lives in :mod:`pathcorr.features._segment`.

Lines are stored as rows ``(cy, cz, ty, tz)``: a point on the line (the inliers' centroid)
and the unit direction. ``normal = (-tz, ty)``. Coordinates are expected centred (about the
profile's mean point) so that the prefix sums keep their precision.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

CY, CZ, TY, TZ = 0, 1, 2, 3
_REASSOC = {"reassoc", "contract", "nsz"}
"""fastmath flags of the reductions: reordering sums lets LLVM vectorise them; nothing is
assumed about NaN or infinity."""


@njit(cache=True, error_model="numpy")
def compact(profile, y, z, idx):
    """Copy the finite rows of ``profile`` (n, 2) into ``y, z`` centred about their mean.

    ``idx`` receives each point's row (ray index). Returns (m, y0, z0, ymin, ymax, zmin,
    zmax) with the bounding box in profile coordinates.
    """
    m = 0
    sy = 0.0
    sz = 0.0
    for i in range(profile.shape[0]):
        a = profile[i, 0]
        b = profile[i, 1]
        if math.isfinite(a) and math.isfinite(b):
            y[m] = a
            z[m] = b
            idx[m] = i
            sy += a
            sz += b
            m += 1
    if m == 0:
        return 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    y0 = sy / m
    z0 = sz / m
    ymin = np.inf
    ymax = -np.inf
    zmin = np.inf
    zmax = -np.inf
    for i in range(m):
        ymin = min(ymin, y[i])
        ymax = max(ymax, y[i])
        zmin = min(zmin, z[i])
        zmax = max(zmax, z[i])
        y[i] -= y0
        z[i] -= z0
    return m, y0, z0, ymin, ymax, zmin, zmax


@njit(cache=True, error_model="numpy")
def _line_from_moments(my, mz, syy, szz, syz, line):
    """TLS line through the mean (my, mz) with centred scatter (syy, szz, syz)."""
    theta = 0.5 * math.atan2(2.0 * syz, syy - szz)  # major axis
    line[CY] = my
    line[CZ] = mz
    line[TY] = math.cos(theta)
    line[TZ] = math.sin(theta)


@njit(cache=True, error_model="numpy")
def fit_line(y, z, w, a, b, line):
    """Weighted TLS line of points ``[a, b)`` into ``line`` (4,); returns its cost
    (weighted sum of squared distances, m^2), -1 when the points have no weight.

    Two passes (mean, then centred moments): exact for points on a line.
    """
    sw = 0.0
    sy = 0.0
    sz = 0.0
    for i in range(a, b):
        sw += w[i]
        sy += w[i] * y[i]
        sz += w[i] * z[i]
    if sw <= 0.0:
        return -1.0
    my = sy / sw
    mz = sz / sw
    syy = 0.0
    szz = 0.0
    syz = 0.0
    for i in range(a, b):
        dy = y[i] - my
        dz = z[i] - mz
        syy += w[i] * dy * dy
        szz += w[i] * dz * dz
        syz += w[i] * dy * dz
    _line_from_moments(my, mz, syy, szz, syz, line)
    d = math.sqrt(0.25 * (syy - szz) * (syy - szz) + syz * syz)
    return max(0.5 * (syy + szz) - d, 0.0)


@njit(cache=True, error_model="numpy")
def residual(line, py, pz):
    """Signed distance (m) of point (py, pz) from a line."""
    return (pz - line[CZ]) * line[TY] - (py - line[CY]) * line[TZ]


@njit(cache=True, error_model="numpy")
def _prefix(y, z, a, b, cum):
    """Prefix sums of (1, y, z, yy, zz, yz) over ``[a, b)`` into ``cum[:6]``."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    s4 = 0.0
    s5 = 0.0
    for r in range(6):
        cum[r, 0] = 0.0
    for k in range(b - a):
        i = a + k
        yi = y[i]
        zi = z[i]
        s0 += 1.0
        s1 += yi
        s2 += zi
        s3 += yi * yi
        s4 += zi * zi
        s5 += yi * zi
        cum[0, k + 1] = s0
        cum[1, k + 1] = s1
        cum[2, k + 1] = s2
        cum[3, k + 1] = s3
        cum[4, k + 1] = s4
        cum[5, k + 1] = s5


@njit(cache=True, error_model="numpy")
def _weighted_prefix(y, z, w, a, b, cum):
    """Prefix sums of (w, w y, w z, w yy, w zz, w yz) over ``[a, b)`` into ``cum[:6]``
    (:func:`_prefix` with per-point weights ``w``)."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    s4 = 0.0
    s5 = 0.0
    for r in range(6):
        cum[r, 0] = 0.0
    for k in range(b - a):
        i = a + k
        wi = w[i]
        s0 += wi
        s1 += wi * y[i]
        s2 += wi * z[i]
        s3 += wi * y[i] * y[i]
        s4 += wi * z[i] * z[i]
        s5 += wi * y[i] * z[i]
        cum[0, k + 1] = s0
        cum[1, k + 1] = s1
        cum[2, k + 1] = s2
        cum[3, k + 1] = s3
        cum[4, k + 1] = s4
        cum[5, k + 1] = s5


@njit(cache=True, error_model="numpy")
def _tls_cost(cum, lo, hi):
    """Weighted TLS cost (m^2) of prefix range ``[lo, hi)``; 1e300 if it has no weight."""
    sw = cum[0, hi] - cum[0, lo]
    if sw <= 1e-12:
        return 1e300
    sy = cum[1, hi] - cum[1, lo]
    sz = cum[2, hi] - cum[2, lo]
    inv = 1.0 / sw
    syy = cum[3, hi] - cum[3, lo] - sy * sy * inv
    szz = cum[4, hi] - cum[4, lo] - sz * sz * inv
    syz = cum[5, hi] - cum[5, lo] - sy * sz * inv
    d = math.sqrt(0.25 * (syy - szz) * (syy - szz) + syz * syz)
    return max(0.5 * (syy + szz) - d, 0.0)


@njit(cache=True, error_model="numpy")
def _scan(cum, n, k_lo, k_hi, stride):
    """Best split k in ``[k_lo, k_hi]`` (step ``stride``) of prefix sums over n points."""
    best = 1e299
    best_k = -1
    for k in range(k_lo, k_hi + 1, stride):
        cost = _tls_cost(cum, 0, k) + _tls_cost(cum, k, n)
        if cost < best:
            best = cost
            best_k = k
    return best_k


@njit(cache=True, error_model="numpy")
def _best_in_prefix(cum, n, min_pts, centre, window, stride):
    """Best split k of prefix sums over n points, within ``window`` of ``centre`` (negative
    window: anywhere), on a grid of ``stride`` refined around its best; -1 if none."""
    k_lo = min_pts
    k_hi = n - min_pts
    if window >= 0:
        k_lo = max(k_lo, centre - window)
        k_hi = min(k_hi, centre + window)
    if k_lo > k_hi:
        return -1
    k = _scan(cum, n, k_lo, k_hi, stride)
    if stride > 1 and k >= 0:
        k = _scan(cum, n, max(k_lo, k - stride + 1), min(k_hi, k + stride - 1), 1)
    return k


@njit(cache=True, error_model="numpy")
def best_split(y, z, a, b, min_pts, cum, stride):
    """Split index j of ``[a, b)`` minimising the TLS cost of ``[a, j)`` plus ``[j, b)``
    (unit weights, both sides >= ``min_pts`` points, candidates on a grid of ``stride``
    refined around the best). ``cum`` (6, >= b - a + 1) is scratch. -1 if impossible."""
    if b - a < 2 * min_pts:
        return -1
    _prefix(y, z, a, b, cum)
    k = _best_in_prefix(cum, b - a, min_pts, 0, -1, stride)
    return a + k if k >= 0 else -1


@njit(cache=True, error_model="numpy")
def _line_from_prefix(cum, lo, hi, line):
    """Refit ``line`` from prefix range ``[lo, hi)``; keeps it when there is no weight."""
    sw = cum[0, hi] - cum[0, lo]
    if sw > 1e-12:
        sy = cum[1, hi] - cum[1, lo]
        sz = cum[2, hi] - cum[2, lo]
        my = sy / sw
        mz = sz / sw
        _line_from_moments(my, mz, cum[3, hi] - cum[3, lo] - sy * my,
                           cum[4, hi] - cum[4, lo] - sz * mz, cum[5, hi] - cum[5, lo] - sy * mz,
                           line)


@njit(cache=True, error_model="numpy")
def select(buf, lo, hi, k):
    """k-th smallest of ``buf[lo:hi]`` (reorders that slice in place)."""
    k += lo
    hi -= 1
    while hi > lo:
        pivot = buf[(lo + hi) // 2]
        i = lo
        j = hi
        while i <= j:
            while buf[i] < pivot:
                i += 1
            while buf[j] > pivot:
                j -= 1
            if i <= j:
                buf[i], buf[j] = buf[j], buf[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return buf[k]


_SCALE_SAMPLES = 64
"""At most this many residuals per segment enter its median (evenly subsampled)."""


@njit(cache=True, error_model="numpy")
def robust_cuts(y, z, breaks, lines, tukey_c, sigma_min, buf, cuts):
    """Per segment: ``cuts[k] = c * max(1.4826 * median |residual to line k|, sigma_min)``."""
    for k in range(lines.shape[0]):
        med = _median_abs_residual(y, z, breaks[k], breaks[k + 1], lines[k], buf)
        cuts[k] = tukey_c * max(1.4826 * med, sigma_min)


@njit(cache=True, error_model="numpy")
def _median_abs_residual(y, z, a, b, line, buf):
    """Median |residual| of points ``[a, b)`` to ``line``, from at most
    :data:`_SCALE_SAMPLES` evenly spaced points; ``buf[a:]`` is scratch."""
    stride = max(1, (b - a) // _SCALE_SAMPLES)
    q = a
    for i in range(a, b, stride):
        buf[q] = abs(residual(line, y[i], z[i]))
        q += 1
    return select(buf, a, q, (q - a) // 2) if q > a else 0.0


@njit(cache=True, error_model="numpy", fastmath=_REASSOC)
def _irls_pass(y, z, a, b, stride, line, cut):
    """Refit ``line`` in one pass to every ``stride``-th point of ``[a, b)``, weighted by
    Tukey's biweight of the distance to the current line (cut-off ``cut``, m); a
    non-positive ``cut`` weights every point 1 (and ignores the current line)."""
    cy, cz, ty, tz = line[CY], line[CZ], line[TY], line[TZ]
    unit = cut <= 0.0
    inv = 0.0 if unit else 1.0 / cut
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    s4 = 0.0
    s5 = 0.0
    for i in range(a, b, stride):
        u = ((z[i] - cz) * ty - (y[i] - cy) * tz) * inv
        v = max(1.0 - u * u, 0.0)
        wi = 1.0 if unit else v * v
        wy = wi * y[i]
        wz = wi * z[i]
        s0 += wi
        s1 += wy
        s2 += wz
        s3 += wy * y[i]
        s4 += wz * z[i]
        s5 += wy * z[i]
    if s0 > 1e-12:
        my = s1 / s0
        mz = s2 / s0
        _line_from_moments(my, mz, s3 - s1 * my, s4 - s2 * mz, s5 - s1 * mz, line)


@njit(cache=True, error_model="numpy")
def robust_line(y, z, a, b, stride, rounds, tukey_c, sigma_min, buf, line):
    """Tukey-IRLS TLS line through every ``stride``-th point of ``[a, b)`` (``rounds``
    reweightings, each scaled by the median residual) into ``line``; ``buf`` is scratch."""
    _irls_pass(y, z, a, b, stride, line, 0.0)
    for _ in range(rounds):
        cut = tukey_c * max(1.4826 * _median_abs_residual(y, z, a, b, line, buf), sigma_min)
        _irls_pass(y, z, a, b, stride, line, cut)


@njit(cache=True, error_model="numpy")
def intersect(l1, l2, out):
    """Intersection of two lines into ``out`` (2,); False when (nearly) parallel."""
    det = l1[TY] * l2[TZ] - l1[TZ] * l2[TY]
    if abs(det) < 1e-9:
        return False
    dy = l2[CY] - l1[CY]
    dz = l2[CZ] - l1[CZ]
    t = (dy * l2[TZ] - dz * l2[TY]) / det
    out[0] = l1[CY] + t * l1[TY]
    out[1] = l1[CZ] + t * l1[TZ]
    return True


@njit(cache=True, error_model="numpy")
def folded_angle(line):
    """Angle (rad) of a line's direction in (-pi/2, pi/2]."""
    ty = line[TY]
    tz = line[TZ]
    if ty < 0.0 or (ty == 0.0 and tz < 0.0):
        ty = -ty
        tz = -tz
    return math.atan2(tz, ty)


@njit(cache=True, error_model="numpy")
def sine_between(l1, l2):
    """|sin| of the angle between two lines."""
    return abs(l1[TY] * l2[TZ] - l1[TZ] * l2[TY])
