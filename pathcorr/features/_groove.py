"""The V-groove's run cut into straight pieces, and the bevels' attachment to their plate tops.

A groove is not always two bevels meeting at a root: with a root gap the run between the
plate tops holds bevel, root face, the backing (or nothing) seen through the gap, root face,
bevel, and any of them may be lost to the laser's shadow or the camera. :func:`cut_pieces`
cuts the run into straight pieces (split at the best two-line break, outliers left out, while
a piece does not fit one line within the plate tops' noise); :func:`merge_tops` gives a top's
tail back to it and :func:`merge_collinear` joins pieces on one line. The bevels are the
outermost pieces, and :func:`attached` checks that each of them starts at its plate top's
edge: a bevel the camera did not see leaves the root face or the backing as the outermost
piece, whose line crosses the other bevel nowhere near the apex.

Compiled with numba; called from :func:`pathcorr.features.vgroove.extract_vgroove`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pathcorr.features._fit import (
    CY,
    CZ,
    TY,
    TZ,
    _best_in_prefix,
    _irls_pass,
    _median_abs_residual,
    _weighted_prefix,
    intersect,
    residual,
    select,
    sine_between,
)

MIN_PIECE = 6
"""Fewest points of a piece the run is cut into."""

MAX_PIECES = 8
"""Most pieces of a groove run: bevel, root face, backing, root face, bevel and three spare
(splits that :func:`merge_collinear` undoes)."""

_STRAIGHT = 0.1
"""A piece is straight when at most this fraction of its points lies beyond the noise
cut-off of its robust line (outliers 2 %, a burst of 10 % near the root, corner points)..."""

_BENT = 1.25
"""... and its robust scale is at most this many times the plate tops' (a blunt corner
between a short backing and a bevel bends the residuals without many beyond the cut-off)."""


_CANDIDATES = 12
"""Point pairs tried for a piece's starting line (:func:`piece_line`)..."""

_CANDIDATE_SAMPLES = 48
"""... each judged by the median residual of at most this many of the piece's points."""


