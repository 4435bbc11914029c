"""Where the correction limits bind: violations, segments and their fixed neighbours.

A program's points are in path order; ``linked`` (n - 1,) says whether points ``i`` and
``i + 1`` are coupled by the rate limit (both take part in the limits and lie on one
chain). A *segment* is a half-open index range ``(start, stop)`` of points solved together;
every point outside all segments keeps its estimate exactly. A segment's *anchors* are
its linked neighbours just outside it (held at their estimates): the rate limit between
an anchor and the segment's end point is a constraint of the segment's problem.

Units: corrections ``[x, y, z, rx, ry, rz]`` in m, rad; rate bounds in m.
"""

from __future__ import annotations

import numpy as np

from pathcorr.cell.model import Limits

Segment = tuple[int, int]


def point_violations(c: np.ndarray, limits: Limits) -> np.ndarray:
    """(n,) bool: corrections ``c`` (n, 6) outside the translation or rotation ball or a DOF bound."""
    return ((np.linalg.norm(c[:, :3], axis=1) > limits.translation)
            | (np.linalg.norm(c[:, 3:], axis=1) > limits.rotation)
            | np.any(np.abs(c) > limits.dof, axis=1))


def rate_violations(c: np.ndarray, bound: np.ndarray, linked: np.ndarray) -> np.ndarray:
    """(n - 1,) bool: linked neighbours whose translation differs by more than ``bound`` (n - 1,) m."""
    return linked & (np.linalg.norm(np.diff(c[:, :3], axis=0), axis=1) > bound)


def find_segments(bad_point: np.ndarray, bad_pair: np.ndarray, linked: np.ndarray) -> list[Segment]:
    """Maximal linked runs of points that violate a limit themselves or through a bad pair.

    ``bad_point`` (n,) and ``bad_pair`` (n - 1,) bool (pair ``i`` = points ``i, i + 1``);
    ``linked`` (n - 1,) bool.
    """
    bad = bad_point.copy()
    bad[:-1] |= bad_pair
    bad[1:] |= bad_pair
    out: list[Segment] = []
    i, n = 0, bad.size
    while i < n:
        if not bad[i]:
            i += 1
            continue
        j = i + 1
        while j < n and bad[j] and linked[j - 1]:
            j += 1
        out.append((i, j))
        i = j
    return out


def chain_bounds(linked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and one-past-last index (n,) of the linked chain each point belongs to."""
    n = linked.size + 1
    breaks = np.flatnonzero(~linked) + 1
    starts = np.concatenate([[0], breaks])
    stops = np.concatenate([breaks, [n]])
    which = np.searchsorted(starts, np.arange(n), side="right") - 1
    return starts[which], stops[which]


def anchors(seg: Segment, linked: np.ndarray) -> tuple[int | None, int | None]:
    """Indices of the segment's fixed neighbours before and after it (``None`` if unlinked)."""
    start, stop = seg
    before = start - 1 if start > 0 and linked[start - 1] else None
    after = stop if stop <= linked.size and linked[stop - 1] else None
    return before, after


def grow(seg: Segment, left: int, right: int, first: np.ndarray, last: np.ndarray) -> Segment:
    """``seg`` grown by ``left`` / ``right`` points, within its chain (``first``, ``last`` (n,))."""
    start, stop = seg
    return max(start - left, int(first[start])), min(stop + right, int(last[stop - 1]))


def merge(segs: list[Segment], linked: np.ndarray) -> list[Segment]:
    """Sorted segments with overlapping or linked adjacent ones joined into one."""
    out: list[Segment] = []
    for start, stop in sorted(segs):
        if out and (start < out[-1][1] or (start == out[-1][1] and linked[start - 1])):
            out[-1] = (out[-1][0], max(out[-1][1], stop))
        else:
            out.append((start, stop))
    return out


def make_reachable(segs: list[Segment], c: np.ndarray, bound: np.ndarray,
                   linked: np.ndarray) -> list[Segment]:
    """Grow segments until their two anchors can be joined within the rate limit.

    A segment between anchors ``a`` and ``b`` has a feasible correction iff ``|c_b - c_a|``
    (translation) is at most the summed rate bounds from ``a`` to ``b`` (the straight
    interpolation between the anchors then satisfies every per-point limit, which both
    anchors do). Segments without two anchors are always feasible.
    """
    first, last = chain_bounds(linked)
    segs = merge(segs, linked)
    while True:
        changed = False
        for k, seg in enumerate(segs):
            before, after = anchors(seg, linked)
            if before is None or after is None:
                continue
            gap = np.linalg.norm(c[after, :3] - c[before, :3])
            if gap > bound[before:after].sum():
                size = seg[1] - seg[0]
                segs[k] = grow(seg, size, size, first, last)
                changed = True
        if not changed:
            return segs
        segs = merge(segs, linked)
