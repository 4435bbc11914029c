"""Compiled batch driver: one loop over profiles, scratch allocated once per batch.

numba's ``cache=True`` keys each compiled function on its own source file only, so a
cached kernel whose callees changed in a sibling module would run stale machine code.
:func:`_drop_stale_caches` hashes the package's sources at import and drops this package's
numba cache when they changed; the kernels then compile once (a few seconds) and are cached
again.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
from numba import njit

from pathcorr.features import status as st
from pathcorr.features._fit import compact
from pathcorr.features._groove import MAX_PIECES
from pathcorr.features.fillet import extract_fillet
from pathcorr.features.params import (
    P_MAX_ANGLE_SIGMA,
    P_MAX_RMS,
    P_MAX_SIGMA,
    P_MIN_POINTS,
    P_RANGE_MARGIN,
)
from pathcorr.features.step import extract_step
from pathcorr.features.vgroove import extract_vgroove


def _drop_stale_caches() -> None:
    here = Path(__file__).parent
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sorted(here.glob("*.py"))))
    cache = here / "__pycache__"
    stamp = cache / "kernels.sha256"
    try:
        if stamp.exists() and stamp.read_text() == digest.hexdigest():
            return
        for stale in cache.glob("*.nb[ci]"):
            stale.unlink()
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:  # read-only install: numba caches elsewhere, sources do not change
        return


_drop_stale_caches()

KIND_CODES: dict[str, int] = {"step": 0, "lap": 0, "fillet": 1, "vgroove": 2}
"""Kernel of each feature kind (lap edges are found like step edges)."""


@njit(cache=True, error_model="numpy")
def run_batch(profiles, code, prm, values, status, detail, rms, inliers, quality):
    """Extract features of ``profiles`` (N, n, 2) with kernel ``code`` and parameters
    ``prm``; fills ``values`` (N, 3) (NaN unless ok), ``status``, ``detail``, ``rms``,
    ``inliers`` (N,) and ``quality`` (N, 3): predicted feature-point sigma (m), angle sigma
    (rad), support (inliers within 1 mm of the feature point); NaN where not computed."""
    n = profiles.shape[1]
    y = np.empty(n)
    z = np.empty(n)
    idx = np.empty(n, dtype=np.int64)
    w = np.empty(n)
    buf = np.empty(n)
    cum = np.empty((6, n + 1))
    breaks = np.empty(MAX_PIECES + 3, dtype=np.int64)  # a V-groove's tops and pieces
    lines = np.empty((MAX_PIECES + 2, 4))
    cuts = np.empty(MAX_PIECES + 2)
    counts = np.empty(MAX_PIECES + 2, dtype=np.int64)
    moments = np.zeros((MAX_PIECES + 2, 2))
    stats = np.zeros((4, 3))
    out = np.empty(6)
    for p in range(profiles.shape[0]):
        values[p, :] = math.nan
        quality[p, :] = math.nan
        out[3:] = math.nan
        m, y0, z0, ymin, ymax, zmin, zmax = compact(profiles[p], y, z, idx)
        if m < prm[P_MIN_POINTS] or m < 4:
            status[p] = st.TOO_FEW_POINTS
            detail[p] = m
            rms[p] = math.nan
            inliers[p] = 0
            continue
        if code == 0:
            s, d, r, k = extract_step(y, z, idx, m, y0, z0, prm, w, buf, cum, breaks,
                                  lines, cuts, counts, moments, stats, out)
        elif code == 1:
            s, d, r, k = extract_fillet(y, z, idx, m, y0, z0, prm, w, buf, cum, breaks,
                                    lines, cuts, counts, moments, stats, out)
        else:
            s, d, r, k = extract_vgroove(y, z, idx, m, y0, z0, prm, w, buf, cum, breaks,
                                     lines, cuts, counts, moments, stats, out)
        if s == st.OK and r > prm[P_MAX_RMS]:
            s = st.BAD_RESIDUAL
            d = r
        if s == st.OK:
            beyond = max(ymin - out[0], out[0] - ymax, zmin - out[1], out[1] - zmax, 0.0)
            if beyond > prm[P_RANGE_MARGIN]:
                s = st.OUT_OF_RANGE
                d = beyond
        if s == st.OK and out[3] > prm[P_MAX_SIGMA]:
            s = st.BAD_SIGMA
            d = out[3]
        if s == st.OK and out[4] > prm[P_MAX_ANGLE_SIGMA]:
            s = st.BAD_ANGLE_SIGMA
            d = out[4]
        quality[p, 0] = out[3]
        quality[p, 1] = out[4]
        quality[p, 2] = out[5]
        if s == st.OK:
            values[p, 0] = out[0]
            values[p, 1] = out[1]
            values[p, 2] = out[2]
        status[p] = s
        detail[p] = d
        rms[p] = r
        inliers[p] = k