@njit(cache=True, error_model="numpy")
def _median_sampled(y, z, lo, hi, line, buf):
    """Median |residual| of at most :data:`_CANDIDATE_SAMPLES` evenly spaced points of
    ``[lo, hi)`` to ``line``; ``buf[lo:]`` is scratch."""
    stride = max(1, (hi - lo) // _CANDIDATE_SAMPLES)
    q = lo
    for i in range(lo, hi, stride):
        buf[q] = abs(residual(line, y[i], z[i]))
        q += 1
    return select(buf, lo, q, (q - lo) // 2)


@njit(cache=True, error_model="numpy")
def piece_line(y, z, lo, hi, tukey_c, sigma_min, buf, line):
    """Robust TLS line of the points ``[lo, hi)`` into ``line``: of the lines through pairs
    of points half the piece apart, the one with the least median residual, then three
    Tukey reweightings. A least-squares start, as :func:`robust_line` takes, is pulled so far
    by one outlier of a few mm in a short piece that reweighting does not recover."""
    half = max(1, (hi - lo) // 2)
    step = max(1, (hi - lo - half) // _CANDIDATES)
    best = math.inf
    for i in range(lo, hi - half, step):
        j = i + half
        dy = y[j] - y[i]
        dz = z[j] - z[i]
        norm = math.hypot(dy, dz)
        if norm <= 0.0:
            continue
        line[CY] = y[i]
        line[CZ] = z[i]
        line[TY] = dy / norm
        line[TZ] = dz / norm
        med = _median_sampled(y, z, lo, hi, line, buf)
        if med < best:
            best = med
            by, bz, bty, btz = y[i], z[i], dy / norm, dz / norm
    if best == math.inf:
        return
    line[CY] = by
    line[CZ] = bz
    line[TY] = bty
    line[TZ] = btz
    stride = max(1, (hi - lo) // 128)
    for _ in range(3):
        cut = tukey_c * max(1.4826 * _median_abs_residual(y, z, lo, hi, line, buf), sigma_min)
        _irls_pass(y, z, lo, hi, stride, line, cut)


@njit(cache=True, error_model="numpy")
def _is_straight(y, z, lo, hi, scale, tukey_c, sigma_min, buf, line):
    """True when the robust line of ``[lo, hi)`` holds all but :data:`_STRAIGHT` of its
    points within ``tukey_c`` times the noise ``scale`` (m) and its own robust scale is at
    most :data:`_BENT` times ``scale``."""
    piece_line(y, z, lo, hi, tukey_c, sigma_min, buf, line)
    cut = tukey_c * scale
    beyond = 0
    for i in range(lo, hi):
        r = abs(residual(line, y[i], z[i]))
        buf[i] = r
        if r > cut:
            beyond += 1
    return (beyond <= _STRAIGHT * (hi - lo)
            and 1.4826 * select(buf, lo, hi, (hi - lo) // 2) <= _BENT * scale)


LOST_RAYS = 3
"""Rays that may be lost anywhere along a bevel (dropouts) whatever the distance their
points would cover: on a steep bevel and a coarse sensor one ray is 0.15 mm of bevel."""

_SPLIT_SINE = math.sin(math.radians(10.0))
"""Neighbouring lines within 10 deg of each other are one surface (a bevel and a root face
differ by 25-35 deg, bevels by 50 deg or more)."""


_WILD = 6.0
"""A point farther than this many noise scales from the median of its five neighbours'
residuals is left out of the split cost (outliers; corners bend the residuals smoothly)."""


@njit(cache=True, error_model="numpy")
def _robust_split(y, z, lo, hi, line, scale, w, cum):
    """Best two-line split of ``[lo, hi)`` (TLS, both sides >= :data:`MIN_PIECE` points)
    with wild points (:data:`_WILD`, residuals to ``line``) weighted 0: one outlier of a few
    mm costs more than a corner, and would take the split. ``w[lo:hi]`` is scratch."""
    n = hi - lo
    for i in range(lo, hi):  # residuals to cum[5] (scratch until the prefix sums below)
        cum[5, i - lo] = residual(line, y[i], z[i])
    five = np.empty(5)
    for i in range(lo, hi):
        a = max(0, min(i - lo - 2, n - 5))
        q = min(5, n - a)
        for k in range(q):  # insertion sort of the (up to) five neighbours' residuals
            v = cum[5, a + k]
            j = k
            while j > 0 and five[j - 1] > v:
                five[j] = five[j - 1]
                j -= 1
            five[j] = v
        w[i] = 0.0 if abs(cum[5, i - lo] - five[q // 2]) > _WILD * scale else 1.0
    _weighted_prefix(y, z, w, lo, hi, cum)
    k = _best_in_prefix(cum, n, MIN_PIECE, 0, -1, max(1, n // 96))
    return lo + k if k >= 0 else -1


@njit(cache=True, error_model="numpy")
def cut_pieces(y, z, a, b, scale, tukey_c, sigma_min, w, buf, cum, line, bounds):
    """Cut the run ``[a, b)`` into at most :data:`MAX_PIECES` straight pieces.

    ``bounds`` (MAX_PIECES + 1,) receives the piece boundaries ``a = bounds[0] < ... <
    bounds[P] = b``; ``scale`` (m) is the plate tops' robust noise scale.
    A piece is split at its best two-line break (TLS without its wild points,
    :func:`_robust_split`; ``w`` scratch) while it is not
    straight and both halves keep :data:`MIN_PIECE` points (``line`` (4,) scratch). A split
    that outliers or a blunt corner put in one surface is undone by :func:`merge_collinear`.
    Returns P.
    """
    bounds[0] = a
    bounds[1] = b
    n_pieces = 1
    done = 0  # pieces [0, done) are final
    while done < n_pieces:
        lo = bounds[done]
        hi = bounds[done + 1]
        if (n_pieces == MAX_PIECES or hi - lo < 2 * MIN_PIECE
                or _is_straight(y, z, lo, hi, scale, tukey_c, sigma_min, buf, line)):
            done += 1
            continue
        j = _robust_split(y, z, lo, hi, line, scale, w, cum)
        if j < 0:
            done += 1
            continue
        for k in range(n_pieces, done, -1):
            bounds[k + 1] = bounds[k]
        bounds[done + 1] = j
        n_pieces += 1
    return n_pieces


@njit(cache=True, error_model="numpy")
def _edge(w, lo, hi, step):
    """The first inlier of ``[lo, hi)`` scanning from its end ``step`` points away (+1: from
    ``lo`` up, -1: from ``hi - 1`` down); -1 if none."""
    i = lo if step > 0 else hi - 1
    while lo <= i < hi:
        if w[i] > 0.0:
            return i
        i += step
    return -1


_JUMP = 1.5
"""A jump over a few lost rays may cover this many times the surface's own distance per
ray: a steep bevel's points lie far apart, but the backing next to its foot lies farther."""

_SPACING_PAIRS = 64
"""Consecutive inlier pairs next to a segment's end that measure its distance per ray."""


@njit(cache=True, error_model="numpy")
def ray_spacing(y, z, w, idx, lo, hi, step, buf):
    """Median distance (m) per ray between consecutive inliers of ``[lo, hi)``, from the
    :data:`_SPACING_PAIRS` pairs next to its end in direction ``-step`` (``step`` +1: from
    ``lo`` up, -1: from ``hi - 1`` down); ``buf[lo:]`` is scratch; 0 without pairs."""
    i = lo if step > 0 else hi - 1
    prev = -1
    q = lo
    while lo <= i < hi and q - lo < _SPACING_PAIRS:
        if w[i] > 0.0:
            if prev >= 0:
                buf[q] = math.hypot(y[i] - y[prev], z[i] - z[prev]) / max(abs(idx[i] - idx[prev]), 1)
                q += 1
            prev = i
        i += step
    return select(buf, lo, q, (q - lo) // 2) if q > lo else 0.0


@njit(cache=True, error_model="numpy")
def plausible_jump(dist, rays, spacing, max_gap):
    """True when two points ``rays`` rays apart at ``dist`` (m) may lie on one surface whose
    points lie ``spacing`` (m) per ray apart: ``dist`` within ``max_gap``, or at most
    :data:`LOST_RAYS` rays lost and ``dist`` within :data:`_JUMP` times ``rays`` spacings."""
    return dist <= max_gap or (rays - 1 <= LOST_RAYS and dist <= _JUMP * rays * spacing)


@njit(cache=True, error_model="numpy")
def attached(y, z, w, idx, breaks, k_top, k_bevel, top, bevel, cut, max_gap, corner, buf):
    """Distance (m) between the plate top's edge point and its bevel's first point (0 when it
    is a plausible jump, :func:`plausible_jump`), the bevel attached at the top's edge; inf
    when it is not.

    Segments ``k_top`` and ``k_bevel`` are neighbours. The bevel is attached when the
    corner (top line x bevel line, into ``corner`` (2,)) lies within that distance (plus the
    corner's blur: points within ``cut`` of both lines) of both edge points. A root face or
    backing taken for a hidden bevel is not: its line meets the top far from the top's edge,
    or starts a whole bevel's length below it.
    """
    step = 1 if k_bevel > k_top else -1  # from the top towards the groove
    top_edge = _edge(w, breaks[k_top], breaks[k_top + 1], -step)
    bevel_edge = _edge(w, breaks[k_bevel], breaks[k_bevel + 1], step)
    if top_edge < 0 or bevel_edge < 0 or not intersect(top, bevel, corner):
        return math.inf
    gap = math.hypot(y[top_edge] - y[bevel_edge], z[top_edge] - z[bevel_edge])
    blur = 2.0 * cut / max(sine_between(top, bevel), 1e-12)
    reach = max(math.hypot(corner[0] - y[top_edge], corner[1] - z[top_edge]),
                math.hypot(corner[0] - y[bevel_edge], corner[1] - z[bevel_edge]))
    if reach > gap + blur:
        return math.inf
    spacing = max(ray_spacing(y, z, w, idx, breaks[k_top], breaks[k_top + 1], -step, buf),
                  ray_spacing(y, z, w, idx, breaks[k_bevel], breaks[k_bevel + 1], step, buf))
    return 0.0 if plausible_jump(gap, abs(idx[bevel_edge] - idx[top_edge]), spacing, max_gap) else gap


@njit(cache=True, error_model="numpy")
def _continues(y, z, lo, hi, top, piece, cut):
    """True when the piece ``[lo, hi)`` (robust line ``piece``) continues the plate top's
    line ``top``: parallel within 10 deg and its median point within ``cut`` of it."""
    if sine_between(top, piece) >= _SPLIT_SINE:
        return False
    near = 0
    for i in range(lo, hi):
        near += 1 if abs(residual(top, y[i], z[i])) <= cut else 0
    return 2 * near >= hi - lo


@njit(cache=True, error_model="numpy")
def merge_tops(y, z, m, bounds, n_pieces, scale, tukey_c, sigma_min, buf, line, other):
    """Give the plate tops back the outer pieces that continue them; returns the pieces left.

    The groove run is measured against one line through both tops: with a height mismatch
    between the plates (hi-lo) or a plate tilted against the other, the end of a top lies
    deeper than ``min_depth`` below that line and becomes the run's outermost piece, where
    the bevel should be. ``bounds`` as from :func:`cut_pieces` is updated in place.
    """
    cut = tukey_c * scale
    while n_pieces > 1:  # the left top [0, bounds[0])
        piece_line(y, z, 0, bounds[0], tukey_c, sigma_min, buf, line)
        piece_line(y, z, bounds[0], bounds[1], tukey_c, sigma_min, buf, other)
        if not _continues(y, z, bounds[0], bounds[1], line, other, cut):
            break
        for k in range(n_pieces):
            bounds[k] = bounds[k + 1]
        n_pieces -= 1
    while n_pieces > 1:  # the right top [bounds[P], m)
        end = bounds[n_pieces]
        piece_line(y, z, end, m, tukey_c, sigma_min, buf, line)
        piece_line(y, z, bounds[n_pieces - 1], end, tukey_c, sigma_min, buf, other)
        if not _continues(y, z, bounds[n_pieces - 1], end, line, other, cut):
            break
        n_pieces -= 1
    return n_pieces


@njit(cache=True, error_model="numpy")
def merge_collinear(y, z, bounds, n_pieces, scale, tukey_c, sigma_min, buf, line, other):
    """Join neighbouring pieces that lie on one line (a bevel cut in two around outliers or
    lost rays: its outer part alone would make a short, uncertain bevel); returns the pieces
    left. ``bounds`` as from :func:`cut_pieces` is updated in place."""
    cut = tukey_c * scale
    k = 0
    while k < n_pieces - 1:
        piece_line(y, z, bounds[k], bounds[k + 1], tukey_c, sigma_min, buf, line)
        piece_line(y, z, bounds[k + 1], bounds[k + 2], tukey_c, sigma_min, buf, other)
        if (_continues(y, z, bounds[k + 1], bounds[k + 2], line, other, cut)
                and _continues(y, z, bounds[k], bounds[k + 1], other, line, cut)):
            for j in range(k + 1, n_pieces):
                bounds[j] = bounds[j + 1]
            n_pieces -= 1
        else:
            k += 1
    return n_pieces
