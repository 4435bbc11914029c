"""A station's re-finds as the estimate takes them: feature points and measurement rows.

A touch search measures along its direction; a laser re-find across the seam and along the
surface normal (the feature frame's y and z axes at its point); a 3-D point all three
work-object axes (:class:`estimation.line.RefindSet`).
"""

from __future__ import annotations

import numpy as np

from estimation.line import RefindSet
from pathcorr.cell.model import Cell
from pathcorr.line.model import REFIND_ROWS, Station


def refind_set(cell: Cell, station: Station) -> RefindSet:
    """The :class:`RefindSet` of ``station``'s re-finds on ``cell``'s work object."""
    m = len(station.refinds)
    feature, at = np.zeros(m, dtype=np.int64), np.zeros(m)
    p, axes = np.zeros((m, 3)), np.zeros((m, 3, 3))
    n_rows, noise = np.zeros(m, dtype=np.int64), np.zeros(m)
    for j, r in enumerate(station.refinds):
        f = cell.workobject.feature(r.feature)
        T = f.frame_at(r.at)
        feature[j], at[j], p[j] = cell.workobject.feature_index(r.feature), r.at, T[:3, 3]
        n_rows[j], noise[j] = REFIND_ROWS[r.kind], r.noise
        if r.kind == "touch":
            axes[j, 0] = r.direction
        elif r.kind == "laser":
            axes[j, :2] = T[:3, 1:3].T
        else:
            axes[j] = np.eye(3)
    return RefindSet(tuple(r.name for r in station.refinds), feature, at, p, axes, n_rows, noise)
