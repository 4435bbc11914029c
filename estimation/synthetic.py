"""Synthetic measurement runs drawn from the estimation model (tests and benchmarks).

The generator follows the model's definition, not the estimator's code path: the pose
correction is drawn from its prior and applied with :mod:`pathcorr.geometry` point by
point, the deviations are drawn from the dense OU kernel of each feature (Cholesky), and
``dx = P (c(T, p) + d) + noise`` with the noise drawn from each point's covariance.

Layout: up to three straight features in different directions so that all six DOFs of T
are observable: along x (trained y, z [, rx]), along y (trained x, z [, ry]) and along z
(trained x, y [, rz]), in work-object axes. With ``training_frames`` each point is
trained in its own frame instead (x along the feature, ``frame_along``) on (y, z [, rx])
of that frame, and ``dx`` / ``cov`` are given in it (``R_wobj_train``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from pathcorr.geometry import (
    correction_between,
    correction_pose,
    frame_along,
    make_pose,
    rotate_correction,
)

from .prior import ou_correlation
from .problem import EstimationProblem

_FEATURES = (  # (start (3,) m, direction (3,), surface normal (3,), trained DOFs in wobj axes)
    (np.array([-0.4, 0.2, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.3, 1.0]), (1, 2, 3)),
    (np.array([0.5, -0.4, 0.05]), np.array([0.0, 1.0, 0.0]), np.array([-0.4, 0.0, 1.0]),
     (0, 2, 4)),
    (np.array([-0.3, -0.3, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.5, 0.0]),
     (0, 1, 5)),
)
_TRAINED_OWN = (1, 2, 3)  # y, z, rx of the training frame


@dataclass(frozen=True)
class Layout:
    """Geometry, masks, noise and priors of a synthetic run (N points).

    Attributes:
        p_wobj, feature, arclength, dof_mask, cov, placement_sigma, deviation_sigma,
        correlation_length, R_wobj_train: as in :class:`EstimationProblem`.
        kernel_chol: per feature, the Cholesky factor of its OU correlation matrix.
    """

    p_wobj: np.ndarray
    feature: np.ndarray
    arclength: np.ndarray
    dof_mask: np.ndarray
    cov: np.ndarray
    placement_sigma: np.ndarray
    deviation_sigma: np.ndarray
    correlation_length: float
    R_wobj_train: np.ndarray
    kernel_chol: tuple[np.ndarray, ...]


def make_layout(n_points: int, n_features: int = 3, length: float = 0.8,
                noise_sigma: tuple[float, float] = (1e-4, 1e-3),
                deviation_sigma: tuple[float, float] = (1e-4, 1e-3),
                placement_sigma: tuple[float, float] = (2e-3, 2e-3),
                correlation_length: float = 0.3, rotations: bool = False,
                noise_correlation: float = 0.3, training_frames: bool = False) -> Layout:
    """A layout of ``n_points`` split over ``n_features`` (2 or 3) features of ``length`` m.

    Sigma pairs are (translation m, rotation rad). Each point's trained block has 1-sigma
    ``noise_sigma`` and correlation ``noise_correlation`` between its trained DOFs; with
    ``rotations`` each feature also trains one rotation DOF; ``training_frames`` as in
    the module docstring.
    """
    counts = np.full(n_features, n_points // n_features)
    counts[: n_points % n_features] += 1
    p, feature, s, mask, frames = [], [], [], [], []
    for f, (start, direction, normal, wobj_dofs) in enumerate(_FEATURES[:n_features]):
        dofs = _TRAINED_OWN if training_frames else wobj_dofs
        R = frame_along(direction, normal) if training_frames else np.eye(3)
        frames.append(np.broadcast_to(R, (counts[f], 3, 3)))
        arc = np.linspace(0.0, length, counts[f])
        p.append(start + arc[:, None] * direction)
        feature.append(np.full(counts[f], f))
        s.append(arc)
        m = np.zeros((counts[f], 6), dtype=bool)
        m[:, list(dofs if rotations else dofs[:2])] = True
        mask.append(m)
    dof_mask = np.concatenate(mask)
    sig = np.where(np.arange(6) < 3, noise_sigma[0], noise_sigma[1])
    corr = np.where(np.eye(6, dtype=bool), 1.0, noise_correlation)
    cov = np.where(dof_mask[:, :, None] & dof_mask[:, None, :],
                   np.outer(sig, sig) * corr, 0.0)
    arclength = np.concatenate(s)
    feature_all = np.concatenate(feature)
    chol = tuple(np.linalg.cholesky(ou_correlation(a, a, correlation_length)) for a in s)
    return Layout(p_wobj=np.concatenate(p), feature=feature_all, arclength=arclength,
                  dof_mask=dof_mask, cov=cov,
                  placement_sigma=np.repeat(np.asarray(placement_sigma, dtype=float), 3),
                  deviation_sigma=np.repeat(np.asarray(deviation_sigma, dtype=float), 3),
                  correlation_length=correlation_length,
                  R_wobj_train=np.concatenate(frames), kernel_chol=chol)


def random_dofs(layout: Layout, rng: np.random.Generator,
                noise_sigma: tuple[float, float] = (1e-4, 1e-3),
                noise_correlation: float = 0.3) -> Layout:
    """``layout`` with 1 to 6 trained DOFs per point, drawn at random (each count equally
    likely, at least one point of each): points of real cells train different DOFs. Noise
    blocks as in :func:`make_layout`."""
    n = layout.p_wobj.shape[0]
    counts = rng.permutation(np.resize(np.arange(1, 7), n))
    mask = np.zeros((n, 6), dtype=bool)
    for i, k in enumerate(counts):
        mask[i, rng.choice(6, k, replace=False)] = True
    sig = np.where(np.arange(6) < 3, noise_sigma[0], noise_sigma[1])
    full = np.outer(sig, sig) * np.where(np.eye(6, dtype=bool), 1.0, noise_correlation)
    cov = np.where(mask[:, :, None] & mask[:, None, :], full, 0.0)
    return dataclasses.replace(layout, dof_mask=mask, cov=cov)


@dataclass(frozen=True)
class Truth:
    """The ground truth of a synthetic run: ``theta`` (6,), ``deviations`` (N, 6) and the
    full ``corrections`` (N, 6) = c(T, p_i) + d_i."""

    theta: np.ndarray
    deviations: np.ndarray
    corrections: np.ndarray


def sample(rng: np.random.Generator, layout: Layout, theta: np.ndarray | None = None,
           deviations: np.ndarray | None = None,
           valid: np.ndarray | None = None) -> tuple[EstimationProblem, Truth]:
    """Draw one run: T from its prior (or ``theta``), d from the OU kernel (or
    ``deviations``), noise from ``layout.cov`` (in the points' own axes); rows with
    ``valid`` False are NaN."""
    n = layout.p_wobj.shape[0]
    if theta is None:
        theta = layout.placement_sigma * rng.standard_normal(6)
    if deviations is None:
        deviations = np.empty((n, 6))
        for f, chol in enumerate(layout.kernel_chol):
            idx = np.flatnonzero(layout.feature == f)
            deviations[idx] = chol @ rng.standard_normal((idx.size, 6)) * layout.deviation_sigma
    T = correction_pose(theta)
    rigid = np.array([correction_between(make_pose(t=p), T @ make_pose(t=p))
                      for p in layout.p_wobj])
    corrections = rigid + deviations
    own = np.array([rotate_correction(R.T, y) for R, y in zip(layout.R_wobj_train, corrections,
                                                              strict=True)])
    noise = np.zeros((n, 6))
    for i in range(n):
        dofs = np.flatnonzero(layout.dof_mask[i])
        noise[i, dofs] = np.linalg.cholesky(layout.cov[i][np.ix_(dofs, dofs)]) \
            @ rng.standard_normal(dofs.size)
    dx = np.where(layout.dof_mask, own + noise, 0.0)
    valid = np.ones(n, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    dx[~valid] = np.nan
    problem = EstimationProblem(
        p_wobj=layout.p_wobj, feature=layout.feature, arclength=layout.arclength,
        dof_mask=layout.dof_mask, dx=dx, valid=valid, cov=layout.cov,
        placement_sigma=layout.placement_sigma, deviation_sigma=layout.deviation_sigma,
        correlation_length=layout.correlation_length, R_wobj_train=layout.R_wobj_train)
    return problem, Truth(theta=np.asarray(theta, dtype=float), deviations=deviations,
                          corrections=corrections)
