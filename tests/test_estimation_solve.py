"""The GTSAM solve against independent solves of the same problem, and rigid placements."""

import dataclasses

import gtsam
import numpy as np
import pytest

from estimation import EstimationProblem, EstimationSettings, bound, estimate, prepare_prior
from estimation import graph as gtsam_graph
from estimation.baseline import sparse_step
from estimation.bayes_net import information_solve
from estimation.bound import dense_information
from estimation.factors import factor_groups, measurement_factors
from estimation.keys import pose_key, variable_dim, variable_of
from estimation.linearised import linearise_measurements, linearise_pose
from estimation.marginals import correction_covariance, posterior_covariances
from estimation.model import pose_correction_jacobian, whiten_measurements
from estimation.prior import build_chain
from estimation.synthetic import make_layout, random_dofs, sample
from pathcorr.errors import EstimationError
from pathcorr.geometry import correction_pose

EXACT = EstimationSettings(robust="none", tol=1e-12)
BIG_POSE = np.r_[2e-3, -1.5e-3, 1e-3, np.radians(0.3), np.radians(-0.2), np.radians(0.25)]


def close(a, b, rel=1e-9):
    """``a`` equals ``b`` to ``rel`` of ``b``'s largest magnitude."""
    scale = np.abs(b).max()
    assert np.abs(a - b).max() <= rel * scale, np.abs(a - b).max() / scale


@pytest.fixture(scope="module", params=["wobj-axes", "training-frames", "one-to-six-dofs"])
def run(request):
    layout = make_layout(45, rotations=True, correlation_length=0.2,
                         training_frames=request.param == "training-frames")
    if request.param == "one-to-six-dofs":
        layout = random_dofs(layout, np.random.default_rng(12))
    valid = np.ones(45, dtype=bool)
    valid[[4, 20, 21, 44]] = False
    return sample(np.random.default_rng(11), layout, theta=BIG_POSE, valid=valid)


def dense_gauss_newton(problem, iterations=8):
    """The MAP by dense Gauss-Newton on the dense information form."""
    theta = np.zeros(6)
    for _ in range(iterations):
        x = np.linalg.solve(*dense_information(problem, theta))
        theta = x[:6]
    return x


def test_gtsam_equals_dense_solve_of_the_nonlinear_problem(run):
    problem, _ = run
    est = estimate(problem, EXACT)
    assert est.converged and est.iterations >= 2
    x = dense_gauss_newton(problem)
    close(est.theta, x[:6])
    close(est.deviations, x[6:].reshape(-1, 6))
    # Covariances: the dense inverse of the same problem linearised at the same point.
    info, _ = dense_information(problem, est.linearisation_point)
    cov_full = np.linalg.inv(info)
    close(est.T_cov, cov_full[:6, :6])
    close(est.cov, bound(problem, correction_pose(est.linearisation_point)))
    close(est.joint.dT, cov_full[6:, :6].reshape(-1, 6, 6))
    close(est.joint.dd, np.array([cov_full[6 + 6 * i:12 + 6 * i, 6 + 6 * i:12 + 6 * i]
                                  for i in range(problem.n_points)]))
    has_next = est.chain.next_point >= 0
    pairs = np.array([cov_full[6 + 6 * i:12 + 6 * i, 6 + 6 * j:12 + 6 * j]
                      for i, j in zip(np.flatnonzero(has_next), est.chain.next_point[has_next],
                                      strict=True)])
    close(est.joint.d_next[has_next], pairs)
    # ... and the covariance linearised at the optimum is within 1 % of it.
    close(est.cov, bound(problem, est.T), rel=1e-2)


def test_one_step_equals_scipy_sparse_normal_equations(run):
    problem, _ = run
    est = estimate(problem, EstimationSettings(robust="none", max_iterations=1))
    assert est.iterations == 1 and not est.converged  # BIG_POSE needs relinearisation
    chain = build_chain(problem)
    meas = whiten_measurements(problem)
    theta, deviations = sparse_step(problem, chain, meas, np.zeros(6),
                                    np.ones(meas.index.size))
    close(est.theta, theta)
    close(est.deviations, deviations)


def _factorised(problem):
    """The first linear graph of ``problem``, its chain and GTSAM's solution of it."""
    n = problem.n_points
    chain = build_chain(problem)
    meas = whiten_measurements(problem)
    lin = linearise_measurements(meas, linearise_pose(np.zeros(6), problem.p_wobj), np.ones(meas.index.size))
    groups = factor_groups(meas, chain)
    linear = gtsam_graph.assemble(gtsam_graph.prior_graph(problem, chain),
                                  measurement_factors(meas, lin, groups, n, np.arange(groups.size)))
    return linear, chain, gtsam_graph.solve(linear, chain, gtsam_graph.elimination_ordering(n),
                                            gtsam.VariableIndex(linear))


