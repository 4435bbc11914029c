"""Gross outliers (wrong features): flagged, and they do not drag their neighbours."""

import dataclasses

import numpy as np
import pytest

from estimation import EstimationSettings, estimate
from estimation.model import whiten_measurements
from estimation.synthetic import make_layout, sample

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


def test_outlier_statistic_is_the_leave_one_out_residual():
    """The predictive norm of a point equals its residual against the estimate made without
    it, in the metric of that prediction's covariance plus the measurement noise."""
    rng = np.random.default_rng(5)
    problem, _ = sample(rng, make_layout(40, rotations=True))
    settings = EstimationSettings(robust="none")
    full = estimate(problem, settings)
    meas = whiten_measurements(problem)
    for m in rng.choice(meas.index.size, 6, replace=False):
        i = int(meas.index[m])
        without = estimate(dataclasses.replace(problem, valid=problem.valid & (np.arange(40) != i)),
                           settings)
        W = meas.W[m, :meas.rows[m]]
        e = W @ without.corrections[i] - meas.z[m, :meas.rows[m]]
        V = np.eye(meas.rows[m]) + W @ without.cov[i] @ W.T
        np.testing.assert_allclose(full.whitened_residual[i], np.sqrt(e @ np.linalg.solve(V, e)),
                                   rtol=1e-4)
