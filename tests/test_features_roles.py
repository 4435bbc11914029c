"""The cell supplies what a profile cannot: the fillet's base side, the camera's position."""

import numpy as np

from pathcorr.correction.pipeline import extraction_params
from pathcorr.features import extract_batch
from pathcorr.geometry import inverse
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
