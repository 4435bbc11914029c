"""Compiled robust line-segmentation kernels (numba, ``cache=True``, single-threaded).

A profile is segmented into K straight segments in point order. Lines are total least
squares (TLS) fits. Breaks are placed by a prefix-sum two-line split (the TLS cost of every
split position of a range at once) and refined by iteratively reweighted least squares
with Tukey's biweight; the final lines are unweighted TLS fits of each segment's inliers,
so noise-free points give exact lines.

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
_NO_LINE = np.zeros(4)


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
def _prefix(y, z, a, b, cum, line1, cut1, line2, cut2, weighted):
    """Prefix sums of (w, w y, w z, w yy, w zz, w yz) over ``[a, b)`` into ``cum[:6]``.

    ``w = 1`` unless ``weighted``; then ``w`` is the Tukey biweight of the point's distance
    to the nearer of the two lines (cut-offs ``cut1``, ``cut2`` in m).
    """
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
    for r in range(6):
        cum[r, 0] = 0.0
    for k in range(b - a):
        i = a + k
        yi = y[i]
        zi = z[i]
        wi = 1.0
        if weighted:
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


@njit(cache=True, error_model="numpy", fastmath=_REASSOC)
def _biweight_sums(y, z, a, b, line1, cut1, line2, cut2, out):
    """``out`` (6,) <- the sums of (w, w y, w z, w yy, w zz, w yz) over ``[a, b)``, ``w`` the
    Tukey biweight of the distance to the nearer of the two lines (as :func:`_prefix`); one
    reassociated (vectorised) pass."""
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
    """Biweighted prefix sums of ``[a, b)`` (as :func:`_prefix` with ``weighted``) where a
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
    _prefix(y, z, a, b, cum, _NO_LINE, 1.0, _NO_LINE, 1.0, False)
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
