"""Bad input and quality gates: FeatureError or ok=False with a reason, never NaN-free junk."""

import math

import numpy as np
import pytest

from pathcorr.errors import FeatureError
from pathcorr.features import FEATURE_KINDS, extract, extract_batch, feature_params
from pathcorr.sensor import (
    SensorSpec,
    build_section,
    nominal_pose,
    simulate_profile,
    simulate_profiles,
)

SPEC = SensorSpec(noise_sigma=2e-5, outlier_fraction=0.02, dropout_fraction=0.05)


def _step_profile(seed=0, **section):
    return simulate_profile(nominal_pose(0.1), build_section("step", section), SPEC,
                            np.random.default_rng(seed))


@pytest.mark.parametrize("bad", [np.zeros((10, 3)), np.zeros(10), np.zeros((0, 2)),
                                 np.zeros((2, 5, 2)), [["a", "b"]], None])
def test_wrong_shape_or_type_raises(bad):
    with pytest.raises(FeatureError, match="profile"):
        extract(bad, "step")


def test_batch_shape_and_infinite_values_raise():
    with pytest.raises(FeatureError, match=r"\(N, n, 2\)"):
        extract_batch(np.zeros((5, 2)), "step")
    profile = _step_profile()
    profile[3] = [np.inf, 0.1]
    with pytest.raises(FeatureError, match="infinite"):
        extract(profile, "step")


def test_unknown_kind_and_parameter_list_choices():
    with pytest.raises(FeatureError, match="valid choices: fillet, lap, step, vgroove"):
        extract(_step_profile(), "butt")
    with pytest.raises(FeatureError, match="valid choices: .*min_height"):
        extract(_step_profile(), "step", height=1.0)
    with pytest.raises(FeatureError, match="base_side"):
        extract(_step_profile(), "fillet", base_side=2)
    with pytest.raises(FeatureError, match="integer"):
        extract(_step_profile(), "step", n_iter=1.5)
    with pytest.raises(FeatureError, match="number"):
        extract(_step_profile(), "step", max_rms="big")
    assert set(feature_params("vgroove")) >= {"min_depth", "min_angle", "max_rms"}


@pytest.mark.parametrize("kind", FEATURE_KINDS)
def test_all_nan_and_too_few_points_are_not_ok(kind):
    for profile in (np.full((2048, 2), np.nan), _step_profile()[:15]):
        feature = extract(profile, kind)
        assert not feature.ok and feature.reason.startswith("too few points")
        assert np.all(np.isnan(feature.values))


def test_plane_without_edge_is_not_ok():
    # The edge lies 30 mm to the side: the profile sees the upper surface only.
    T = nominal_pose(0.1)
    T[1, 3] = 0.03
    profile = simulate_profile(T, build_section("step", {}), SPEC, np.random.default_rng(1))
    feature = extract(profile, "step")
    assert not feature.ok and "no edge in the field of view" in feature.reason
    assert np.all(np.isnan(feature.values))


def test_too_small_step_is_not_ok():
    feature = extract(_step_profile(height=1e-4), "step")
    assert not feature.ok and "step height" in feature.reason


def test_residual_gate():
    noisy = SensorSpec(noise_sigma=3e-4)
    profile = simulate_profile(nominal_pose(0.1), build_section("step", {}), noisy,
                               np.random.default_rng(2))
    feature = extract(profile, "step")
    assert not feature.ok and feature.reason.startswith("fit residual too large")
    assert feature.rms > 1e-4
    assert extract(profile, "step", max_rms=1e-3).ok


def test_range_gate():
    profile = simulate_profile(nominal_pose(0.1), build_section("vgroove", {}), SPEC,
                               np.random.default_rng(3))
    assert extract(profile, "vgroove").ok
    # Drop the groove's lower half: the bevels still meet at the apex, but that now lies
    # 2.9 mm below the deepest measured point.
    cut = profile.copy()
    top = 0.1 - 0.004 - 0.0005 / math.tan(math.radians(30.0))  # plate tops, z in m
    cut[profile[:, 1] > top + 0.002] = np.nan
    feature = extract(cut, "vgroove", range_margin=0.001)
    assert not feature.ok and feature.reason.startswith("feature outside the range")
    assert np.all(np.isnan(feature.values))
    assert extract(cut, "vgroove", range_margin=0.004).ok


def test_vgroove_and_fillet_without_their_feature():
    flat = simulate_profile(nominal_pose(0.1), build_section("step", {"height": 0.003}), SPEC,
                            np.random.default_rng(4))
    flat[:, 1] = np.where(np.isnan(flat[:, 1]), np.nan, 0.1)  # a plane
    assert "no groove" in extract(flat, "vgroove").reason
    assert not extract(flat, "fillet").ok


def test_batch_reasons_line_up_with_profiles():
    profiles = simulate_profiles(np.stack([nominal_pose(0.1)] * 3), build_section("step", {}),
                                 SPEC, np.random.default_rng(5))
    profiles[1] = np.nan
    batch = extract_batch(profiles, "step")
    assert len(batch) == 3 and batch.ok.tolist() == [True, False, True]
    assert batch.reason[0] == "" and batch.reason[1].startswith("too few points")
    assert batch[1].inliers == 0 and math.isnan(batch[1].rms)
