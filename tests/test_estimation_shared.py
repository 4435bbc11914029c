"""The shared-factorisation estimate (estimation/shared.py, estimation/lowrank.py) against the
per-run estimate and against dense linear algebra."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimation import EstimationSettings, estimate, graph, lowrank, prepare_prior
from estimation.factors import factor_groups, measurement_factors
from estimation.linearised import linearise_measurements
from estimation.model import whiten_measurements
from estimation.shared import SHARED, SharedCache, estimate_shared, share
from estimation.synthetic import make_layout, random_dofs, sample

N = 60


def _runs(seed: int, count: int, seam: bool = False):
    """Random runs of one layout, in fours: a pose correction 0.05x its prior with three
    gross outliers (rejected on the shared factorisation: the iterate is its own
    linearisation), 1x without outliers, 1x with outliers (a rejection waits for a
    relinearised iterate), 15x (relinearised); failed points in all."""
    rng = np.random.default_rng(seed)
    layout = random_dofs(make_layout(N, rotations=True, training_frames=True,
                                     noise_sigma=(5e-5, 5e-4), deviation_sigma=(4e-4, 1e-3),
                                     placement_sigma=(2e-3, 4e-3)), rng,
                         noise_sigma=(5e-5, 5e-4))
    runs = []
    for k in range(count):
        valid = rng.random(N) > 0.08
        theta = layout.placement_sigma * rng.standard_normal(6) * (0.05, 1.0, 1.0, 15.0)[k % 4]
        problem, _ = sample(rng, layout, theta=theta, valid=valid)
        dx = problem.dx.copy()
        bad = rng.choice(np.flatnonzero(valid), 3, replace=False)
        if k % 4 != 1:
            dx[bad] += np.where(problem.dof_mask[bad], rng.choice([-1, 1], (3, 6)) * 3e-3, 0.0)
        # seam: every point without a measured x takes its seam crossing (estimation.seam)
        seam_crossing = ~problem.dof_mask[:, 0] if seam else None
        runs.append(dataclasses.replace(problem, dx=dx, seam_crossing=seam_crossing))
    return layout, runs


@pytest.mark.parametrize(("robust", "seam"), [("huber", False), ("cauchy", False), ("none", False),
                                             ("huber", True), ("none", True)])
def test_shared_equals_per_run(robust: str, seam: bool) -> None:
    _, runs = _runs(7, 16, seam)
    assert not seam or all(p.seam_crossing.sum() > 10 for p in runs)
    settings = EstimationSettings(robust=robust)
    prior = prepare_prior(runs[0])
    shared = share(runs[0], prior)
    paths = []
    for problem in runs:
        own = estimate(problem, settings, prior=prior)
        got, path = estimate_shared(problem, settings, shared)
        paths.append(path)
        scale = np.abs(own.cov).max()
        assert np.abs(got.corrections - own.corrections).max() < 1e-9
        assert np.abs(got.theta - own.theta).max() < 1e-9
        assert np.abs(got.deviations - own.deviations).max() < 1e-9
        assert np.abs(got.cov - own.cov).max() < 1e-9 * scale
        for name in ("T", "dd", "dT", "d_next"):
            assert np.abs(getattr(got.joint, name) - getattr(own.joint, name)).max() < 1e-9 * scale
        np.testing.assert_array_equal(got.outlier, own.outlier)
        np.testing.assert_allclose(got.whitened_residual, own.whitened_residual, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(got.weights, own.weights, rtol=1e-9, atol=1e-12)
        assert (got.iterations, got.converged) == (own.iterations, own.converged)
        q = np.array([[0.1, 0.2, 0.3]])
        np.testing.assert_allclose(got.predict([0], [0.37], q)[0], own.predict([0], [0.37], q)[0],
                                   rtol=0, atol=1e-9)
    assert paths.count(SHARED) >= 8, paths
    assert "own: relinearised" in paths, paths
    if robust != "none":  # the runs with outliers were reweighted on the shared factorisation
        assert any(np.nanmin(estimate_shared(p, settings, shared)[0].weights) < 1e-3
                   for p, w in zip(runs, paths, strict=True) if w == SHARED)


def test_lowrank_solve_and_covariance_equal_dense() -> None:
    """The Woodbury update against the dense information matrix with the new weights."""
    _, runs = _runs(11, 1)
    problem = runs[0]
    prior = prepare_prior(problem)
    shared = share(problem, prior)
    n, m = problem.n_points, shared.rows.index.size

    def dense(weights: np.ndarray) -> np.ndarray:
        """GTSAM's own dense information matrix of the graph with these weights (0: no factor)."""
        full = dataclasses.replace(problem, dx=np.zeros((n, 6)), valid=np.ones(n, dtype=bool))
        meas = whiten_measurements(full, shared.rows)
        keep = weights > 0
        meas = dataclasses.replace(meas, index=meas.index[keep], rows=meas.rows[keep], W=meas.W[keep],
                                   z=meas.z[keep])
        lin = linearise_measurements(meas, prior.nominal, weights[keep])
        groups = factor_groups(meas, prior.chain)
        factors = measurement_factors(meas, lin, groups, n, np.arange(groups.size))
        linear = graph.assemble(prior.graph, factors)
        ordering = graph.elimination_ordering(n)
        H, _ = linear.hessian(ordering)
        return np.asarray(H)

    rng = np.random.default_rng(3)
    weights = np.ones(m)
    weights[rng.choice(m, 5, replace=False)] = 0.0  # failed
    weights[rng.choice(m, 4, replace=False)] = [0.3, 0.7, 1e-6, 0.5]
    changed = np.flatnonzero(weights < 1.0)
    change = lowrank.update([shared.columns(int(i)) for i in changed], weights[changed])
    H = dense(weights)
    # GTSAM's Hessian is in variable order: two chain positions per variable, the pose last,
    # i.e. exactly the chain-position vector (N + 1, 6) flattened.
    v = rng.standard_normal((n + 1, 6))
    np.testing.assert_allclose(lowrank.solve(shared.blocks, change, v).ravel(), np.linalg.solve(H, v.ravel()),
                               rtol=1e-9, atol=1e-9 * np.abs(np.linalg.solve(H, v.ravel())).max())
    Sigma = np.linalg.inv(H)
    chain = prior.chain
    joint, cov = lowrank.covariances(shared.joint, shared.cov, change, chain.order, chain.next_point,
                                     prior.nominal.C[:, :3, 3:])
    scale = np.abs(Sigma).max()
    np.testing.assert_allclose(joint.T, Sigma[-6:, -6:], atol=1e-9 * scale)
    for p in range(n):
        k = chain.position[p]
        np.testing.assert_allclose(joint.dd[p], Sigma[6 * k:6 * k + 6, 6 * k:6 * k + 6], atol=1e-9 * scale)
        np.testing.assert_allclose(joint.dT[p], Sigma[6 * k:6 * k + 6, -6:], atol=1e-9 * scale)
        C = prior.nominal.C[p]
        rows = np.zeros((6, 6 * (n + 1)))
        rows[:, 6 * k:6 * k + 6] = np.eye(6)
        rows[:, -6:] = C
        np.testing.assert_allclose(cov[p], rows @ Sigma @ rows.T, atol=1e-9 * scale)
        if chain.next_point[p] >= 0:
            np.testing.assert_allclose(joint.d_next[p], Sigma[6 * k:6 * k + 6, 6 * k + 6:6 * k + 12],
                                       atol=1e-9 * scale)


