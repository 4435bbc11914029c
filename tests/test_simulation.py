"""The cell simulator against analytic truths (issue: cell simulator)."""

from dataclasses import replace

import numpy as np
import pytest

from pathcorr.cell.loader import load_cell
from pathcorr.features import extract
from pathcorr.geometry import exp_so3, inverse
from pathcorr.sensor.laser import simulate_profile
from pathcorr.simulation.runs import Mover, simulate_measurement_run, without_noise
from pathcorr.simulation.truth import draw_truth, ou_samples


@pytest.fixture(scope="module")
def cell():
    return load_cell()


@pytest.fixture(scope="module")
def quiet(cell):
    return without_noise(cell)


def _features(cell, profiles):
    out = []
    for p, prof in zip(cell.measurement.points, profiles, strict=True):
        out.append(extract(prof, cell.workobject.feature(p.feature).section.kind).values)
    return np.array(out)


def test_zero_noise_features_equal_nominal_and_truth_is_zero(quiet):
    rng = np.random.default_rng(3)
    truth = draw_truth(quiet, rng)
    raw, run_truth = simulate_measurement_run(quiet, truth, rng, mode="stop")
    assert np.abs(run_truth.full).max() < 1e-15
    # The nominal features: the sensor exactly at x0 in front of the nominal work object.
    nominal = []
    for p in quiet.measurement.points:
        section = quiet.workobject.feature(p.feature).section
        T_sensor_feature = inverse(p.T_wobj_tcp @ inverse(quiet.sensor.T_sensor_tcp)) @ p.T_wobj_feature
        nominal.append(simulate_profile(T_sensor_feature, section, quiet.sensor.spec, rng))
    np.testing.assert_allclose(_features(quiet, raw.profiles), _features(quiet, np.array(nominal)), atol=1e-9)


def test_pure_translation_of_the_work_object_is_the_truth_everywhere(quiet):
    shift = np.array([1.2e-3, -0.7e-3, 2.1e-3, 0, 0, 0])
    cell = replace(quiet, simulation=replace(quiet.simulation, placement=shift))
    _, run_truth = simulate_measurement_run(cell, draw_truth(cell, np.random.default_rng(0)),
                                            np.random.default_rng(0), mode="stop")
    np.testing.assert_allclose(run_truth.full, np.tile(shift, (len(run_truth.full), 1)), atol=1e-15)
    for prog in run_truth.applications.values():
        np.testing.assert_allclose(prog, np.tile(shift, (len(prog), 1)), atol=1e-15)


def test_rotation_of_the_work_object_gives_lever_arm_translations(quiet):
    w = np.radians([0.1, -0.2, 0.3])
    t = np.array([0.5e-3, 0.0, -0.3e-3])
    cell = replace(quiet, simulation=replace(quiet.simulation, placement=np.concatenate([t, w])))
    _, run_truth = simulate_measurement_run(cell, draw_truth(cell, np.random.default_rng(0)),
                                            np.random.default_rng(0), mode="stop")
    R = exp_so3(w)
    for p, got in zip(cell.measurement.points, run_truth.full, strict=True):
        p_wobj = p.T_wobj_tcp[:3, 3]
        np.testing.assert_allclose(got[:3], R @ p_wobj + t - p_wobj, atol=1e-12)
        np.testing.assert_allclose(got[3:], w, atol=1e-12)


def test_trained_truth_is_the_full_truth_in_training_axes(quiet):
    cell = replace(quiet, simulation=replace(quiet.simulation, placement=np.array([1e-3, 2e-3, 0, 0, 0, 0])))
    _, run_truth = simulate_measurement_run(cell, draw_truth(cell, np.random.default_rng(0)),
                                            np.random.default_rng(0), mode="stop")
    for i, p in enumerate(cell.measurement.points):
        want = p.R_wobj_train.T @ run_truth.full[i, :3]
        for k, d in enumerate("xyz"):
            assert run_truth.trained[i, k] == pytest.approx(want[k] if d in p.dofs else 0.0, abs=1e-15)


