"""Does the training fit the feature noise the station models? A check that needs no truth.

One run cannot tell a noisier sensor from the model (docs/estimation.md, Consistency: the
best test there is detects 5x the feature noise in 82 % of the default cell's runs): the
per-point noise is mostly the measuring robot's repeatability. The training can. Its
elemental moves along a *translation* DOF do not turn the sensor, so the surface angle a
point's feature shows is the same at every translation sample: what its line fits leave of
the angle is the extractor's angle noise alone, free of the robot's translational
repeatability and of any nonlinearity of the translations.

For each point, the angle values ``a`` (n,) of its samples and, per trained translation
DOF ``j``, the fit of the paper (intercept and slope over that DOF's moves and the shared
nominal) leave residuals ``r_j = (I - H_j) a[I_j]``; stacked, ``r = M a`` with
``cov(r) = sigma_a^2 M M^T`` (``sigma_a^2`` the characterised angle variance of the point's
feature). So ``r^T (M M^T)^+ r / sigma_a^2 ~ chi2(rank M)`` per point (independent samples),
and their sum over the points is ``chi2(dof)``: :func:`check_training` flags the training
below ``p_threshold``, reports ``scale = sqrt(nis / dof)`` (5x feature noise: ~5), and
names the points whose own residual is gross (``p < GROSS_P``: a wrong feature at one
move) and leaves them out of the sum; more than :data:`MAX_GROSS_SHARE` of them is a
mismatch of the noise model itself, and then they stay in the sum.

Assumes the measuring robot's orientation repeatability is small against the feature's
angle noise (the simulator's robots repeat in translation only; a real robot's ~1e-3 deg is
below the 4e-3 deg of the shipped sensors' features). Pure: trainings and noise in, a
frozen result out (rad, dimensionless statistics).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import special

from pathcorr.correction.training import PointTraining
from pathcorr.geometry import DOF_NAMES

ANGLE = 2
"""Index of the surface angle among a feature's values ``(y, z, angle)``."""
TRANSLATIONS = ("x", "y", "z")
GROSS_P = 1e-6
"""A point whose own angle residual is this unlikely has a wrong feature at some move."""
MAX_GROSS_SHARE = 0.2
"""More than this share of gross points is a mismatch of the noise model, not a few bad moves."""


@dataclass(frozen=True)
class TrainingConsistency:
    """Whether a training's angle residuals fit the modelled feature noise (module doc).

    ``nis`` (chi2(``dof``) when the model holds), ``scale = sqrt(nis / dof)``, ``p_value``
    over the ``points`` checked; ``gross`` names the points left out as gross;
    ``flagged`` below ``p_threshold`` or with too many gross points; ``message`` one line.
    """

    nis: float
    dof: int
    scale: float
    p_value: float
    points: int
    gross: tuple[str, ...]
    p_threshold: float
    flagged: bool
    message: str


def angle_residuals(training: PointTraining) -> tuple[np.ndarray, np.ndarray]:
    """The angle residuals ``r`` (q,) of a point's translation fits and their covariance per
    unit angle variance ``M M^T`` (q, q); empty without a translation DOF or an angle value."""
    offsets, values = np.asarray(training.samples.offsets), np.asarray(training.samples.values)
    if values.shape[1] <= ANGLE:
        return np.zeros(0), np.zeros((0, 0))
    keep = np.ones(len(offsets), dtype=bool)
    keep[list(training.dropped)] = False
    nominal = ~np.any(offsets != 0.0, axis=1)
    blocks = []
    for d in training.dofs:
        if d not in TRANSLATIONS:
            continue
        axis = DOF_NAMES.index(d)
        moved = (offsets[:, axis] != 0.0) & ~nominal
        rows = np.flatnonzero((moved | nominal) & keep)
        if rows.size < 3:
            continue
        X = np.column_stack([np.ones(rows.size), offsets[rows, axis]])
        block = np.zeros((rows.size, len(offsets)))
        block[:, rows] = np.eye(rows.size) - X @ np.linalg.pinv(X)
        blocks.append(block)
    if not blocks:
        return np.zeros(0), np.zeros((0, 0))
    M = np.vstack(blocks)
    a = np.where(keep, values[:, ANGLE], 0.0)
    return M @ a, M @ M.T


def point_statistic(training: PointTraining, angle_variance: float) -> tuple[float, int]:
    """``(nis, dof)`` of one point's angle residuals against ``angle_variance`` (rad^2)."""
    r, G = angle_residuals(training)
    if r.size == 0 or not np.isfinite(angle_variance) or angle_variance <= 0.0:
        return 0.0, 0
    w, V = np.linalg.eigh(G)
    keep = w > 1e-9 * max(float(w.max()), 1e-300)
    proj = V[:, keep].T @ r
    return float(np.sum(proj**2 / w[keep]) / angle_variance), int(keep.sum())


def check_training(names: Sequence[str], trainings: Sequence[PointTraining | None],
                   feature_noise: np.ndarray, p_threshold: float = 1e-3) -> TrainingConsistency:
    """The consistency of a station's trainings (module doc).

    Args:
        names: (N,) point names; trainings: (N,) their trainings (None: untrained, skipped).
        feature_noise: (N, 3, 3) the characterised feature noise of each point
            (:func:`pathcorr.correction.point_noise.feature_noise`).
        p_threshold: in (0, 1): flag the training below it.
    """
    stats = [(name, *point_statistic(t, float(C[ANGLE, ANGLE])))
             for name, t, C in zip(names, trainings, feature_noise, strict=True) if t is not None]
    stats = [s for s in stats if s[2] > 0]
    gross = [name for name, q, k in stats if special.chdtrc(k, q) < GROSS_P]
    checked = len(stats)
    if len(gross) <= MAX_GROSS_SHARE * checked:  # a few wrong moves: left out of the noise figure
        stats = [s for s in stats if s[0] not in gross]
    nis, dof, points = sum(q for _, q, _ in stats), sum(k for _, _, k in stats), len(stats)
    p_value = float(special.chdtrc(dof, nis)) if dof else 1.0
    scale = float(np.sqrt(nis / dof)) if dof else float("nan")
    reasons = []
    if p_value < p_threshold:
        reasons.append(f"the training's surface-angle residuals are {scale:.2f}x the modelled feature noise "
                       f"(p = {p_value:.2g}, {points} points): re-characterise the sensor or check its mount")
    if checked and len(gross) > MAX_GROSS_SHARE * checked:
        reasons.append(f"{len(gross)} of {checked} trained points have gross angle residuals "
                       f"({', '.join(gross[:5])}{' ...' if len(gross) > 5 else ''})")
    if reasons:
        message = "training mismatch: " + "; ".join(reasons)
    elif dof == 0:
        message = "training: no translation moves to check the feature noise with"
    else:
        message = (f"training consistent: angle residual scale {scale:.2f}x the modelled feature noise "
                   f"(p = {p_value:.2g})")
    return TrainingConsistency(nis, dof, scale, p_value, points, tuple(gross), float(p_threshold),
                               bool(reasons), message)
