"""V-groove with root gap, root faces and backing: the apex of the two bevels or a refusal.

The truth is the simulator's geometry (the apex where the two bevel planes meet,
:func:`pathcorr.sensor.laser.true_features`); the profiles are noise-free, so a right apex
is exact to rounding and a wrong bevel (root face or backing taken for it) is off by 0.1 mm
or more.
"""

import math

import numpy as np
import pytest

from pathcorr.features import extract
from pathcorr.geometry import inverse
from pathcorr.sensor import SensorSpec, build_section, nominal_pose
from pathcorr.sensor.laser import simulate_profile, true_features

SPEC = SensorSpec(fov_width=0.04, n_points=2048, noise_sigma=0.0)


def _profile(section, roll=0.0):
    T = nominal_pose(SPEC.standoff_mid, roll)
    return T, simulate_profile(T, section, SPEC, np.random.default_rng(0))


def _in_feature_frame(T, profile):
    pts = np.column_stack([np.zeros(len(profile)), profile, np.ones(len(profile))])
    return (inverse(T) @ pts.T).T[:, 1:3]


@pytest.mark.parametrize("roll_deg", [0.0, 6.0, -6.0, -12.0])
@pytest.mark.parametrize(("gap", "root_face"), [(0.0, 0.002), (0.001, 0.002), (0.002, 0.0005),
                                                (0.0016, 0.003)])
def test_apex_is_exact_whatever_the_gap_shows(gap, root_face, roll_deg):
    # rolled, a root face or the backing through the gap is in view (their points next to
    # the bevels must not join the bevels' lines)
    section = build_section("vgroove", {"gap": gap, "root_face": root_face})
    T, profile = _profile(section, math.radians(roll_deg))
    f = extract(profile, "vgroove")
    assert f.ok, f.reason
    np.testing.assert_allclose(f.values[:2], true_features(T, section)[:2], atol=1e-6)


@pytest.mark.parametrize("keep", ["root_face", "backing"])
def test_a_hidden_bevel_is_refused_not_replaced_by_the_root_face_or_backing(keep):
    section = build_section("vgroove", {"gap": 0.0016, "root_face": 0.003})
    T, profile = _profile(section, math.radians(6.0))
    p = section.params
    half = 0.5 * p["angle"]
    g2 = 0.5 * p["gap"]
    z_bottom = g2 / math.tan(half)
    yz = _in_feature_frame(T, profile)
    bevel = (yz[:, 0] > g2 + 1e-6) & (yz[:, 1] > z_bottom + 1e-6) & (yz[:, 1] < z_bottom + p["depth"] - 1e-6)
    face = (np.abs(yz[:, 0] - g2) < 1e-6) & (yz[:, 1] < z_bottom)
    assert bevel.sum() > 50 and (keep != "root_face" or face.sum() >= 8)
    hidden = profile.copy()
    hidden[bevel] = np.nan  # the +y bevel lost (shadow, camera), root face and backing seen
    if keep == "backing":
        hidden[face] = np.nan
    f = extract(hidden, "vgroove")
    assert not f.ok
    assert "bevel hidden" in f.reason, f.reason
    assert np.all(np.isnan(f.values))


def test_a_bevel_lost_for_a_short_stretch_at_its_top_still_measures():
    section = build_section("vgroove", {})
    T, profile = _profile(section)
    yz = _in_feature_frame(T, profile)
    top_edge = 0.5 * section.params["gap"] + section.params["depth"] * math.tan(0.5 * section.params["angle"])
    # 0.07 mm across (0.14 mm along the bevel) lost at the bevel's top
    lost = (yz[:, 0] > top_edge - 0.07e-3) & (yz[:, 0] < top_edge)
    assert lost.sum() >= 3
    profile[lost] = np.nan
    f = extract(profile, "vgroove")
    assert f.ok, f.reason
    np.testing.assert_allclose(f.values[:2], true_features(T, section)[:2], atol=1e-6)
    wide = extract(profile, "vgroove", max_bevel_gap=1e-4)  # the gate is the parameter
    assert not wide.ok and "max_bevel_gap 0.100 mm" in wide.reason


def test_the_simulators_groove_rolled_until_a_bevel_is_hidden_is_refused():
    # rolled 12 deg, the simulator's camera does not see the -y bevel at all: its root face
    # is the outermost surface next to that plate top
    section = build_section("vgroove", {"gap": 0.001})
    T, profile = _profile(section, math.radians(12.0))
    f = extract(profile, "vgroove")
    assert not f.ok and "bevel hidden" in f.reason, f.reason
