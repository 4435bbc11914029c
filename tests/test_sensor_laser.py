"""Laser-plane cut and profile simulation against independent geometry."""

import numpy as np
import pytest

from pathcorr.errors import SensorError
from pathcorr.geometry import inverse, rot_x, rot_y, rot_z
from pathcorr.sensor import (
    SECTION_KINDS,
    SensorSpec,
    build_section,
    laser_polyline,
    nominal_pose,
    perturbed_poses,
    ray_directions,
    simulate_profile,
    simulate_profiles,
    true_features,
)

EXACT = SensorSpec(noise_sigma=0.0, n_points=512)


def _oblique_pose():
    T = nominal_pose(0.1)
    T[:3, :3] = rot_x(0.2) @ rot_y(0.3) @ rot_z(0.25) @ T[:3, :3]
    T[:3, 3] += [0.004, -0.003, 0.002]
    return T


def test_spec_validation_names_the_field():
    assert SensorSpec().standoff_mid == pytest.approx(0.1)
    for bad, field in [({"fov_width": 0.0}, "fov_width"), ({"n_points": 1}, "n_points"),
                       ({"standoff_min": 0.2}, "standoff"), ({"dropout_fraction": 2.0},
                                                             "dropout_fraction"),
                       ({"noise_sigma": float("nan")}, "noise_sigma")]:
        with pytest.raises(SensorError, match=field):
            SensorSpec(**bad)


@pytest.mark.parametrize("kind", SECTION_KINDS)
def test_laser_polyline_is_exact_for_an_oblique_plane(kind):
    section = build_section(kind, {})
    T = _oblique_pose()
    poly = laser_polyline(T, section)
    # Back in the feature frame every vertex lies on its extrusion line (same y, z).
    p_f = (inverse(T) @ np.c_[np.zeros(len(poly)), poly, np.ones(len(poly))].T).T
    assert np.allclose(p_f[:, 1:3], section.polyline, atol=1e-15)


def test_true_features_of_the_step_are_the_cut_corner_and_base_direction():
    section = build_section("step", {})
    T = _oblique_pose()
    poly = laser_polyline(T, section)
    y, z, angle = true_features(T, section)
    assert np.allclose([y, z], poly[1], atol=1e-15)
    d = poly[3] - poly[2]
    assert np.isclose(np.tan(angle), d[1] / d[0])
    assert -np.pi / 2 < angle <= np.pi / 2


def _distance_to_polyline(points, poly):
    a, b = poly[:-1], poly[1:]
    e = b - a
    t = np.clip(np.einsum("nkj,kj->nk", points[:, None] - a, e) / np.einsum("kj,kj->k", e, e),
                0, 1)
    closest = a + t[..., None] * e
    return np.linalg.norm(points[:, None] - closest, axis=2).min(axis=1)


@pytest.mark.parametrize("kind", SECTION_KINDS)
def test_noise_free_points_lie_on_the_surface_and_on_their_rays(kind):
    section = build_section(kind, {})
    T = _oblique_pose() if kind != "fillet" else nominal_pose(0.1, -0.5)
    profile = simulate_profile(T, section, EXACT, np.random.default_rng(0))
    ok = ~np.isnan(profile[:, 0])
    assert ok.sum() > 100
    assert _distance_to_polyline(profile[ok], laser_polyline(T, section)).max() < 1e-12
    d = ray_directions(EXACT)[ok]
    assert np.abs(profile[ok, 0] * d[:, 1] - profile[ok, 1] * d[:, 0]).max() < 1e-15
    z = profile[ok, 1]
    assert z.min() >= EXACT.standoff_min and z.max() <= EXACT.standoff_max


def test_flank_facing_away_from_the_camera_is_occluded():
    # side -1: the flank faces -y, the camera sits at +y: no flank point, and the base just
    # beyond the flank (the camera's shadow) is lost too.
    spec = SensorSpec(noise_sigma=0.0, n_points=2048)
    T = nominal_pose(0.1)
    T[1, 3] = 0.002  # put the edge at y = +2 mm so that the laser lights the flank
    section = build_section("step", {"side": -1.0})
    profile = simulate_profile(T, section, spec, np.random.default_rng(0))
    poly = laser_polyline(T, section)
    flank = poly[1:3]
    ok = ~np.isnan(profile[:, 0])
    assert _distance_to_polyline(profile[ok], flank).min() > 1e-6
    # Without the camera's baseline the same flank is seen.
    seen = simulate_profile(T, section, SensorSpec(noise_sigma=0.0, camera_baseline=-0.035),
                            np.random.default_rng(0))
    ok = ~np.isnan(seen[:, 0])
    assert (_distance_to_polyline(seen[ok], flank) < 1e-12).sum() >= 3


def test_noise_dropouts_outliers_statistics_and_determinism():
    spec = SensorSpec(noise_sigma=1e-4, dropout_fraction=0.1, outlier_fraction=0.05,
                      n_points=2048)
    section = build_section("step", {"height": 0.001})
    T = perturbed_poses(nominal_pose(0.1), np.random.default_rng(1), 20, 0.001, 0.01)
    a = simulate_profiles(T, section, spec, np.random.default_rng(7))
    b = simulate_profiles(T, section, spec, np.random.default_rng(7))
    assert np.array_equal(a, b, equal_nan=True)
    clean = simulate_profiles(T, section, SensorSpec(noise_sigma=0.0, n_points=2048),
                              np.random.default_rng(7))
    both = ~np.isnan(a[..., 0]) & ~np.isnan(clean[..., 0])
    dropped = np.isnan(a[..., 0]) & ~np.isnan(clean[..., 0])
    assert dropped.sum() / (~np.isnan(clean[..., 0])).sum() == pytest.approx(0.1, abs=0.02)
    r = np.linalg.norm(a[both], axis=1) - np.linalg.norm(clean[both], axis=1)
    big = np.abs(r) > 1e-3
    assert big.mean() == pytest.approx(0.05 * 0.8, abs=0.015)  # |U(-5, 5) mm| > 1 mm: 80 %
    mad = np.median(np.abs(r - np.median(r)))
    assert 1.4826 * mad == pytest.approx(1e-4, rel=0.1)  # 5 % outliers inflate the MAD


def test_bad_poses_raise():
    section = build_section("step", {})
    with pytest.raises(SensorError, match="shape"):
        laser_polyline(np.eye(3), section)
    parallel = nominal_pose(0.1)
    parallel[:3, :3] = rot_z(np.pi / 2) @ parallel[:3, :3]
    with pytest.raises(SensorError, match="laser plane"):
        laser_polyline(parallel, section)
    with pytest.raises(SensorError, match="rotation"):
        laser_polyline(np.diag([2.0, 1.0, 1.0, 1.0]), section)
