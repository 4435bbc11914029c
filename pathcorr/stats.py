"""Small statistics over arrays that may hold NaN for missing values (failed points, rows).

Pure functions; the unit of the result is the unit of the values.
"""

from __future__ import annotations

import numpy as np


def rms(values: np.ndarray) -> float:
    """Root mean square of the finite entries of ``values`` (any shape); NaN when none is."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v**2))) if v.size else float("nan")
