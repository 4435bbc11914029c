"""The cell supplies what a profile cannot: the fillet's base side, the camera's position."""

import numpy as np

from pathcorr.correction.extraction import extraction_params
from pathcorr.features import extract_batch
from pathcorr.geometry import inverse
from pathcorr.sensor import SensorSpec, build_section, nominal_pose
from pathcorr.sensor.laser import simulate_profiles, true_features
from pathcorr.simulation.random_cell import random_cell


def _fillet_points(seeds=range(12)):
    for k in seeds:
        cell = random_cell(np.random.default_rng([20261217, k]))
        for i, p in enumerate(cell.measurement.points):
            if cell.workobject.feature(p.feature).section.kind == "fillet":
                yield cell, i, p


def test_the_cells_base_side_is_the_side_the_base_plate_lies_on_in_the_profile():
    checked = 0
    for cell, i, p in _fillet_points():
        section = cell.workobject.feature(p.feature).section
        T = inverse(p.T_wobj_tcp @ inverse(cell.sensor.T_sensor_tcp)) @ p.T_wobj_feature
        profiles = simulate_profiles(np.repeat(T[None], 20, 0), section, cell.sensor.spec,
                                     np.random.default_rng(i))
        side = extraction_params(cell, i)["base_side"]
        assert side in (-1.0, 1.0)
        right = extract_batch(profiles, "fillet", base_side=side)
        wrong = extract_batch(profiles, "fillet", base_side=-side)
        assert right.ok.mean() >= 0.9, set(right.reason)
        assert not wrong.ok.any()
        assert all("base side" in r for r in wrong.reason if "base plate" in r) and any(wrong.reason)
        error = np.linalg.norm(right.values[right.ok, :2] - true_features(T, section)[:2], axis=1)
        assert error.max() < 1e-4
        checked += 1
    assert checked >= 3


def test_step_and_lap_get_the_cells_camera_position():
    cell = random_cell(np.random.default_rng([20261217, 0]))
    for i, p in enumerate(cell.measurement.points):
        kind = cell.workobject.feature(p.feature).section.kind
        params = extraction_params(cell, i)
        if kind in ("step", "lap"):
            assert params == {"camera_y": cell.sensor.spec.camera_baseline}
        elif kind == "vgroove":
            assert params == {}


def test_no_gross_vgroove_apex_with_a_root_face_and_a_hidden_gap():
    # the V-groove of a generated cell (random_cell seed 11 as of 2026-12-17): 2 mm root face,
    # 0.54 mm gap hidden, 3.06 mm deep, 58 deg, 640 points over 47 mm, seen straight down at
    # 110 mm; 1.35 % of its profiles came back ok with the apex 0.1-2 mm wrong (short bevels
    # with outliers); now none, and 1.25 % are refused (short bevels whose predicted apex sigma
    # exceeds max_sigma, bevels with too few inliers after their foot and outliers are dropped)
    section = build_section("vgroove", {"depth": 0.00306, "angle": 1.0192722831646885,
                                        "gap": 0.00054, "root_face": 0.002})
    spec = SensorSpec(fov_width=0.047, standoff_min=0.08, standoff_max=0.14, n_points=640,
                      noise_sigma=2.2e-05, dropout_fraction=0.02, outlier_fraction=0.01,
                      camera_baseline=0.04)
    T = nominal_pose(0.11)
    profiles = simulate_profiles(np.repeat(T[None], 2000, 0), section, spec, np.random.default_rng(3))
    batch = extract_batch(profiles, "vgroove")
    error = np.abs(batch.values[:, :2] - true_features(T, section)[:2]).max(axis=1)
    assert batch.ok.mean() >= 0.98, set(batch.reason)
    assert not np.any(batch.ok & (error > 1e-4)), np.sort(error[batch.ok])[-5:]