def values(theta, deviations, chain):
    """A GTSAM ``VectorValues`` of ``theta`` and point-order ``deviations`` (estimation.keys)."""
    n = chain.order.size
    by_position = deviations[chain.order]
    out = gtsam.VectorValues()
    for key in range(pose_key(n)):
        out.insert(key, by_position[2 * key:2 * key + 2].ravel())
    out.insert(pose_key(n), theta)
    return out


def from_values(x, chain):
    """``(theta, deviations in point order)`` of a GTSAM ``VectorValues`` (estimation.keys)."""
    n = chain.order.size
    by_position = np.concatenate([x.at(key) for key in range(pose_key(n))]).reshape(n, 6)
    return x.at(pose_key(n)), by_position[chain.position]


def position_block(joint, p, q, n):
    """The 6x6 block of chain positions (or the pose, position ``n``) ``p``, ``q`` of a GTSAM
    joint marginal."""
    def key_and_offset(position):
        return (pose_key(n), 0) if position == n else (variable_of(position), 6 * (position % 2))
    (kp, op), (kq, oq) = key_and_offset(p), key_and_offset(q)
    return joint.at(kp, kq)[op:op + 6, oq:oq + 6]


def test_block_substitution_equals_gtsam_back_substitution(run):
    """``H^-1 v`` and the solution on the Bayes net's blocks against GTSAM's own
    back-substitutions."""
    problem, _ = run
    n = problem.n_points
    _, chain, solution = _factorised(problem)
    rng = np.random.default_rng(2)
    v_theta, v_dev = rng.normal(size=6), rng.normal(size=(n, 6))
    got_theta, got_dev = information_solve(solution.blocks, chain, v_theta, v_dev)
    bayes_net = solution.bayes_net
    x_theta, x_dev = from_values(bayes_net.backSubstitute(bayes_net.backSubstituteTranspose(
        values(v_theta, v_dev, chain))), chain)
    close(got_theta, x_theta, rel=1e-12)
    close(got_dev, x_dev, rel=1e-12)
    # The solution itself: the blocks' back-substitution against GTSAM's optimize.
    x_theta, x_dev = from_values(bayes_net.optimize(), chain)
    close(solution.theta, x_theta, rel=1e-12)
    close(solution.deviations, x_dev, rel=1e-12)


def test_selected_inverse_equals_gtsam_marginals(run):
    problem, _ = run
    n = problem.n_points
    linear, chain, solution = _factorised(problem)
    C = pose_correction_jacobian(solution.theta, problem.p_wobj)
    joint, cov = posterior_covariances(solution.blocks, chain, C)
    close(cov, correction_covariance(C, joint.T, joint.dT, joint.dd), rel=1e-12)
    marginals = gtsam.Marginals(linear, solution.bayes_net.optimize())
    close(joint.T, marginals.marginalCovariance(pose_key(n)))
    for i in (0, 4, 17, 44):
        k = int(chain.position[i])
        keys = sorted({variable_of(k), variable_of(min(k + 1, n - 1)), pose_key(n)})
        joint_gtsam = marginals.jointMarginalCovariance(gtsam.KeyVector(keys))
        close(joint.dd[i], position_block(joint_gtsam, k, k, n))
        j = chain.next_point[i]
        close(joint.dT[i], position_block(joint_gtsam, k, n, n))
        if j >= 0:
            close(joint.d_next[i], position_block(joint_gtsam, k, k + 1, n))


def rigid_run(theta, seed):
    layout = make_layout(48, rotations=True, noise_sigma=(2e-6, 2e-5),
                         deviation_sigma=(1e-7, 1e-7), placement_sigma=(3e-3, 1e-2))
    return sample(np.random.default_rng(seed), layout, theta=theta,
                  deviations=np.zeros((48, 6)))


@pytest.mark.parametrize("theta", [np.r_[1e-3, -5e-4, 2e-4, 1e-4, -2e-4, 3e-4],
                                   np.r_[2e-3, 0.0, 0.0, 0.0, 0.0, np.radians(0.3)],
                                   BIG_POSE])
def test_rigid_placement_is_recovered_as_the_pose(theta):
    problem, truth = rigid_run(theta, seed=5)
    est = estimate(problem)
    sigma = np.sqrt(np.diag(est.T_cov))
    assert np.all(np.abs(est.theta - theta) < 4.0 * sigma)
    assert np.abs(est.deviations).max() < 1e-6
    np.testing.assert_allclose(est.T, correction_pose(theta), atol=1e-4)
    assert not est.outlier.any()


def test_large_rotation_needs_relinearisation():
    problem, truth = rigid_run(BIG_POSE, seed=6)
    one_step = estimate(problem, EstimationSettings(max_iterations=1))
    est = estimate(problem)
    assert est.converged and est.iterations >= 2
    error_one = np.abs(one_step.corrections - truth.corrections)[:, :3].max()
    error = np.abs(est.corrections - truth.corrections)[:, :3].max()
    assert error < 3e-6 and error_one > 8e-6  # 2 um noise; one linearisation is off by more
    assert one_step.outlier.any() and not est.outlier.any()