def test_cache_rebuilds_for_another_noise_model() -> None:
    layout, runs = _runs(5, 2)
    prior = prepare_prior(runs[0])
    cache = SharedCache()
    first = cache(runs[0], prior)
    assert cache(runs[1], prior) is first  # another run, other valid points: the same factorisation
    other = dataclasses.replace(runs[1], cov=runs[1].cov * 1.5)
    assert cache(other, prior) is not first
    got, path = estimate_shared(other, EstimationSettings(), first)
    assert path == "own: another noise model"
    own = estimate(other, EstimationSettings(), prior=prior)
    np.testing.assert_array_equal(got.corrections, own.corrections)


def test_a_badly_conditioned_update_is_solved_on_its_own() -> None:
    """Measurements 1e5 times more precise than the priors: a failed point's downdate forms
    its capacitance by cancelling ~10 digits, so the run is solved by its own factorisation
    (exactly the per-run one)."""
    rng = np.random.default_rng(2)
    layout = make_layout(N, noise_sigma=(1e-7, 1e-6), deviation_sigma=(1e-2, 1e-1),
                         placement_sigma=(1e-3, 1e-3))
    valid = np.ones(N, dtype=bool)
    valid[[5, 17]] = False
    problem, _ = sample(rng, layout, valid=valid, theta=np.zeros(6))
    prior = prepare_prior(problem)
    shared = share(problem, prior)
    settings = EstimationSettings(robust="none")
    got, path = estimate_shared(problem, settings, shared)
    assert path == "own: ill-conditioned update"
    np.testing.assert_array_equal(got.corrections, estimate(problem, settings, prior=prior).corrections)
    clean, _ = sample(rng, layout, theta=np.zeros(6))  # nothing failed: the shared factorisation itself
    assert estimate_shared(clean, settings, shared)[1] == SHARED
