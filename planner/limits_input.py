"""What the limits QP accepts: checks of its limits, path and per-run input.

Garbage that concerns the whole program (its limits, its path distances, arrays of the
wrong shape) raises :class:`~pathcorr.errors.PlanningError` naming the field and what
is wrong; garbage that concerns single points of a run (a non-finite correction or
covariance, a covariance that is not symmetric positive semi-definite) marks exactly
those points (:func:`invalid_points`): they are failed, and the run goes on.

Units: m, rad; covariances in m^2, rad^2 (judged in limit units, see :mod:`planner.limits`).
"""

from __future__ import annotations

import math

import numpy as np

from pathcorr.cell.model import Limits
from pathcorr.errors import PlanningError

PSD_TOLERANCE = 1e-8
"""A covariance whose least eigenvalue is below ``-PSD_TOLERANCE`` times its largest (or
the metric's floor ^ 2, limit units) is not a covariance: round-off of a rank-deficient
one stays far inside this."""
SYMMETRY = 1e-6
"""Relative asymmetry ``max |C - C^T| / max |C|`` beyond which a covariance is rejected."""


def check_limits(limits: Limits) -> None:
    """Raise :class:`PlanningError` unless the limits can be solved for: translation and
    rotation finite and > 0 (they are the solver's units), ``dof`` (6,) >= 0 and not NaN
    (inf: unbounded), ``rate`` finite and >= 0."""
    for name, value, unit in (("translation", limits.translation, "m"), ("rotation", limits.rotation, "rad")):
        if not (math.isfinite(value) and value > 0):
            raise PlanningError(f"limits.{name} must be a finite length > 0 {unit}, got {value!r}")
    dof = np.asarray(limits.dof, dtype=float)
    if dof.shape != (6,) or np.any(np.isnan(dof)) or np.any(dof < 0):
        raise PlanningError(f"limits.dof must be 6 bounds >= 0 (m x 3, rad x 3; inf: none), "
                            f"got {limits.dof!r}")
    if not (math.isfinite(limits.rate) and limits.rate >= 0):
        raise PlanningError(f"limits.rate must be finite and >= 0 m/m, got {limits.rate!r}")


def check_distance(distance: np.ndarray) -> np.ndarray:
    """``distance`` (n - 1,) m as floats; :class:`PlanningError` unless 1-D, finite and >= 0."""
    d = np.asarray(distance, dtype=float)
    if d.ndim != 1:
        raise PlanningError(f"path distance must be a 1-D array (n - 1,) m, got shape {d.shape}")
    bad = np.flatnonzero(~np.isfinite(d) | (d < 0))
    if len(bad):
        i = int(bad[0])
        raise PlanningError(f"path distance between points {i} and {i + 1} must be finite and >= 0 m, "
                            f"got {d[i]!r} ({len(bad)} such)")
    return d


def check_shapes(n: int, c: np.ndarray, cov: np.ndarray, linked: np.ndarray) -> None:
    """:class:`PlanningError` unless ``c`` (n, 6), ``cov`` (n, 6, 6), ``linked`` (n - 1,)."""
    for name, array, shape in (("corrections", c, (n, 6)), ("covariances", cov, (n, 6, 6)),
                               ("linked", linked, (n - 1,))):
        if np.shape(array) != shape:
            raise PlanningError(f"limits: {name} must have shape {shape} for this program's {n} points, "
                                f"got {np.shape(array)}")


def invalid_points(c: np.ndarray, cov: np.ndarray, scale: np.ndarray,
                   floor: float) -> tuple[np.ndarray, list[str]]:
    """(n,) bool: points whose correction ``c`` (n, 6) or covariance ``cov`` (n, 6, 6) is
    garbage, and one note per such point. A covariance is judged in limit units (``scale``
    (6,)): symmetric to :data:`SYMMETRY`, least eigenvalue >= ``-PSD_TOLERANCE`` times
    max(largest, ``floor`` ^ 2)."""
    finite = np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(cov), axis=(1, 2))
    s = 1.0 / scale
    cu = np.where(finite[:, None, None], cov, 0.0) * s[:, None] * s[None, :]
    size = np.abs(cu).max(axis=(1, 2))
    asym = np.abs(cu - np.swapaxes(cu, 1, 2)).max(axis=(1, 2)) > SYMMETRY * np.maximum(size, floor**2)
    lam = np.linalg.eigvalsh(0.5 * (cu + np.swapaxes(cu, 1, 2)))
    negative = lam[:, 0] < -PSD_TOLERANCE * np.maximum(lam[:, -1], floor**2)
    notes = []
    for i in np.flatnonzero(~finite | asym | negative):
        if not finite[i]:
            what = "correction" if not np.all(np.isfinite(c[i])) else "covariance"
            notes.append(f"point {i}: {what} not finite")
        elif asym[i]:
            notes.append(f"point {i}: covariance not symmetric")
        else:
            notes.append(f"point {i}: covariance not positive semi-definite (least eigenvalue "
                         f"{lam[i, 0]:.3g} in limit units)")
    return ~finite | asym | negative, notes
