"""The measurement factors of one run: which measured points share a factor, and the factors.

Constructing a GTSAM factor from Python costs more than its rows, so the measured points are
grouped: the points of the chain positions ``4q .. 4q + 3`` (the GTSAM variables ``2q`` and
``2q + 1``, :mod:`estimation.keys`) share one factor on ``(theta, D_2q, D_2q+1)``, or on
``(theta, D)`` when they all lie in one variable. Eliminating ``D_2q`` has ``D_2q+1`` and
``theta`` as parents anyway (the chain link, the pose), so a group adds no fill-in; between
points of different features it adds only blocks that are exactly zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numba
import numpy as np

from .keys import UNIT, pose_key, variable_dim, variable_of
from .linearised import LinearisedMeasurements
from .model import Measurements
from .prior import Chain

POSITIONS_PER_GROUP = 4
"""Chain positions whose measured points share a factor (two GTSAM variables)."""


@dataclass(frozen=True)
class FactorGroups:
    """The measured points that share a measurement factor (indices into the M measured points).

    Attributes:
        members: (M,) measured points in chain-position order; group ``g`` holds
            ``members[start[g]:start[g + 1]]``.
        start: (G + 1,) offsets of the groups in ``members``.
        keys: (G, 2) GTSAM variables of each group's factor, ``keys[g, 1]`` -1 when its
            points all lie in ``keys[g, 0]``.
        group: (M,) the group of each measured point.
        position: (M,) chain position of each measured point.
    """

    members: np.ndarray
    start: np.ndarray
    keys: np.ndarray
    group: np.ndarray
    position: np.ndarray

    @property
    def size(self) -> int:
        """Number G of groups (factors)."""
        return int(self.keys.shape[0])


def factor_groups(meas: Measurements, chain: Chain) -> FactorGroups:
    """Group the measured points by their block of :data:`POSITIONS_PER_GROUP` chain positions."""
    position = chain.position[meas.index]
    members = np.argsort(position, kind="stable")
    block = position[members] // POSITIONS_PER_GROUP
    _, first = np.unique(block, return_index=True)
    start = np.r_[first, members.size].astype(np.int64)
    first_key = variable_of(position[members[start[:-1]]])
    last_key = variable_of(position[members[start[1:] - 1]])
    keys = np.stack([first_key, np.where(last_key != first_key, last_key, -1)], axis=1)
    group = np.empty(members.size, dtype=np.int64)
    group[members] = np.repeat(np.arange(first.size), np.diff(start))
    return FactorGroups(members=members, start=start, keys=keys, group=group, position=position)


@numba.njit(cache=True)
def _stack(A_T: np.ndarray, A_d: np.ndarray, b: np.ndarray, rows: np.ndarray,
           position: np.ndarray, members: np.ndarray, start: np.ndarray, keys: np.ndarray,
           subset: np.ndarray, out_T: np.ndarray, out_1: np.ndarray, out_2: np.ndarray,
           out_b: np.ndarray, out_rows: np.ndarray) -> None:
    """Stack the rows of each group of ``subset``: ``out_1`` / ``out_2`` get each point's
    ``A_d`` at its 6 columns within the first / second variable, zeros elsewhere (only the
    ``out_rows`` rows of each slot are written)."""
    for slot in range(subset.size):
        g = subset[slot]
        top = 0
        for e in range(start[g], start[g + 1]):
            m = members[e]
            p = position[m]
            column = 6 * (p % 2)
            first = p // 2 == keys[g, 0]
            for r in range(rows[m]):
                out_1[slot, top + r] = 0.0
                out_2[slot, top + r] = 0.0
                for j in range(6):
                    out_T[slot, top + r, j] = A_T[m, r, j]
                    if first:
                        out_1[slot, top + r, column + j] = A_d[m, r, j]
                    else:
                        out_2[slot, top + r, column + j] = A_d[m, r, j]
                out_b[slot, top + r] = b[m, r]
            top += rows[m]
        out_rows[slot] = top


def measurement_factors(meas: Measurements, lin: LinearisedMeasurements, groups: FactorGroups,
                        n_points: int, subset: np.ndarray) -> list[gtsam.JacobianFactor]:
    """The factors of the groups ``subset`` (indices into ``groups``), in ``subset`` order:
    their points' whitened rows stacked in chain-position order, unit noise."""
    most = POSITIONS_PER_GROUP * 6
    shape = (subset.size, most)
    A_T, b = np.empty(shape + (6,)), np.empty(shape)
    A_1, A_2 = np.empty(shape + (12,)), np.empty(shape + (12,))
    rows = np.empty(subset.size, dtype=np.int64)
    _stack(lin.A_T, lin.A_d, lin.b, meas.rows, groups.position, groups.members, groups.start,
           groups.keys, subset, A_T, A_1, A_2, b, rows)
    key_T = pose_key(n_points)
    keys = groups.keys[subset]
    dims = variable_dim(keys, n_points)
    factors = []
    for slot, ((k1, k2), (d1, d2), r) in enumerate(zip(keys.tolist(), dims.tolist(),
                                                        rows.tolist(), strict=True)):
        if k2 < 0:
            factors.append(gtsam.JacobianFactor(key_T, A_T[slot, :r], k1, A_1[slot, :r, :d1],
                                                b[slot, :r], UNIT[r]))
        else:
            factors.append(gtsam.JacobianFactor(key_T, A_T[slot, :r], k1, A_1[slot, :r, :d1],
                                                k2, A_2[slot, :r, :d2], b[slot, :r], UNIT[r]))
    return factors
