"""Extraction parameters: names, defaults (SI) and their slots in the kernels' array.

Common to every kind:

``min_points``
    fewest valid points a profile must have.
``max_rms`` (m)
    largest rms residual of the inliers to their lines.
``sigma_min`` (m)
    floor of the robust noise scale (keeps noise-free profiles well defined).
``tukey_c``
    Tukey biweight cut-off in robust scales; points beyond it are outliers.
``n_iter``
    reweighting rounds of the robust segmentation.
``range_margin`` (m)
    how far the feature may lie outside the bounding box of the measured points.
``min_seg_points``
    fewest inliers every fitted surface needs.
``min_inlier_fraction``
    fewest inliers, as a fraction of the valid points.
``max_sigma`` (m)
    largest predicted rms error of the feature point (``Feature.sigma``).
``max_angle_sigma`` (rad)
    largest predicted standard deviation of the angle (``Feature.angle_sigma``).

Per kind: ``step`` / ``lap``: ``min_height`` (m) smallest step between upper and base
surface, ``max_hidden_error`` (m) largest worst-case pivot error of a hidden corner (it may
lie anywhere from the last upper sample to where the first base sample's ray, or its sight
line to the camera, crosses the upper line; the pivot is half a spacing into that interval;
larger: ``ok=False``), ``camera_y`` (m)
the camera's position in the laser plane, ``(camera_y, 0)`` in the sensor frame.
``fillet``: ``min_angle`` (rad) smallest angle between base and wall,
``base_side`` (+1 / -1: the base plate lies on the +y / -y side of the root in the profile;
0: the surface closer to perpendicular to the sensor's z axis), ``max_gap`` (m) largest
distance from the root to the nearest inlier of either line. ``vgroove``: ``min_depth``
(m) smallest depth of the groove below the plate tops, ``min_angle`` (rad) smallest angle
between the bevels, ``max_bevel_gap`` (m) largest distance between a plate top's edge point
and its bevel's first point, or between consecutive points of a bevel, unless at most 3 rays
were lost there and the distance fits the surfaces' own distance per ray (more: the bevel may
be hidden and the surface next to the top a root face or the backing, ``ok=False``; or the
bevel ends there).
"""

from __future__ import annotations

import math

P_MIN_POINTS = 0
P_MAX_RMS = 1
P_SIGMA_MIN = 2
P_TUKEY_C = 3
P_N_ITER = 4
P_RANGE_MARGIN = 5
P_MIN_SEG = 6
P_MIN_INLIER_FRACTION = 7
P_MAX_SIGMA = 8
P_MAX_ANGLE_SIGMA = 9
P_KIND_A = 10
P_KIND_B = 11
P_KIND_C = 12
N_PARAMS = 13

COMMON: dict[str, float] = {
    "min_points": 20.0,
    "max_rms": 1e-4,
    "sigma_min": 1e-7,
    "tukey_c": 4.685,
    "n_iter": 2.0,
    "range_margin": 0.002,
    "min_seg_points": 5.0,
    "min_inlier_fraction": 0.5,
    "max_sigma": 2e-5,
    "max_angle_sigma": math.radians(0.1),
}
"""Defaults shared by every kind, in slot order 0..9."""

PER_KIND: dict[str, dict[str, float]] = {
    "step": {"min_height": 3e-4, "max_hidden_error": 1e-4, "camera_y": 0.035},
    "lap": {"min_height": 3e-4, "max_hidden_error": 1e-4, "camera_y": 0.035},
    "fillet": {"min_angle": math.radians(15.0), "base_side": 0.0, "max_gap": 0.002},
    "vgroove": {"min_depth": 5e-4, "min_angle": math.radians(15.0), "max_bevel_gap": 3e-4},
}
"""Kind-specific defaults, in slot order from :data:`P_KIND_A`."""

INTEGER_PARAMS = frozenset({"min_points", "n_iter", "min_seg_points", "base_side"})
