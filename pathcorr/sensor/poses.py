"""Sensor poses relative to a joint: the nominal measuring pose and random deviations."""

from __future__ import annotations

import numpy as np

from pathcorr.geometry import inverse, make_pose, rot_x, rot_y, rot_z


def nominal_pose(standoff: float, roll: float = 0.0) -> np.ndarray:
    """``T_sensor_feature`` (4, 4) of a sensor looking at the feature point from ``standoff``
    (m) along its optical axis, the laser plane across the seam.

    ``roll`` (rad) turns the sensor about the seam (feature x): 0 looks straight down the
    feature's -z (``R_feature_sensor = diag(1, -1, -1)``).
    """
    R_feature_sensor = rot_x(roll) @ np.diag([1.0, -1.0, -1.0])
    T_feature_sensor = make_pose(R_feature_sensor, R_feature_sensor @ [0.0, 0.0, -standoff])
    return inverse(T_feature_sensor)


def perturbed_poses(T_sensor_feature: np.ndarray, rng: np.random.Generator, n: int,
                    offset: float, tilt: float) -> np.ndarray:
    """``n`` poses (n, 4, 4) around a nominal ``T_sensor_feature``: the sensor moved by up to
    ``offset`` (m, uniform per axis) and turned by up to ``tilt`` (rad, uniform about each of
    its own axes), as robot and work-object deviations do."""
    T_feature_sensor = inverse(np.asarray(T_sensor_feature, dtype=float))
    out = np.empty((n, 4, 4))
    for i in range(n):
        a = rng.uniform(-tilt, tilt, 3)
        delta = make_pose(rot_x(a[0]) @ rot_y(a[1]) @ rot_z(a[2]), rng.uniform(-offset, offset, 3))
        out[i] = inverse(T_feature_sensor @ delta)
    return out
