"""EstimationProblem / EstimationSettings validation: each bad field gets a message naming it."""

import numpy as np
import pytest

from estimation import EstimationProblem, EstimationSettings, estimate
from estimation.synthetic import make_layout, sample
from pathcorr.errors import EstimationError


@pytest.fixture(scope="module")
def fields():
    problem, _ = sample(np.random.default_rng(0), make_layout(12))
    return {name: np.array(getattr(problem, name)) for name in (
        "p_wobj", "feature", "arclength", "dof_mask", "dx", "valid", "cov",
        "placement_sigma", "deviation_sigma")} | {"correlation_length": 0.3}


def with_(fields, **changes):
    return EstimationProblem(**(fields | changes))


def test_valid_input_is_stored_read_only(fields):
    problem = with_(fields)
    assert problem.n_points == 12
    with pytest.raises(ValueError):
        problem.dx[0, 0] = 1.0
    assert problem.dx.dtype == np.float64 and problem.valid.dtype == bool


@pytest.mark.parametrize(("field", "value", "match"), [
    ("p_wobj", np.zeros((12, 2)), r"p_wobj: expected shape \(N, 3\)"),
    ("feature", np.zeros(11, dtype=int), r"feature: expected shape \(12,\)"),
    ("feature", np.full(12, 0.5), "feature: expected integer"),
    ("dof_mask", np.ones((12, 5), dtype=bool), r"dof_mask: expected shape \(12, 6\)"),
    ("cov", np.zeros((12, 6)), r"cov: expected shape \(12, 6, 6\)"),
    ("placement_sigma", np.ones(5), r"placement_sigma: expected shape \(6,\)"),
    ("deviation_sigma", np.r_[1.0, 1.0, 0.0, 1.0, 1.0, 1.0], "deviation_sigma: every 1-sigma"),
    ("correlation_length", -1.0, "correlation_length: must be finite and > 0"),
    ("correlation_length", np.ones(2), "correlation_length: per-feature array needs"),
    ("R_wobj_train", np.ones((12, 3, 3)), "R_wobj_train: matrix of point 0 is not a rotation"),
    ("R_wobj_train", np.eye(3), r"R_wobj_train: expected shape \(12, 3, 3\)"),
])
def test_bad_field_is_named(fields, field, value, match):
    with pytest.raises(EstimationError, match=match):
        with_(fields, **{field: value})


def test_leak_in_untrained_dof_is_rejected(fields):
    dx = fields["dx"].copy()
    i = 3
    dx[i, np.flatnonzero(~fields["dof_mask"][i])[0]] = 1e-4
    with pytest.raises(EstimationError, match="point 3 has a non-zero value in untrained DOF"):
        with_(fields, dx=dx)


def test_invalid_rows_may_be_nan_but_valid_ones_may_not(fields):
    dx = fields["dx"].copy()
    dx[2] = np.nan
    with pytest.raises(EstimationError, match="non-finite trained entry at valid point 2"):
        with_(fields, dx=dx)
    valid = fields["valid"].copy()
    valid[2] = False
    problem = with_(fields, dx=dx, valid=valid)
    assert np.all(problem.dx[2] == 0.0)


def test_duplicate_arclength_within_a_feature(fields):
    arclength = fields["arclength"].copy()
    arclength[1] = arclength[0]
    with pytest.raises(EstimationError, match="points 0 and 1 of feature 0 share arclength"):
        with_(fields, arclength=arclength)


def test_covariance_must_be_symmetric_positive_definite(fields):
    cov = fields["cov"].copy()
    dofs = np.flatnonzero(fields["dof_mask"][5])
    cov[5, dofs[0], dofs[1]] += 1e-9
    with pytest.raises(EstimationError, match="block of point 5 is not symmetric"):
        with_(fields, cov=cov)
    cov = fields["cov"].copy()
    cov[5][np.ix_(dofs, dofs)] = [[1e-8, 2e-8], [2e-8, 1e-8]]
    with pytest.raises(EstimationError, match="point 5 is not positive definite"):
        estimate(with_(fields, cov=cov))


def test_per_feature_correlation_length_lookup(fields):
    problem = with_(fields, correlation_length=np.array([0.1, 0.2, 0.3]))
    assert problem.length_of(np.array([2, 0])).tolist() == [0.3, 0.1]
    with pytest.raises(EstimationError, match="correlation_length is given for features 0..2"):
        problem.length_of(np.array([3]))


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"robust": "tukey"}, "unknown EstimationSettings.robust 'tukey'; valid choices: cauchy, "
                          "huber, none"),
    ({"robust_k": 0.0}, "robust_k: must be finite and > 0"),
    ({"tol": float("nan")}, "tol: must be finite and > 0"),
    ({"max_iterations": 0}, "max_iterations: must be an integer >= 1"),
])
def test_bad_settings(kwargs, match):
    with pytest.raises(EstimationError, match=match):
        EstimationSettings(**kwargs)
