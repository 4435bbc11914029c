"""Gross outliers (wrong features): flagged, and they do not drag their neighbours."""

import dataclasses

import numpy as np
import pytest

from estimation import EstimationSettings, estimate
from estimation.estimate import OUTLIER_WEIGHT
from estimation.model import whiten_measurements
from estimation.predictive import predictive_norm
from estimation.synthetic import make_layout, random_dofs, sample

DRAWS = 30


@pytest.fixture(scope="module")
def runs():
    """Clean runs and the same runs with 5 % of the points 2-5 mm off (in trained DOFs)."""
    layout = make_layout(60, noise_sigma=(1e-4, 1e-3), deviation_sigma=(2e-4, 1e-3),
                         correlation_length=0.3)
    rng = np.random.default_rng(99)
    out = []
    for _ in range(DRAWS):
        clean, truth = sample(rng, layout)
        bad = rng.choice(60, 3, replace=False)
        dx = np.array(clean.dx)
        for i in bad:
            direction = rng.standard_normal(6) * layout.dof_mask[i]
            dx[i] += rng.uniform(2e-3, 5e-3) * direction / np.linalg.norm(direction)
        corrupted = dataclasses.replace(clean, dx=dx)
        out.append((clean, corrupted, truth, bad))
    return out


def others_rms(runs, settings):
    """RMS error of the uncorrupted points, clean data and corrupted data."""
    clean_err, corrupted_err, flags = [], [], []
    for clean, corrupted, truth, bad in runs:
        others = np.setdiff1d(np.arange(clean.n_points), bad)
        mask = clean.dof_mask[others]
        for problem, errors in ((clean, clean_err), (corrupted, corrupted_err)):
            est = estimate(problem, settings)
            errors.append((est.corrections - truth.corrections)[others][mask])
        flags.append((est.outlier[bad].all(), est.outlier[others].sum()))
    return (np.sqrt(np.mean(np.square(clean_err))), np.sqrt(np.mean(np.square(corrupted_err))),
            flags)


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_outliers_are_flagged_and_do_not_spoil_the_rest(runs, loss):
    clean, corrupted, flags = others_rms(runs, EstimationSettings(robust=loss))
    assert corrupted < 1.2 * clean
    assert all(all_bad_flagged for all_bad_flagged, _ in flags)
    assert sum(false_flags for _, false_flags in flags) <= 0.01 * DRAWS * 57


def test_without_robust_loss_outliers_do_spoil_the_rest(runs):
    clean, corrupted, _ = others_rms(runs, EstimationSettings(robust="none"))
    assert corrupted > 1.5 * clean


@pytest.mark.parametrize("dofs", ["three", "one-to-six"])
def test_outlier_statistic_is_the_leave_one_out_residual(dofs):
    """The predictive norm of a point equals its residual against the estimate made without
    it, in the metric of that prediction's covariance plus the measurement noise."""
    rng = np.random.default_rng(5)
    layout = make_layout(40, rotations=True)
    problem, _ = sample(rng, layout if dofs == "three" else random_dofs(layout, rng))
    settings = EstimationSettings(robust="none")
    full = estimate(problem, settings)
    meas = whiten_measurements(problem)
    assert dofs == "three" or set(meas.rows.tolist()) == set(range(1, 7))
    for m in rng.choice(meas.index.size, 12, replace=False):
        i = int(meas.index[m])
        without = estimate(dataclasses.replace(problem, valid=problem.valid & (np.arange(40) != i)),
                           settings)
        W = meas.W[m, :meas.rows[m]]
        e = W @ without.corrections[i] - meas.z[m, :meas.rows[m]]
        V = np.eye(meas.rows[m]) + W @ without.cov[i] @ W.T
        np.testing.assert_allclose(full.whitened_residual[i], np.sqrt(e @ np.linalg.solve(V, e)),
                                   rtol=1e-4)


def test_predictive_norm_with_weights_equals_its_definition():
    """The compiled norm (one Cholesky of ``K``) against the definition of the module
    docstring (``e = A^-1 r``, ``V = I + (A^-1 - I) / w``, ``sqrt(e^T V^-1 e)``), weights in
    (0, 1] down to the outlier weight."""
    rng = np.random.default_rng(8)
    layout = random_dofs(make_layout(40, rotations=True), rng)
    problem, _ = sample(rng, layout)
    est = estimate(problem, EstimationSettings(robust="none"))
    meas = whiten_measurements(problem)
    weights = rng.choice([1.0, 0.7, 0.2, 1e-3, OUTLIER_WEIGHT], meas.index.size)
    residual = rng.normal(size=(meas.index.size, 6)) * (np.arange(6) < meas.rows[:, None])
    got = predictive_norm(meas, residual, weights, est.cov)
    for m in range(meas.index.size):
        k, w = meas.rows[m], weights[m]
        W = meas.W[m, :k]
        A = np.eye(k) - w * W @ est.cov[meas.index[m]] @ W.T
        e = np.linalg.solve(A, residual[m, :k])
        V = np.eye(k) + (np.linalg.inv(A) - np.eye(k)) / w
        np.testing.assert_allclose(got[m], np.sqrt(e @ np.linalg.solve(V, e)), rtol=1e-6)



@pytest.fixture(scope="module")
def turned_runs():
    """Runs of a random cell whose work object turns up to 0.6 deg (its placement tolerance),
    as the station estimated them (Huber), no outliers injected."""
    from pathcorr.simulation.controller import measure, train_station
    from pathcorr.simulation.random_cell import random_cell
    from pathcorr.simulation.sensor_source import SimulatedSensor
    from pathcorr.simulation.truth import draw_truth

    cell = random_cell(np.random.default_rng([20261217, 10]))
    sensor = SimulatedSensor(cell, 20261227)
    station = train_station(cell, sensor)
    out = []
    for r in range(5):
        sensor.truth = draw_truth(cell, sensor.rng, robots=sensor.truth.robots) if r else sensor.truth
        out.append(measure(station, sensor, f"wo-{r}").estimate)
    return out


def _weights_and_sigma_ratio(est):
    gauss = estimate(est.problem, EstimationSettings(robust="none"))
    mask = est.problem.dof_mask & est.problem.valid[:, None]
    sd = np.sqrt(np.diagonal(est.cov, axis1=1, axis2=2)[mask])
    sd0 = np.sqrt(np.diagonal(gauss.cov, axis1=1, axis2=2)[mask])
    return np.nanmean(est.weights < 0.9), float(np.median(sd / sd0))


def test_a_turned_work_object_does_not_lock_in_robust_weights(turned_runs):
    """The robust weights come from residuals of a linearisation near the iterate: without
    outliers the Huber estimate's sigmas are the Gaussian one's (before, weights taken at
    the first linearisation, theta = 0, down-weighted up to all 26 points and made the
    sigmas up to 2x too large)."""
    rotations = [np.degrees(np.linalg.norm(e.theta[3:])) for e in turned_runs]
    assert max(rotations) > 0.4  # the case: a turn far from the first linearisation
    for est in turned_runs:
        low, ratio = _weights_and_sigma_ratio(est)
        assert low <= 0.25 and ratio == pytest.approx(1.0, abs=0.05), (low, ratio)
