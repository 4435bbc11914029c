"""The run-level consistency check (estimation.consistency) against independent truths:
the dense linear-Gaussian cost, the chi-square law over synthetic draws, known mismatches."""

import dataclasses

import numpy as np
import pytest
from scipy import stats

from estimation import EstimationSettings, estimate
from estimation.bound import dense_information
from estimation.consistency import check, inflated
from estimation.model import whiten_measurements
from estimation.synthetic import make_layout, sample
from pathcorr.errors import EstimationError


@pytest.fixture(scope="module")
def layout():
    return make_layout(48, noise_sigma=(1e-4, 1e-3), deviation_sigma=(1e-4, 1e-3),
                       correlation_length=0.3, rotations=True, training_frames=True)


def test_nis_is_the_dense_innovation_cost(layout):
    """q = min |z - Hx|^2 + |x|^2_P0 = z^T z - eta^T Lambda^-1 eta (dense, linearised at 0)."""
    problem, _ = sample(np.random.default_rng(3), layout)
    est = estimate(problem, EstimationSettings(robust="none"))
    info, eta = dense_information(problem, np.zeros(6))
    meas = whiten_measurements(problem)
    q = float(np.sum(meas.z**2) - eta @ np.linalg.solve(info, eta))
    result = check(est)
    assert result.dof == int(problem.measured.sum())
    assert result.nis == pytest.approx(q, rel=1e-3)
    assert result.p_value == pytest.approx(stats.chi2.sf(q, result.dof), rel=1e-2, abs=1e-6)


def test_nis_over_dof_is_one_and_p_uniform(layout):
    rng = np.random.default_rng(11)
    ratio, p, kinds = [], [], []
    for _ in range(150):
        problem, _ = sample(rng, layout)
        result = check(estimate(problem))
        ratio.append(result.nis / result.dof)
        p.append(result.p_value)
        kinds.append([k.nis / k.dof for k in result.per_kind])
    dof = result.dof
    assert abs(np.mean(ratio) - 1.0) < 4.0 * np.sqrt(2.0 / dof / len(ratio))
    assert stats.kstest(p, "uniform").pvalue > 0.01
    assert np.all(np.abs(np.mean(kinds, axis=0) - 1.0) < 0.05)  # predictive sums: E = rows
    assert np.mean(np.array(p) < 1e-2) < 0.05


def test_larger_noise_than_modelled_is_flagged(layout):
    rng = np.random.default_rng(5)
    noisy = dataclasses.replace(layout, cov=layout.cov * 4.0)  # the world: 2x the noise
    for _ in range(10):
        problem, _ = sample(rng, noisy)
        result = check(estimate(dataclasses.replace(problem, cov=layout.cov)))
        assert result.flagged
        assert result.message.startswith("model mismatch: residual scale")
        assert 1.3 < result.scale < 2.1


def test_outliers_neither_fail_a_good_run_nor_hide_a_bad_one(layout):
    rng = np.random.default_rng(8)
    problem, _ = sample(rng, layout)
    dx = problem.dx.copy()
    hit = rng.choice(problem.n_points, 3, replace=False)
    dx[hit] += np.where(problem.dof_mask[hit], 5e-3, 0.0)  # 50 sigma: wrong features
    result = check(estimate(dataclasses.replace(problem, dx=dx)))
    assert result.outliers >= 3 and not result.flagged, result.message
    assert result.dof == int(problem.measured.sum()) - int(problem.measured[hit].sum()) \
        or result.outliers > 3
    many = rng.choice(problem.n_points, 15, replace=False)
    dx[many] += np.where(problem.dof_mask[many], 5e-3, 0.0)
    result = check(estimate(dataclasses.replace(problem, dx=dx)))
    assert result.flagged and "outliers" in result.message


def test_a_misbehaving_kind_shows(layout):
    rng = np.random.default_rng(21)
    problem, _ = sample(rng, layout)
    # feature 1 only: translations ~3x noisier than modelled
    noise = np.where(problem.dof_mask, 3e-4, 0.0) * rng.standard_normal(problem.dx.shape)
    dx = np.where(problem.feature[:, None] == 1, problem.dx + noise, problem.dx)
    kinds = np.array(["step", "lap", "fillet"])[problem.feature]
    result = check(estimate(dataclasses.replace(problem, dx=dx)), kinds)
    by_kind = {k.kind: k for k in result.per_kind}
    assert by_kind["lap"].flagged and by_kind["lap"].scale > 1.5
    assert not by_kind["step"].flagged and not by_kind["fillet"].flagged
    assert result.flagged and "lap residual scale" in result.message


def test_inflated_scales_every_covariance(layout):
    problem, _ = sample(np.random.default_rng(1), layout)
    est = estimate(problem)
    big = inflated(est, 9.0)
    np.testing.assert_allclose(big.cov, 9.0 * est.cov)
    np.testing.assert_allclose(big.T_cov, 9.0 * est.T_cov)
    q = np.array([0]), np.array([0.05]), problem.p_wobj[:1] + 0.0
    _, cov = est.predict(*q)
    _, cov_big = big.predict(*q)
    assert np.all(np.diagonal(cov_big, axis1=1, axis2=2) > np.diagonal(cov, axis1=1, axis2=2))
    with pytest.raises(EstimationError, match="inflation factor"):
        inflated(est, 0.0)
    with pytest.raises(EstimationError, match="p_threshold"):
        check(est, p_threshold=1.5)
