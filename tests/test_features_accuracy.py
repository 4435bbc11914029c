"""Extraction accuracy against the simulator's ground truth (true_features).

1000 random poses per kind (offsets up to 3 mm, tilts up to 3 deg about every sensor axis)
with 0.02 mm range noise, 2 % outliers and 5 % dropouts, on a 2048-point and a 640-point
sensor. Noise-free profiles: exact (< 1e-6 m) where the step's flank is in the profile,
within half a sample spacing where the camera or the laser cannot see it.
"""

import math

import numpy as np
import pytest

from pathcorr.features import extract, extract_batch
from pathcorr.sensor import (
    SECTION_KINDS,
    SensorSpec,
    build_section,
    laser_polyline,
    nominal_pose,
    perturbed_poses,
    simulate_profiles,
    true_features,
)

NOISY = {
    2048: SensorSpec(fov_width=0.04, n_points=2048, noise_sigma=2e-5, outlier_fraction=0.02,
                     dropout_fraction=0.05),
    640: SensorSpec(fov_width=0.025, n_points=640, noise_sigma=2e-5, outlier_fraction=0.02,
                    dropout_fraction=0.05),
}
AVAILABILITY = {2048: 0.99, 640: 0.965}
ROLL = {"step": 0.0, "lap": 0.0, "fillet": -math.radians(30.0), "vgroove": 0.0}
"""The fillet is measured looking into the corner's open side (see docs/sensor.md)."""


def _poses(kind, spec, n, seed):
    rng = np.random.default_rng(seed)
    return perturbed_poses(nominal_pose(spec.standoff_mid, ROLL[kind]), rng, n, 0.003,
                           math.radians(3.0))


def _truth(T, section):
    return np.array([true_features(t, section) for t in T])


@pytest.mark.parametrize("n_points", [2048, 640])
@pytest.mark.parametrize("kind", SECTION_KINDS)
def test_noisy_accuracy_over_1000_poses(kind, n_points):
    spec = NOISY[n_points]
    section = build_section(kind, {})
    T = _poses(kind, spec, 1000, seed=n_points)
    profiles = simulate_profiles(T, section, spec, np.random.default_rng(3))
    batch = extract_batch(profiles, kind)
    truth = _truth(T, section)
    # 640 points over 25 mm (39 um spacing): 1.4-3 % of the step, lap and V-groove profiles
    # are honestly refused (a hidden corner with two or more rays lost right after it, whose
    # worst-case error exceeds 0.1 mm; short bevels whose apex has a predicted sigma above
    # 0.02 mm; short bases whose angle sigma exceeds 0.1 deg); before those gates they came
    # back ok with errors up to 0.15 mm
    assert batch.ok.mean() >= AVAILABILITY[n_points], set(r for r in batch.reason if r)
    ok = batch.ok
    pivot = np.linalg.norm(batch.values[ok, :2] - truth[ok, :2], axis=1)
    angle = np.degrees(batch.values[ok, 2] - truth[ok, 2])
    assert math.sqrt(np.mean(pivot**2)) <= 2e-5
    assert math.sqrt(np.mean(angle**2)) <= 0.05
    assert np.all(np.isnan(batch.values[~ok]))


def _flank_points(profile, T, section):
    """Number of profile points on the flank segment (independent of the extractor)."""
    a, b = laser_polyline(T, section)[1:3]
    p = profile[~np.isnan(profile[:, 0])]
    e = b - a
    t = (p - a) @ e / (e @ e)
    inside = (t > 1e-9) & (t < 1 - 1e-9)
    dist = np.abs((p - a) @ np.array([-e[1], e[0]])) / np.linalg.norm(e)
    return int(np.sum(inside & (dist < 1e-12)))


def _spacing_at_pivot(profile, pivot):
    """Distance between the two adjacent samples of the upper surface nearest the pivot."""
    p = profile[~np.isnan(profile[:, 0])]
    near = np.argsort(np.linalg.norm(p - pivot, axis=1))[:6]
    d = np.linalg.norm(np.diff(p[np.sort(near)], axis=0), axis=1)
    return float(np.min(d))


@pytest.mark.parametrize("kind", ["step", "lap"])
def test_noise_free_visible_flank_is_exact_hidden_flank_within_half_spacing(kind):
    spec = SensorSpec(noise_sigma=0.0, n_points=2048)
    cases = {"visible": 0, "hidden": 0}
    for side in (1.0, -1.0):
        section = build_section(kind, {"side": side})
        T = _poses(kind, spec, 150, seed=int(side + 5))
        profiles = simulate_profiles(T, section, spec, np.random.default_rng(0))
        batch = extract_batch(profiles, kind)
        truth = _truth(T, section)
        assert batch.ok.all()
        for profile, t, values, true in zip(profiles, T, batch.values, truth, strict=True):
            error = np.linalg.norm(values[:2] - true[:2])
            if _flank_points(profile, t, section) >= 2:
                cases["visible"] += 1
                assert error < 1e-6
            else:
                cases["hidden"] += 1
                assert error <= 0.5 * _spacing_at_pivot(profile, true[:2]) + 1e-6
            assert abs(values[2] - true[2]) < 1e-9
    assert cases["visible"] >= 20 and cases["hidden"] >= 20, cases


@pytest.mark.parametrize("kind", ["fillet", "vgroove"])
def test_noise_free_root_is_exact(kind):
    spec = SensorSpec(noise_sigma=0.0, n_points=2048)
    section = build_section(kind, {})
    T = _poses(kind, spec, 200, seed=11)
    batch = extract_batch(simulate_profiles(T, section, spec, np.random.default_rng(0)), kind)
    truth = _truth(T, section)
    assert batch.ok.all()
    assert np.abs(batch.values - truth).max() < 1e-6


def test_single_extract_matches_batch_row():
    spec = NOISY[2048]
    section = build_section("step", {})
    T = _poses("step", spec, 3, seed=1)
    profiles = simulate_profiles(T, section, spec, np.random.default_rng(1))
    batch = extract_batch(profiles, "step")
    one = extract(profiles[2], "step")
    assert np.array_equal(one.values, batch.values[2]) and one.ok == batch.ok[2]
    assert one.inliers == batch.inliers[2] and one.rms == batch.rms[2]