@pytest.mark.parametrize("robot", ["meas", "weld1"])
def test_absolute_accuracy_and_repeatability_match_the_cell(cell, robot):
    rng = np.random.default_rng(11)
    truth = draw_truth(cell, rng)
    config = cell.robot(robot)
    mover = Mover.create(cell, config, truth)
    Q = mover.nominal.random_q(rng, 400)
    err = [np.linalg.norm(mover.actual(q, None)[:3, 3] - mover.reported(q)[:3, 3]) for q in Q]
    assert np.sqrt(np.mean(np.square(err))) == pytest.approx(config.accuracy.absolute, rel=0.2)
    q = Q[0]
    visits = np.array([mover.actual(q, rng)[:3, 3] for _ in range(400)])
    spread = np.linalg.norm(visits - visits.mean(axis=0), axis=1)
    assert np.sqrt(np.mean(spread**2)) == pytest.approx(config.accuracy.repeatability, rel=0.2)


def test_flyby_stays_within_the_zone_and_is_faster(quiet):
    rng = np.random.default_rng(5)
    truth = draw_truth(quiet, rng)
    fly, _ = simulate_measurement_run(quiet, truth, rng, mode="flyby")
    stop, _ = simulate_measurement_run(quiet, truth, rng, mode="stop")
    points = quiet.measurement.points
    x0 = np.array([p.T_wobj_tcp[:3, 3] for p in points])
    dev = np.linalg.norm(fly.T_wobj_tcp[:, :3, 3] - x0, axis=1)
    zones = np.array([p.zone for p in quiet.measurement.points])
    assert np.all(dev <= zones + 1e-9)
    assert max(dev) > 1e-5, "the default cell's fly-by must actually leave some points"
    assert fly.motion_time < stop.motion_time
    assert np.all(np.diff(fly.trigger_time) > 0) and np.all(np.diff(stop.trigger_time) > 0)
    stop_dev = np.linalg.norm(stop.T_wobj_tcp[:, :3, 3] - x0, axis=1)
    assert max(stop_dev) < 1e-9


def test_zero_latency_profile_agrees_with_the_reported_pose(quiet):
    rng = np.random.default_rng(2)
    truth = draw_truth(quiet, rng)
    raw, _ = simulate_measurement_run(quiet, truth, rng, mode="flyby")
    for p, T, prof in zip(quiet.measurement.points, raw.T_wobj_tcp, raw.profiles, strict=True):
        section = quiet.workobject.feature(p.feature).section
        T_sensor_feature = inverse(T @ inverse(quiet.sensor.T_sensor_tcp)) @ p.T_wobj_feature
        expected = simulate_profile(T_sensor_feature, section, quiet.sensor.spec, rng)
        np.testing.assert_allclose(prof, expected, atol=1e-9)


def test_latency_moves_the_capture_along_the_path(quiet):
    latency = 0.004
    cell = replace(quiet, sensor=replace(quiet.sensor, trigger_latency=latency))
    rng = np.random.default_rng(2)
    truth = draw_truth(cell, rng)
    raw, _ = simulate_measurement_run(cell, truth, rng, mode="flyby")
    i = cell.measurement.index("S05")
    p = cell.measurement.points[i]
    section = cell.workobject.feature(p.feature).section
    T = raw.T_wobj_tcp[i]
    at_trigger = simulate_profile(inverse(T @ inverse(cell.sensor.T_sensor_tcp)) @ p.T_wobj_feature,
                                  section, cell.sensor.spec, rng)
    # Moving along the seam at speed v shifts the laser line along the seam by v * latency,
    # which on a curved seam shows as a small shift of the profile, never as nothing at all.
    assert np.nanmax(np.abs(raw.profiles[i] - at_trigger)) > 1e-7


def test_same_seed_same_run_bit_for_bit(cell):
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(1234)
        truth = draw_truth(cell, rng)
        runs.append(simulate_measurement_run(cell, truth, rng))
    (a, ta), (b, tb) = runs
    assert np.array_equal(a.profiles, b.profiles, equal_nan=True)
    assert np.array_equal(a.T_wobj_tcp, b.T_wobj_tcp) and np.array_equal(ta.full, tb.full)


def test_ou_field_has_the_configured_variance_and_correlation():
    rng = np.random.default_rng(0)
    sigma, length = np.array([1.0, 2.0, 0.5, 0.1, 0.1, 0.1]), 0.1
    pos = np.arange(0, 200.0, 0.02)
    d = ou_samples(pos, sigma, length, rng)
    np.testing.assert_allclose(d.std(axis=0), sigma, rtol=0.1)
    lag = 5  # 0.1 m = one correlation length
    corr = np.mean(d[:-lag, 0] * d[lag:, 0]) / sigma[0] ** 2
    assert corr == pytest.approx(np.exp(-1.0), abs=0.05)
