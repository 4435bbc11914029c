"""The noise model of the per-point corrections (pathcorr.correction.point_noise).

Truths: the features the simulator's own training measurement produces at a point (its
robot, sensor and extractor, another seed) for the characterised feature noise; the
simulator's repeatability draws for the repeatability term; the trigger model's formula
for the timing term; ``J Sigma J^T`` and the other terms formed here by hand for the
correction covariance; paths whose tangents are known for the motion directions.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pathcorr.correction.point_noise import (
    correction_covariances,
    feature_noise,
    motion_directions,
    noise_figures,
)
from pathcorr.features import extract
from pathcorr.geometry import dof_indices
from pathcorr.simulation.runs import Mover, training_measure, without_noise
from pathcorr.simulation.truth import draw_truth

FLOOR = 1e-12
"""The documented floor (m or rad)^2 on the characterised covariance's diagonal."""


def _first_points(cell) -> dict[str, int]:
    """Index of the first correction point of each feature that has one."""
    out: dict[str, int] = {}
    for i, p in enumerate(cell.measurement.points):
        out.setdefault(p.feature, i)
    return out


def _simulated_features(cell, i: int, n: int, seed: int) -> np.ndarray:
    """Feature values (n', 3) the simulator's training measurement gives at point ``i``'s x0
    (its robot's IK and FK, sensor noise, the extractor), profiles whose feature was found."""
    measure = training_measure(cell, draw_truth(cell, np.random.default_rng(seed)), i,
                               np.random.default_rng(seed + 1))
    kind = cell.workobject.feature(cell.measurement.points[i].feature).section.kind
    found = [extract(measure(np.zeros(6)), kind) for _ in range(n)]
    return np.array([f.values for f in found if f.ok])


@pytest.fixture(scope="module")
def quiet_robots(default_cell):
    """The default cell without robot errors: the only noise at x0 is the sensor's."""
    return replace(default_cell, simulation=replace(default_cell.simulation, robot_errors=False))


N_MC = 600


@pytest.fixture(scope="module")
def characterised(quiet_robots):
    return feature_noise(quiet_robots, np.random.default_rng(101), n=N_MC)


def test_feature_noise_is_the_noise_of_the_simulated_measurement(quiet_robots, characterised):
    """The fillet's extraction errors are Gaussian: its whole characterised covariance equals the
    sample covariance of the simulated measurement at its first point (other seeds)."""
    i = _first_points(quiet_robots)["pillar"]
    values = _simulated_features(quiet_robots, i, N_MC, seed=102)
    assert len(values) == N_MC
    sample = np.cov(values.T) + FLOOR * np.eye(3)
    L = np.linalg.cholesky(characterised[i])  # whitened by it, the sample covariance is ~ I
    eig = np.linalg.eigvalsh(np.linalg.solve(L, np.linalg.solve(L, sample).T))
    assert eig.min() > 0.8 and eig.max() < 1.25, eig


@pytest.mark.parametrize("feature", ["sill", "roof"])
def test_heavy_tailed_features_are_characterised_not_optimistically(quiet_robots, characterised, feature):
    """Step and lap positions have rare gross extraction errors (about 0.3 % of profiles, up to
    100-180 robust sigmas out): their angle (no tail) matches the simulated measurement, and
    their position sigmas are never below the simulated measurement's core (MAD) sigmas."""
    i = _first_points(quiet_robots)[feature]
    values = _simulated_features(quiet_robots, i, N_MC, seed=104)
    assert len(values) > 0.95 * N_MC, f"{feature}: the feature is lost in the simulated measurement"
    sigma = np.sqrt(np.diag(characterised[i]))
    assert sigma[2] == pytest.approx(values[:, 2].std(ddof=1), rel=0.15)
    core = 1.4826 * np.median(np.abs(values - np.median(values, axis=0)), axis=0)
    assert np.all(sigma[:2] >= core[:2]), (sigma, core)


def test_the_characterisation_is_stable_between_seeds(default_cell):
    """The station's own characterisation (the cell's seed) against two other seeds. With a
    plain sample covariance the rare gross step/lap extraction errors made it 3.5 um against 21
    and 14 um for the sill's first position value; the robust covariance leaves them out."""
    i = _first_points(default_cell)["sill"]
    seeds = (default_cell.simulation.seed, 0, 1)
    sigma = [np.sqrt(feature_noise(default_cell, np.random.default_rng(seed))[i, 0, 0]) for seed in seeds]
    assert max(sigma) / min(sigma) < 1.3, sigma


