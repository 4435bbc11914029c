"""Per-profile quality figures of the compiled kernels: predicted sigmas and corner support.

A TLS line fitted to ``n`` inliers with residual sum of squares ``cost`` (m^2) and spread
``spread`` = sum of the squared along-line coordinates about the centroid (m^2) has noise
``s2 = cost / (n - 2)`` normal to it; its normal offset at along-line coordinate ``u`` from
the centroid has variance ``s2 (1/n + u^2 / spread)`` and its direction variance
``s2 / spread`` (rad^2). The intersection of two lines at angle ``phi`` moves by each line's
offset error over ``sin(phi)``. These are first-order predictions for independent, Gaussian
residuals: a gross error they do not see (a wrong role, a wrong segment) is the gates' job.
"""

from __future__ import annotations

import math

from numba import njit

from pathcorr.features._fit import CY, CZ, TY, TZ, residual, sine_between

SUPPORT_RADIUS = 1e-3
"""Inliers within this distance (m) of the feature point are its support."""


@njit(cache=True, error_model="numpy")
def line_moments(y, z, w, a, b, line, stats):
    """``stats`` (3,) <- (inliers, residual sum of squares m^2, along-line spread m^2) of the
    points ``[a, b)`` with ``w > 0`` about ``line`` (its centroid and direction)."""
    n = 0
    cost = 0.0
    spread = 0.0
    for i in range(a, b):
        if w[i] > 0.0:
            r = residual(line, y[i], z[i])
            s = (y[i] - line[CY]) * line[TY] + (z[i] - line[CZ]) * line[TZ]
            n += 1
            cost += r * r
            spread += s * s
    stats[0] = n
    stats[1] = cost
    stats[2] = spread


@njit(cache=True, error_model="numpy")
def noise_var(stats, sigma_min):
    """Normal noise variance (m^2) of a fitted line, floored at ``sigma_min`` squared."""
    return max(stats[1] / max(stats[0] - 2.0, 1.0), sigma_min * sigma_min)


@njit(cache=True, error_model="numpy")
def offset_var(line, stats, py, pz, sigma_min):
    """Variance (m^2) of the line's normal offset at the foot of point ``(py, pz)``."""
    u = (py - line[CY]) * line[TY] + (pz - line[CZ]) * line[TZ]
    return noise_var(stats, sigma_min) * (1.0 / max(stats[0], 1.0) + u * u / max(stats[2], 1e-300))


@njit(cache=True, error_model="numpy")
def angle_sigma(stats, sigma_min):
    """Predicted standard deviation (rad) of a fitted line's direction."""
    return math.sqrt(noise_var(stats, sigma_min) / max(stats[2], 1e-300))


@njit(cache=True, error_model="numpy")
def crossing_sigma(l1, s1, l2, s2, py, pz, sigma_min):
    """Predicted rms error (m) of the intersection ``(py, pz)`` of lines ``l1``, ``l2``."""
    sine = max(sine_between(l1, l2), 1e-12)
    var = offset_var(l1, s1, py, pz, sigma_min) + offset_var(l2, s2, py, pz, sigma_min)
    return math.sqrt(var) / sine


_BEYOND = 16
"""Consecutive points beyond the radius that end a support scan (points run in ray order)."""


@njit(cache=True, error_model="numpy")
def support(y, z, w, m, start, py, pz):
    """Inliers (``w > 0``) within :data:`SUPPORT_RADIUS` of ``(py, pz)``, scanning from the
    point ``start`` near it both ways until :data:`_BEYOND` consecutive points lie outside."""
    count = 0
    r2 = SUPPORT_RADIUS * SUPPORT_RADIUS
    for step in (-1, 1):
        i = start if step > 0 else start - 1
        outside = 0
        while 0 <= i < m and outside < _BEYOND:
            dy = y[i] - py
            dz = z[i] - pz
            if dy * dy + dz * dz <= r2:
                outside = 0
                count += 1 if w[i] > 0.0 else 0
            else:
                outside += 1
            i += step
    return count


@njit(cache=True, error_model="numpy")
def from_fit(count, moments, stats):
    """``stats`` (3,) <- (inliers, residual sum of squares, spread) of a segment's final fit."""
    stats[0] = count
    stats[1] = moments[0]
    stats[2] = moments[1]
