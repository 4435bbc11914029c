"""Monte-Carlo: the estimate's error against the Bayesian Cramer-Rao bound and the raw dx.

Setting (where joint estimation should pay off): 48 points on three 0.8 m features
(spacing ~5 cm), two trained translation DOFs per point, measurement noise 0.1 mm
(correlated 0.3 between the DOFs), local deviations 0.1 mm with a 0.3 m correlation
length, placement 2 mm / 2 mrad. Neighbouring points then carry information about each
other and the pose, so the corrections beat the per-point dx clearly.
"""

import numpy as np
import pytest

from estimation import EstimationSettings, bound, estimate, predicted_sigma
from estimation.synthetic import make_layout, sample

DRAWS = 200


@pytest.fixture(scope="module")
def layout():
    return make_layout(48, noise_sigma=(1e-4, 1e-3), deviation_sigma=(1e-4, 1e-3),
                       correlation_length=0.3)


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def test_error_meets_the_bound_and_beats_raw_dx(layout):
    rng = np.random.default_rng(2024)
    trained = layout.dof_mask
    errors = {"none": [], "huber": []}
    raw, predicted_var, trans_err = [], [], []
    for _ in range(DRAWS):
        problem, truth = sample(rng, layout)
        raw.append((problem.dx - truth.corrections)[trained])
        for loss in errors:
            est = estimate(problem, EstimationSettings(robust=loss))
            errors[loss].append((est.corrections - truth.corrections)[trained])
        predicted_var.append(np.diagonal(est.cov, axis1=1, axis2=2)[trained])
        trans_err.append((est.corrections - truth.corrections)[:, :3])
        sigma_translation = predicted_sigma(est.cov, 0.0)
    bound_rms = np.sqrt(np.mean(np.diagonal(bound(problem), axis1=1, axis2=2)[trained]))
    for loss, e in errors.items():
        assert rms(e) <= 1.1 * bound_rms, loss
    assert rms(errors["none"]) <= 0.75 * rms(raw)
    # Predicted 1-sigma against the observed error: trained DOFs, and all translations.
    assert abs(np.sqrt(np.mean(predicted_var)) / rms(errors["huber"]) - 1.0) < 0.15
    assert abs(rms(sigma_translation) / rms(trans_err) - 1.0) < 0.15


def test_failed_points_still_get_a_correction(layout):
    rng = np.random.default_rng(7)
    failed = np.zeros(48, dtype=bool)
    failed[rng.choice(48, 5, replace=False)] = True
    problem, _ = sample(rng, layout, valid=~failed)
    est = estimate(problem)
    next_point = est.chain.next_point
    neighbours = np.zeros(48, dtype=bool)
    for i in np.flatnonzero(failed):
        if next_point[i] >= 0:
            neighbours[next_point[i]] = True
        neighbours[next_point == i] = True
    neighbours &= ~failed

    err_failed, err_neighbours = [], []
    for _ in range(100):
        problem, truth = sample(rng, layout, valid=~failed)
        est = estimate(problem)
        assert np.all(np.isfinite(est.corrections)) and np.all(np.isfinite(est.cov))
        assert np.all(np.isnan(est.whitened_residual[failed])) and not est.outlier[failed].any()
        error = est.corrections - truth.corrections
        err_failed.append(error[failed][layout.dof_mask[failed]])
        err_neighbours.append(error[neighbours][layout.dof_mask[neighbours]])
    assert rms(err_failed) <= 2.0 * rms(err_neighbours)
    # They are less certain than their measured neighbours, and say so.
    sigma = predicted_sigma(est.cov, 0.0)
    assert sigma[failed].mean() > sigma[neighbours].mean()


def test_estimate_in_training_frames_is_calibrated():
    """Points trained in their own tilted frames: the error is as large as its covariance says
    (mean normalised squared error of the 6-DOF corrections ~ 6)."""
    layout = make_layout(45, rotations=True, training_frames=True, correlation_length=0.3)
    rng = np.random.default_rng(31)
    nees = []
    for _ in range(40):
        problem, truth = sample(rng, layout)
        est = estimate(problem)
        error = est.corrections - truth.corrections
        nees.append(np.einsum("ni,ni->n", error, np.linalg.solve(est.cov, error[:, :, None])[..., 0]))
    assert abs(np.mean(nees) / 6.0 - 1.0) < 0.1
