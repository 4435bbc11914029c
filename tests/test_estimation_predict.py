"""Prediction at unmeasured points against estimating them as part of the problem."""

import dataclasses

import numpy as np
import pytest

from estimation import EstimationProblem, EstimationSettings, estimate
from estimation.model import pose_correction, pose_correction_jacobian
from estimation.synthetic import make_layout, sample
from pathcorr.errors import EstimationError

EXACT = EstimationSettings(robust="none", tol=1e-12)


@pytest.fixture(scope="module")
def run():
    layout = make_layout(36, rotations=True, correlation_length=0.25)
    valid = np.ones(36, dtype=bool)
    valid[[5, 6]] = False
    problem, _ = sample(np.random.default_rng(3), layout, valid=valid)
    return problem, estimate(problem, EXACT)


def test_prediction_at_a_point_is_its_estimate(run):
    problem, est = run
    mean, cov = est.predict(problem.feature, problem.arclength, problem.p_wobj)
    np.testing.assert_allclose(mean, est.corrections, rtol=0, atol=1e-15)
    np.testing.assert_allclose(cov, est.cov, rtol=1e-12, atol=1e-22)


def with_query_points(problem, feature, arclength, p_wobj):
    """The same problem with unmeasured (valid False) points at the queries."""
    q = feature.size
    fields = {f.name: getattr(problem, f.name) for f in dataclasses.fields(problem)}
    extra = {"p_wobj": p_wobj, "feature": feature, "arclength": arclength,
             "dof_mask": np.zeros((q, 6), dtype=bool), "dx": np.full((q, 6), np.nan),
             "valid": np.zeros(q, dtype=bool), "cov": np.zeros((q, 6, 6)),
             "R_wobj_train": np.broadcast_to(np.eye(3), (q, 3, 3)), "seam_crossing": np.zeros(q, dtype=bool)}
    return EstimationProblem(**fields | {k: np.concatenate([fields[k], v])
                                         for k, v in extra.items()})


def test_prediction_equals_estimating_the_point_unmeasured(run):
    problem, est = run
    s0 = problem.arclength[problem.feature == 1]
    # between points, next to the failed ones, beyond both ends, and on feature 0
    feature = np.array([1, 1, 1, 1, 0])
    arclength = np.array([0.5 * (s0[2] + s0[3]), s0[0] - 0.07, s0[-1] + 0.2, s0[7] + 0.01,
                          0.5 * (problem.arclength[5] + problem.arclength[6])])
    p_wobj = np.random.default_rng(4).uniform(-0.5, 0.5, (5, 3))
    mean, cov = est.predict(feature, arclength, p_wobj)
    joint = estimate(with_query_points(problem, feature, arclength, p_wobj), EXACT)
    scale = np.abs(joint.corrections[-5:]).max()
    assert np.abs(mean - joint.corrections[-5:]).max() < 1e-9 * scale
    assert np.abs(cov - joint.cov[-5:]).max() < 1e-9 * np.abs(joint.cov[-5:]).max()


def test_far_from_all_points_the_prediction_tends_to_the_prior(run):
    problem, est = run
    p_wobj = np.array([[0.3, -0.2, 0.1], [0.3, -0.2, 0.1]])
    mean, cov = est.predict(np.array([2, 7]), np.array([500.0, 0.4]), p_wobj)
    C = pose_correction_jacobian(est.linearisation_point, p_wobj)
    prior = C @ est.T_cov @ np.swapaxes(C, 1, 2) + np.diag(problem.deviation_sigma**2)
    np.testing.assert_allclose(cov, prior, rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(mean, pose_correction(est.theta, p_wobj), atol=1e-15)
    # approaching the last point of feature 2 from beyond, the variance shrinks monotonically
    s_last = problem.arclength[problem.feature == 2].max()
    q = np.full(6, 2)
    _, cov_path = est.predict(q, s_last + np.array([2.0, 1.0, 0.5, 0.2, 0.05, 0.0]),
                              np.repeat(p_wobj[:1], 6, axis=0))
    variance = np.trace(cov_path, axis1=1, axis2=2)
    assert np.all(np.diff(variance) < 0.0)


def test_query_shapes_are_checked(run):
    _, est = run
    with pytest.raises(EstimationError, match=r"expected feature \(Q,\), arclength \(Q,\)"):
        est.predict(np.array([0, 1]), np.array([0.1]), np.zeros((2, 3)))
    with pytest.raises(EstimationError, match="feature must be integer"):
        est.predict(np.array([0.5]), np.array([0.1]), np.zeros((1, 3)))
