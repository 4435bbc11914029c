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


def quick_invalid(c: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """(n,) bool: points with a non-finite correction ``c`` (n, 6) or covariance ``cov``
    (n, 6, 6), or a negative variance (a negative-definite covariance has one), and one
    note per such point. Cheap enough for every point of every run; the full test of a
    covariance (:func:`covariance_problems`) is made where the QP uses it."""
    n = len(c)
    bad = np.zeros(n, dtype=bool)
    finite_c = np.isfinite(c).all(axis=1) if not np.isfinite(c).all() else np.ones(n, dtype=bool)
    finite_cov = np.isfinite(cov).all(axis=(1, 2)) if not np.isfinite(cov).all() else np.ones(n, dtype=bool)
    var = np.diagonal(cov, axis1=1, axis2=2)
    negative = (var < 0).any(axis=1) & finite_cov
    bad = ~finite_c | ~finite_cov | negative
    notes = []
    for i in np.flatnonzero(bad):
        what = "correction not finite" if not finite_c[i] else "covariance not finite" if not finite_cov[i] \
            else f"covariance with a negative variance ({var[i].min():.3g})"
        notes.append(f"point {i}: {what}")
    return bad, notes


def covariance_problems(cu: np.ndarray, lam: np.ndarray, floor: float,
                        first: int = 0) -> tuple[np.ndarray, list[str]]:
    """(k,) bool: covariances ``cu`` (k, 6, 6) in limit units, with the eigenvalues ``lam``
    (k, 6) ascending of their symmetric part, that are not symmetric to :data:`SYMMETRY`
    or have an eigenvalue below ``-PSD_TOLERANCE * max(largest, floor^2)``; a note each
    (``point <first + j>`` for the j-th given)."""
    size = np.maximum(np.abs(cu).max(axis=(1, 2)), floor**2)
    asym = np.abs(cu - np.swapaxes(cu, 1, 2)).max(axis=(1, 2)) > SYMMETRY * size
    indefinite = lam[:, 0] < -PSD_TOLERANCE * np.maximum(lam[:, -1], floor**2)
    notes = [f"point {first + j}: covariance not symmetric" if asym[j] else
             f"point {first + j}: covariance not positive semi-definite (least eigenvalue {lam[j, 0]:.3g} "
             f"of {lam[j, -1]:.3g}, limit units)" for j in np.flatnonzero(asym | indefinite)]
    return asym | indefinite, notes
