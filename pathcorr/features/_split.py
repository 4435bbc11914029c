"""The first stage of the corner kinds (step, lap, fillet): two robust surface lines.

Compiled with numba; called from the kind kernels.
"""

from __future__ import annotations

import math

from numba import njit

from pathcorr.features import status as st
from pathcorr.features._fit import best_split
from pathcorr.features._segment import segment_fit
from pathcorr.features.params import P_MIN_INLIER_FRACTION, P_MIN_SEG, P_N_ITER, P_SIGMA_MIN, P_TUKEY_C


@njit(cache=True, error_model="numpy")
def two_surfaces(y, z, m, prm, w, buf, cum, breaks, lines, cuts, counts, moments):
    """Split the centred points ``y, z`` [:m] into two robustly fitted lines.

    Fills ``breaks[:3]``, ``lines[:2]``, ``cuts[:2]``, ``counts[:2]``, ``moments[:2]``. Returns (status,
    detail, rms, inliers): ``st.OK`` when both surfaces hold enough inliers.
    """
    j = best_split(y, z, 0, m, 2, cum, 8)
    if j < 0:
        return st.NO_SURFACE, 0.0, math.nan, 0
    breaks[0] = 0
    breaks[1] = j
    breaks[2] = m
    total, rms = segment_fit(y, z, breaks[:3], lines[:2], cuts[:2], counts[:2], int(prm[P_N_ITER]),
                             prm[P_TUKEY_C], prm[P_SIGMA_MIN], 2, w, buf, cum, moments[:2])
    fewest = min(counts[0], counts[1])
    if fewest < prm[P_MIN_SEG]:
        return st.NO_SURFACE, float(fewest), rms, total
    if total < prm[P_MIN_INLIER_FRACTION] * m:
        return st.FEW_INLIERS, total / m, rms, total
    return st.OK, 0.0, rms, total
