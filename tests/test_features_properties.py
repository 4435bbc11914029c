"""Equivariance: a rigid motion of the profile moves the features with it (hypothesis)."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pathcorr.features import extract
from pathcorr.sensor import (
    SensorSpec,
    build_section,
    nominal_pose,
    perturbed_poses,
    simulate_profile,
)

SPEC = SensorSpec(noise_sigma=2e-5, outlier_fraction=0.02, dropout_fraction=0.05)
ROLL = {"step": 0.0, "lap": 0.0, "vgroove": 0.0, "fillet": -math.radians(25.0)}
"""The fillet seen into its open side; 25 deg, not 30, so that turning the profile by up to
0.2 rad keeps base and wall 10 deg apart in their inclination to the sensor's y axis (the
extractor refuses to guess the roles closer than that)."""
GATES = {"max_sigma": 1.0, "max_angle_sigma": 1.0}
"""Gates that depend on where the profile lies relative to the emitter and camera (a moved
profile is not one the sensor could have measured): off here, the values must still move."""
HIDDEN = {"step": {"max_hidden_error": 1.0}, "lap": {"max_hidden_error": 1.0}}


def _extract(profile, kind):
    return extract(profile, kind, **GATES, **HIDDEN.get(kind, {}))


def _profile(kind, seed):
    rng = np.random.default_rng(seed)
    T = perturbed_poses(nominal_pose(0.1, ROLL[kind]), rng, 1, 0.002, math.radians(2.0))[0]
    return simulate_profile(T, build_section(kind, {}), SPEC, rng)


kinds = st.sampled_from(["step", "lap", "fillet", "vgroove"])
seeds = st.integers(0, 10_000)
mm = st.floats(-0.01, 0.01)


@settings(max_examples=25, deadline=None)
@given(kind=kinds, seed=seeds, dy=mm, dz=mm)
def test_translation_moves_the_pivot_by_the_same_amount(kind, seed, dy, dz):
    profile = _profile(kind, seed)
    before = _extract(profile, kind)
    after = _extract(profile + [dy, dz], kind)
    assert before.ok and after.ok
    assert np.allclose(after.values[:2], before.values[:2] + [dy, dz], atol=1e-9, rtol=0)
    assert math.isclose(after.values[2], before.values[2], abs_tol=1e-9)


@settings(max_examples=25, deadline=None)
@given(kind=kinds, seed=seeds, phi=st.floats(-0.2, 0.2), cy=mm, cz=mm)
def test_rotation_in_the_plane_turns_the_angle_by_the_same_amount(kind, seed, phi, cy, cz):
    profile = _profile(kind, seed)
    before = _extract(profile, kind)
    centre = np.array([cy, 0.1 + cz])
    R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    after = _extract((profile - centre) @ R.T + centre, kind)
    assert before.ok and after.ok
    assert math.isclose(after.values[2], before.values[2] + phi, abs_tol=1e-9)
    assert np.allclose(after.values[:2], R @ (before.values[:2] - centre) + centre, atol=1e-9,
                       rtol=0)