def test_points_of_a_feature_share_its_first_points_covariance(default_cell):
    sigma_s = feature_noise(default_cell, np.random.default_rng(3), n=50)
    points = default_cell.measurement.points
    assert sigma_s.shape == (len(points), 3, 3)
    firsts = _first_points(default_cell)
    for i, p in enumerate(points):
        np.testing.assert_array_equal(sigma_s[i], sigma_s[firsts[p.feature]])
    np.testing.assert_allclose(sigma_s, np.swapaxes(sigma_s, 1, 2), rtol=0, atol=0)
    assert np.all(np.linalg.eigvalsh(sigma_s) >= FLOOR * (1 - 1e-6))


def test_a_noise_free_sensor_gives_the_floor(default_cell):
    sigma_s = feature_noise(without_noise(default_cell), np.random.default_rng(4), n=20)
    floor = np.broadcast_to(FLOOR * np.eye(3), sigma_s.shape)
    np.testing.assert_allclose(sigma_s, floor, rtol=1e-9, atol=1e-24)


def test_repeatability_term_is_the_difference_of_two_simulated_visits(default_cell):
    """Training and measurement visit each deviate like the simulator's robot does; their
    difference per axis has the 1-sigma ``noise_figures`` gives."""
    rep, _ = noise_figures(default_cell)
    cell = replace(default_cell, simulation=replace(default_cell.simulation, robot_errors=True))
    mover = Mover.create(cell, cell.measurement_robot, draw_truth(cell, np.random.default_rng(5)))
    q = mover.joints_for(cell.measurement.points[0].T_wobj_tcp)
    rng = np.random.default_rng(6)
    visits = np.stack([mover.actual(q, rng)[:3, 3] for _ in range(8000)])
    difference = visits[0::2] - visits[1::2]
    np.testing.assert_allclose(difference.std(axis=0), rep, rtol=0.05)
    assert rep == pytest.approx(np.sqrt(2.0 / 3.0) * cell.measurement_robot.accuracy.repeatability, rel=1e-12)


def test_timing_term_is_the_rms_of_latency_and_jitter(default_cell):
    """The capture is ``latency + jitter * N(0, 1)`` after the trigger (the simulator's trigger
    model): its RMS offset is ``sqrt(latency^2 + jitter^2)``, sampled and by formula."""
    _, timing = noise_figures(default_cell)
    sensor = default_cell.sensor
    assert sensor.trigger_latency > 0 and sensor.trigger_jitter > 0  # both terms exercised
    assert timing == pytest.approx(np.sqrt(sensor.trigger_latency**2 + sensor.trigger_jitter**2), rel=1e-12)
    dt = sensor.trigger_latency + sensor.trigger_jitter * np.random.default_rng(7).standard_normal(200_000)
    assert timing == pytest.approx(np.sqrt(np.mean(dt**2)), rel=0.01)


def _on_path(cell, positions: np.ndarray):
    """``cell`` with its correction points moved to ``positions`` (N, 3), orientations kept."""
    meas = cell.measurement
    points = []
    for p, x in zip(meas.points, positions, strict=True):
        T = p.T_wobj_tcp.copy()
        T[:3, 3] = x
        points.append(replace(p, T_wobj_tcp=T))
    return replace(cell, measurement=replace(meas, points=tuple(points)))


def test_motion_directions_are_the_path_tangents_in_the_training_frames(default_cell):
    n = len(default_cell.measurement.points)
    R = np.stack([p.R_wobj_train for p in default_cell.measurement.points])
    along = np.array([0.6, -0.48, 0.64])  # a unit vector
    line = _on_path(default_cell, np.array([0.3, 0.1, 0.2]) + 0.05 * np.arange(n)[:, None] * along)
    np.testing.assert_allclose(motion_directions(line), np.einsum("nji,j->ni", R, along), atol=1e-12)

    # equally spaced on a circle: the direction the robot leaves each point in is the chord to
    # the next point, half a step ahead of the tangent (the last point: the chord it came in)
    phi = np.linspace(0.0, 1.5, n)
    circle = _on_path(default_cell, np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=1))
    half = phi + 0.5 * (phi[1] - phi[0])
    half[-1] = phi[-1] - 0.5 * (phi[1] - phi[0])
    leaving = np.stack([-np.sin(half), np.cos(half), np.zeros(n)], axis=1)
    got = np.einsum("nij,nj->ni", R, motion_directions(circle))  # back in wobj axes
    np.testing.assert_allclose(got, leaving, atol=1e-12)


