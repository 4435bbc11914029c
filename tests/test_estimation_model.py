"""Model pieces against independent truths: geometry, finite differences, the dense OU kernel."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from estimation import EstimationProblem
from estimation.linearised import (
    evaluate,
    gradient_mismatch,
    linearise_measurements,
    linearise_pose,
)
from estimation.model import (
    pose_correction,
    pose_correction_jacobian,
    theta_from_pose,
    whiten_measurements,
)
from estimation.prior import bridge, build_chain, chain_rows, ou_correlation
from estimation.robust import robust_weights
from estimation.synthetic import make_layout, random_dofs, sample
from pathcorr.geometry import apply_correction, correction_pose, make_pose

small = st.floats(-0.3, 0.3, allow_nan=False)


@settings(max_examples=30, deadline=None)
@given(st.lists(small, min_size=6, max_size=6))
def test_pose_correction_is_what_the_pose_does_to_a_point(theta):
    theta = np.asarray(theta)
    theta[:3] *= 0.01
    T = correction_pose(theta)
    p = np.random.default_rng(0).uniform(-1.0, 1.0, (5, 3))
    c = pose_correction(theta, p)
    for i in range(5):
        T_wobj_point = make_pose(t=p[i])
        np.testing.assert_allclose(apply_correction(T_wobj_point, c[i]), T @ T_wobj_point,
                                   atol=1e-14)
    np.testing.assert_allclose(theta_from_pose(T), theta, atol=1e-14)


@settings(max_examples=30, deadline=None)
@given(st.lists(small, min_size=6, max_size=6))
def test_jacobian_matches_central_differences(theta):
    theta = np.asarray(theta)
    p = np.random.default_rng(1).uniform(-1.0, 1.0, (4, 3))
    J = pose_correction_jacobian(theta, p)
    h = 1e-6
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        fd = (pose_correction(theta + e, p) - pose_correction(theta - e, p)) / (2 * h)
        np.testing.assert_allclose(J[:, :, j], fd, atol=1e-8)


def chain_precision(problem):
    """Dense prior precision of all deviations (point order) assembled from the chain rows."""
    n = problem.n_points
    chain = build_chain(problem)
    rows = chain_rows(problem, chain)
    point = chain.order  # key -> point index
    info = np.zeros((6 * n, 6 * n))

    def add(keys, blocks):
        cols = np.concatenate([6 * point[k] + np.arange(6) for k in keys])
        A = np.hstack(blocks)
        info[np.ix_(cols, cols)] += A.T @ A

    for k in rows.first:
        add([k], [rows.A_first])
    for i, j, Ai, Aj in zip(rows.src, rows.dst, rows.A_src, rows.A_dst, strict=True):
        add([i, j], [Ai, Aj])
    return info


def irregular_problem():
    """Two features, irregular spacing, points in shuffled order."""
    layout = make_layout(30, n_features=2, correlation_length=0.25)
    rng = np.random.default_rng(3)
    perm = rng.permutation(30)
    arclength = layout.arclength + rng.uniform(0.0, 0.02, 30)
    return EstimationProblem(
        p_wobj=layout.p_wobj[perm], feature=layout.feature[perm], arclength=arclength[perm],
        dof_mask=layout.dof_mask[perm], dx=np.zeros((30, 6)), valid=np.ones(30, dtype=bool),
        cov=layout.cov[perm], placement_sigma=layout.placement_sigma,
        deviation_sigma=np.r_[1e-4, 2e-4, 3e-4, 1e-3, 2e-3, 3e-3], correlation_length=0.25)


def test_chain_prior_is_exactly_the_ou_kernel():
    problem = irregular_problem()
    info = chain_precision(problem)
    cov = np.zeros_like(info)
    for f in (0, 1):
        idx = np.flatnonzero(problem.feature == f)
        kernel = ou_correlation(problem.arclength[idx], problem.arclength[idx], 0.25)
        for c in range(6):
            cols = 6 * idx + c
            cov[np.ix_(cols, cols)] = kernel * problem.deviation_sigma[c] ** 2
    np.testing.assert_allclose(info @ cov, np.eye(info.shape[0]), atol=1e-9)


def test_bridge_is_the_dense_gaussian_conditional():
    problem = irregular_problem()
    chain = build_chain(problem)
    idx = np.flatnonzero(problem.feature == 1)
    s = problem.arclength[idx]
    queries = np.r_[s.min() - 0.1, 0.5 * (s[2] + s[3]), s[4], s.max() + 0.05, s[7] + 1e-4]
    br = bridge(problem, chain, np.ones(queries.size, dtype=int), queries)
    kernel = ou_correlation(s, s, 0.25)
    for q, s_q in enumerate(queries):
        k_qs = ou_correlation(np.array([s_q]), s, 0.25)[0]
        gain = np.linalg.solve(kernel, k_qs)  # conditional mean weights on all points
        expected = np.zeros(problem.n_points)
        expected[idx] = gain
        got = np.zeros(problem.n_points)
        if br.left[q] >= 0:
            got[br.left[q]] += br.k_left[q]
        if br.right[q] >= 0:
            got[br.right[q]] += br.k_right[q]
        np.testing.assert_allclose(got, expected, atol=1e-10)
        np.testing.assert_allclose(br.q[q], 1.0 - k_qs @ gain, atol=1e-10)
    empty = bridge(problem, chain, np.array([5]), np.array([0.3]))
    assert empty.left[0] == -1 and empty.right[0] == -1 and empty.q[0] == 1.0


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_weight_is_the_loss_derivative_over_r(loss):
    k = 2.0
    rho = {"huber": lambda r: np.where(r <= k, 0.5 * r**2, k * r - 0.5 * k**2),
           "cauchy": lambda r: 0.5 * k**2 * np.log1p((r / k) ** 2)}[loss]
    r = np.linspace(0.1, 10.0, 50)
    h = 1e-6
    derivative = (rho(r + h) - rho(r - h)) / (2 * h)
    np.testing.assert_allclose(robust_weights(r, loss, k), derivative / r, rtol=1e-6)
    assert np.all(robust_weights(r, "none", k) == 1.0)


def test_linearised_rows_and_evaluation_follow_their_formulas():
    """The compiled linearisation and evaluation against the formulas in plain numpy."""
    rng = np.random.default_rng(4)
    layout = random_dofs(make_layout(30, rotations=True, training_frames=True), rng)
    problem, _ = sample(rng, layout)
    meas = whiten_measurements(problem)
    i, W, z = meas.index, meas.W, meas.z
    theta0 = np.r_[1e-3, -2e-3, 5e-4, 0.01, -0.02, 0.015]
    pose = linearise_pose(theta0, problem.p_wobj)
    weights = rng.uniform(0.1, 1.0, i.size)
    lin = linearise_measurements(meas, pose, weights)
    s = np.sqrt(weights)[:, None, None]
    C, c = pose_correction_jacobian(theta0, problem.p_wobj)[i], pose_correction(theta0, problem.p_wobj)[i]
    np.testing.assert_allclose(lin.A_T, s * W @ C, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lin.A_d, s * W, rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(lin.b, s[:, :, 0] * (z - np.einsum("mij,mj->mi", W, c - C @ theta0)),
                               rtol=1e-12, atol=1e-9)
    theta = theta0 + np.r_[2e-4, 1e-4, -3e-4, 4e-3, -2e-3, 1e-3]
    deviations = rng.normal(size=(30, 6)) * 1e-4
    at = evaluate(meas, pose, theta, deviations, problem.p_wobj)
    c1 = pose_correction(theta, problem.p_wobj)
    np.testing.assert_allclose(at.c, c1, rtol=0.0, atol=1e-15)
    np.testing.assert_allclose(at.corrections, c1 + deviations, rtol=0.0, atol=1e-15)
    np.testing.assert_allclose(at.residual, np.einsum("mij,mj->mi", W, (c1 + deviations)[i]) - z,
                               rtol=1e-12, atol=1e-9)
    error = np.einsum("mij,mj->mi", W, c1[i] - c - C @ (theta - theta0))
    assert at.mismatch > 0.0
    np.testing.assert_allclose(at.mismatch, np.abs(error).max(), rtol=1e-9)


def test_gradient_mismatch_is_the_difference_of_the_two_objectives_gradients():
    """The compiled gradient mismatch against central differences of
    ``1/2 sum w |W (c(theta) + d) - z|^2`` minus the same of the linearised rows."""
    rng = np.random.default_rng(6)
    layout = random_dofs(make_layout(24, rotations=True, training_frames=True), rng)
    problem, _ = sample(rng, layout)
    meas = whiten_measurements(problem)
    theta0 = np.r_[1e-3, -2e-3, 5e-4, 0.01, -0.02, 0.015]
    pose = linearise_pose(theta0, problem.p_wobj)
    weights = rng.uniform(0.1, 1.0, meas.index.size)
    lin = linearise_measurements(meas, pose, weights)
    theta = theta0 + np.r_[2e-4, 1e-4, -3e-4, 4e-2, -2e-2, 1e-2]
    deviations = rng.normal(size=(24, 6)) * 1e-4
    i = meas.index

    def objective(x):
        th, d = x[:6], x[6:].reshape(-1, 6)
        true = evaluate(meas, pose, th, d, problem.p_wobj)
        r_true = true.residual * np.sqrt(weights)[:, None]
        r_lin = lin.A_T @ th + np.einsum("mij,mj->mi", lin.A_d, d[i]) - lin.b
        return 0.5 * (np.sum(r_true**2) - np.sum(r_lin**2))

    x = np.r_[theta, deviations.ravel()]
    h = np.r_[np.full(6, 1e-7), np.full(x.size - 6, 1e-5)]  # quadratic in d: exact for any h
    fd = np.array([(objective(x + h[j] * e) - objective(x - h[j] * e)) / (2 * h[j])
                   for j, e in enumerate(np.eye(x.size))])
    at = evaluate(meas, pose, theta, deviations, problem.p_wobj)
    g_theta, g_d = gradient_mismatch(meas, lin, problem.p_wobj, theta, deviations, at.residual,
                                     weights)
    np.testing.assert_allclose(g_theta, fd[:6], rtol=1e-5, atol=1e-6 * np.abs(fd[:6]).max())
    np.testing.assert_allclose(g_d, fd[6:].reshape(-1, 6)[i], rtol=1e-5,
                               atol=1e-6 * np.abs(fd[6:]).max())
