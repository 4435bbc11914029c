"""Noise model of the per-point corrections: what the joint estimation weighs them by.

A per-point correction (paper eq. 8) ``dx = J (s0 - s) + P (x - x0)`` carries

* the sensor's feature noise twice, through ``J``: in ``s0`` (the training's nominal
  measurement) and in ``s``. The feature noise is *characterised* once per cell from the
  sensor's own noise figures: profiles simulated at each feature's nominal view, features
  extracted, their sample covariance taken (the datasheet noise of a real sensor gives
  the same figures; the extractor's robustness is part of what is characterised);
* the measuring robot's repeatability twice (training and measurement visit), isotropic;
* the trigger timing: the profile is taken ``latency + jitter`` after the pose is
  latched, while the robot moves at the point's speed along its path; both enter as a
  displacement along the motion direction (a conservative treatment of the latency).
  (The simulator passes a zero-zone point exactly but at speed, so the term applies there
  too; a stop-and-go run is charged it as well: conservative.)

All in each point's training frame (m, rad).
"""

from __future__ import annotations

import numpy as np

from estimation import measurement_covariance
from pathcorr.cell.model import Cell
from pathcorr.correction.extraction import extraction_params
from pathcorr.correction.training import PointTraining
from pathcorr.features import extract_batch
from pathcorr.geometry import dof_indices, inverse
from pathcorr.sensor.laser import simulate_profiles

CHARACTERISATION_PROFILES = 400
"""Profiles simulated per feature to characterise its feature noise."""


TRIM = 16.27
"""Squared Mahalanobis distance (chi-square, 3 DOF, 99.9 %) beyond which a characterisation
sample is a gross extraction error, not noise."""


def robust_covariance(values: np.ndarray, iterations: int = 10) -> np.ndarray:
    """Covariance (k, k) of the samples ``values`` (n, k) without their gross errors.

    The extractor's rare gross errors (a fraction of a percent of profiles, up to hundreds of
    sigmas out) would dominate a plain sample covariance and make the characterisation depend
    on the seed; in a run such a measurement is an outlier the estimate rejects, so the noise
    the estimate weighs by is the core's. Trimmed at :data:`TRIM` and iterated from the
    median and MAD, then rescaled by the truncated normal's variance factor
    ``P(chi2_k < c) / P(chi2_k+2 < c)`` so that Gaussian samples give their covariance.
    """
    from scipy.stats import chi2

    x = np.asarray(values, dtype=float)
    k = x.shape[1]
    centre = np.median(x, axis=0)
    scale = 1.4826 * np.median(np.abs(x - centre), axis=0)
    cov = np.diag(np.maximum(scale, 1e-15) ** 2)
    factor = chi2.cdf(TRIM, k) / chi2.cdf(TRIM, k + 2)
    for _ in range(iterations):
        d = x - centre
        keep = np.einsum("ni,ij,nj->n", d, np.linalg.pinv(cov), d) < TRIM
        if keep.sum() <= k:
            return np.cov(x.T)
        centre = x[keep].mean(axis=0)
        cov = np.cov(x[keep].T) * factor
    return cov


def feature_noise(cell: Cell, rng: np.random.Generator, n: int = CHARACTERISATION_PROFILES) -> np.ndarray:
    """Feature-value covariance (N, 3, 3) per correction point, from its feature's nominal view.

    One characterisation per feature (its first correction point's nominal relation whose
    feature is found in at least half the profiles: a point seen from behind or out of range
    must not set its feature's noise for the others), with ``n`` profiles drawn from the
    sensor's noise figures; a floor of 1e-12 (m or rad)^2 on the diagonal keeps a noise-free
    sensor's covariance invertible. A feature no point sees gets NaN.
    """
    points = cell.measurement.points
    by_feature: dict[str, np.ndarray] = {}
    for f in cell.workobject.features:
        by_feature[f.name] = np.full((3, 3), np.nan)
        for k, point in ((k, p) for k, p in enumerate(points) if p.feature == f.name):
            T_wobj_sensor = point.T_wobj_tcp @ inverse(cell.sensor.T_sensor_tcp)
            T_sensor_feature = np.repeat((inverse(T_wobj_sensor) @ point.T_wobj_feature)[None], n, axis=0)
            profiles = simulate_profiles(T_sensor_feature, f.section, cell.sensor.spec, rng)
            batch = extract_batch(profiles, f.section.kind, **extraction_params(cell, k))
            values = batch.values[batch.ok]
            if len(values) > max(3, n // 2):
                by_feature[f.name] = robust_covariance(values) + 1e-12 * np.eye(3)
                break
    return np.stack([by_feature[p.feature] for p in points])


def cell_feature_noise(cell: Cell) -> np.ndarray:
    """The feature noise (N, 3, 3) a station characterises once per cell (seeded by the cell)."""
    return feature_noise(cell, np.random.default_rng(cell.simulation.seed))


def noise_figures(cell: Cell) -> tuple[float, float]:
    """Per-axis repeatability 1-sigma (m, training and measurement visit) and timing (s)."""
    rep = float(np.sqrt(2.0 / 3.0) * cell.measurement_robot.accuracy.repeatability)
    return rep, float(np.hypot(cell.sensor.trigger_latency, cell.sensor.trigger_jitter))


def motion_directions(cell: Cell) -> np.ndarray:
    """Unit motion direction (N, 3) at each correction point, in its training frame.

    The direction the robot leaves the point in (towards the next point; the last point: the
    one it came in), since the profile is taken after the trigger latched the pose: at the end
    of a series that is the way to the next feature, at its first point along its own seam. (A
    central difference would mix the jump between two features into both of their points.)
    """
    p = np.array([q.T_wobj_tcp[:3, 3] for q in cell.measurement.points])
    if len(p) > 1:
        d = np.diff(p, axis=0)
        d = np.vstack([d, d[-1:]])
    else:
        d = np.array([[1.0, 0.0, 0.0]])
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return np.einsum("nji,nj->ni", np.stack([q.R_wobj_train for q in cell.measurement.points]), d)


def correction_covariances(
    cell: Cell, trainings: tuple[PointTraining | None, ...], sigma_s: np.ndarray
) -> np.ndarray:
    """Noise covariance (N, 6, 6) of each point's eq. 8 correction, training frame.

    ``sigma_s`` (N, 3, 3) is the feature noise (:func:`feature_noise`). An untrained point
    (``None``) is never measured; its entry is the identity (unused).
    """
    rep, timing = noise_figures(cell)
    directions = motion_directions(cell)
    out = []
    for i, (p, t) in enumerate(zip(cell.measurement.points, trainings, strict=True)):
        if t is None:
            out.append(np.eye(6))
            continue
        out.append(measurement_covariance(
            t.J, 2.0 * sigma_s[i], rep, p.speed, timing, directions[i], dof_indices(p.dofs)
        ))
    return np.stack(out)