def test_the_last_point_of_a_series_moves_towards_the_next_feature(default_cell):
    points = default_cell.measurement.points
    last_sill = max(i for i, p in enumerate(points) if p.feature == "sill")
    d = points[last_sill].R_wobj_train @ motion_directions(default_cell)[last_sill]  # wobj axes
    jump = points[last_sill + 1].T_wobj_tcp[:3, 3] - points[last_sill].T_wobj_tcp[:3, 3]
    np.testing.assert_allclose(d, jump / np.linalg.norm(jump), atol=1e-12)
    first_roof = last_sill + 1  # ... and the first point of the next along its own seam
    d = points[first_roof].R_wobj_train @ motion_directions(default_cell)[first_roof]
    seam = points[first_roof + 1].T_wobj_tcp[:3, 3] - points[first_roof].T_wobj_tcp[:3, 3]
    np.testing.assert_allclose(d, seam / np.linalg.norm(seam), atol=1e-12)


def test_correction_covariance_is_j_sigma_jt_plus_the_robot_terms(default_cell, default_job):
    cell, trainings = default_cell, default_job.trainings
    rng = np.random.default_rng(8)
    A = rng.normal(scale=1e-5, size=(len(trainings), 3, 3))
    sigma_s = A @ np.swapaxes(A, 1, 2) + 1e-12 * np.eye(3)  # any SPD feature noise
    got = correction_covariances(cell, trainings, sigma_s)
    assert got.shape == (len(trainings), 6, 6)

    repeatability = np.sqrt(2.0 / 3.0) * cell.measurement_robot.accuracy.repeatability
    timing = np.hypot(cell.sensor.trigger_latency, cell.sensor.trigger_jitter)
    p = np.array([q.T_wobj_tcp[:3, 3] for q in cell.measurement.points])
    chord = np.concatenate([p[1:] - p[:-1], p[-1:] - p[-2:-1]])  # towards the next point
    for i, (point, t) in enumerate(zip(cell.measurement.points, trainings, strict=True)):
        idx = dof_indices(point.dofs)
        want = np.zeros((6, 6))
        want[np.ix_(idx, idx)] = t.J @ (2.0 * sigma_s[i]) @ t.J.T  # s0 and s: the noise twice
        trans = idx[idx < 3]
        direction = point.R_wobj_train.T @ (chord[i] / np.linalg.norm(chord[i]))
        v = point.speed * timing * direction[trans]
        want[np.ix_(trans, trans)] += repeatability**2 * np.eye(len(trans)) + np.outer(v, v)
        np.testing.assert_allclose(got[i], want, rtol=1e-9, atol=1e-9 * np.abs(want).max(),
                                   err_msg=point.name)
        untrained = np.setdiff1d(np.arange(6), idx)
        assert np.all(got[i][untrained] == 0.0) and np.all(got[i][:, untrained] == 0.0)


def test_robust_covariance_recovers_a_gaussian_covariance_despite_gross_errors():
    from pathcorr.correction.point_noise import robust_covariance

    rng = np.random.default_rng(11)
    A = np.array([[3.0, 0.0, 0.0], [1.0, 2.0, 0.0], [0.5, -0.3, 1.0]]) * 1e-6
    cov = A @ A.T
    x = rng.standard_normal((20000, 3)) @ A.T
    np.testing.assert_allclose(robust_covariance(x), cov, rtol=0.05, atol=0.05 * cov.max())
    x[::100] += rng.uniform(-1e-3, 1e-3, x[::100].shape)  # 1 % gross errors, ~300 sigmas out
    assert np.cov(x.T)[0, 0] > 100 * cov[0, 0]
    np.testing.assert_allclose(robust_covariance(x), cov, rtol=0.05, atol=0.05 * cov.max())