def test_prepared_prior_is_reused_across_runs_of_a_program():
    layout = make_layout(45, rotations=True, correlation_length=0.2)
    problem = sample(np.random.default_rng(13), layout)[0]
    prior = prepare_prior(problem)
    rng = np.random.default_rng(12)
    for _ in range(3):
        other_run, _ = sample(rng, layout, valid=rng.uniform(size=45) > 0.1)
        warm, cold = estimate(other_run, prior=prior), estimate(other_run)
        np.testing.assert_array_equal(warm.corrections, cold.corrections)
        np.testing.assert_array_equal(warm.cov, cold.cov)
    # A new training (another noise model) through the same prior, and back again.
    for run in (dataclasses.replace(other_run, cov=2.0 * np.asarray(other_run.cov)), other_run):
        warm, cold = estimate(run, prior=prior), estimate(run)
        np.testing.assert_array_equal(warm.cov, cold.cov)
        np.testing.assert_array_equal(warm.corrections, cold.corrections)
    other_program, _ = sample(rng, make_layout(45, rotations=True, correlation_length=0.3))
    with pytest.raises(EstimationError, match="correlation_length differs"):
        estimate(other_program, prior=prior)


def test_training_frame_axes_are_only_a_change_of_axes():
    """All DOFs trained: dx and cov in rotated frames equal the same data in wobj axes."""
    layout = make_layout(30, rotations=True)
    problem, _ = sample(np.random.default_rng(21), layout)
    rng = np.random.default_rng(22)
    frames = np.array([np.linalg.qr(rng.standard_normal((3, 3)))[0] for _ in range(30)])
    frames *= np.sign(np.linalg.det(frames))[:, None, None]
    R6 = np.array([np.kron(np.eye(2), R) for R in frames])
    cov_wobj = layout.cov + np.diag(np.r_[1e-8, 1e-8, 1e-8, 1e-6, 1e-6, 1e-6])  # all trained
    dx_wobj = np.array(problem.dx) + rng.normal(scale=1e-4, size=(30, 6))
    common = dict(p_wobj=problem.p_wobj, feature=problem.feature, arclength=problem.arclength,
                  dof_mask=np.ones((30, 6), dtype=bool), valid=problem.valid,
                  placement_sigma=problem.placement_sigma,
                  deviation_sigma=problem.deviation_sigma, correlation_length=0.3)
    in_wobj = EstimationProblem(dx=dx_wobj, cov=cov_wobj, **common)
    in_frames = EstimationProblem(dx=np.einsum("nji,nj->ni", R6, dx_wobj),
                                  cov=np.swapaxes(R6, 1, 2) @ cov_wobj @ R6,
                                  R_wobj_train=frames, **common)
    a, b = estimate(in_wobj, EXACT), estimate(in_frames, EXACT)
    close(b.corrections, a.corrections)
    close(b.cov, a.cov)


@pytest.mark.parametrize("failed", [[], [4, 20, 21, 44], [0, 1, 2, 3, 15, 16, 30, 31, 32]])
def test_factor_groups_are_the_measured_points_of_four_positions(failed):
    layout = make_layout(45, rotations=True, correlation_length=0.2)
    valid = np.ones(45, dtype=bool)
    valid[failed] = False
    problem, _ = sample(np.random.default_rng(3), layout, valid=valid)
    chain = build_chain(problem)
    meas = whiten_measurements(problem)
    groups = factor_groups(meas, chain)
    # The oracle: a plain walk over the blocks of four chain positions.
    measured = set(meas.index.tolist())
    expected = [[p for p in chain.order[4 * q:4 * q + 4].tolist() if p in measured]
                for q in range(12)]
    expected = [points for points in expected if points]
    got = [meas.index[groups.members[groups.start[g]:groups.start[g + 1]]].tolist()
           for g in range(groups.size)]
    assert got == expected
    for g, points in enumerate(got):
        keys = sorted({int(chain.position[p]) // 2 for p in points})
        assert groups.keys[g].tolist() == (keys if len(keys) == 2 else [keys[0], -1])
        assert all(groups.group[np.flatnonzero(meas.index == p)[0]] == g for p in points)


def test_fill_in_beyond_the_chain_is_refused(run):
    """A factor that couples positions two apart breaks the chain structure the blocks rely
    on: reading the Bayes net says so instead of dropping the entries."""
    problem, _ = run
    n = problem.n_points
    linear, chain, _ = _factorised(problem)
    # Positions 0 and 2 lie in variables 0 and 1: couple their first components.
    A0, A1 = np.zeros((1, 12)), np.zeros((1, variable_dim(1, n)))
    A0[0, 0], A1[0, 0] = 1.0, -1.0
    linear.push_back(gtsam.JacobianFactor(0, A0, 1, A1, np.zeros(1), gtsam.noiseModel.Unit.Create(1)))
    with pytest.raises(EstimationError, match="outside the chain structure"):
        gtsam_graph.solve(linear, chain, gtsam_graph.elimination_ordering(n),
                          gtsam.VariableIndex(linear))
