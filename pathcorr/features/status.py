"""Quality-gate status codes of the compiled kernels and their human-readable reasons.

A kernel returns a status code and one number of detail per profile; :func:`reason` turns
them into the ``Feature.reason`` text ("" when the feature was found).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

OK = 0
TOO_FEW_POINTS = 1
NO_SURFACE = 2
NO_HEIGHT = 3
NO_ANGLE = 4
NO_GROOVE = 5
BAD_RESIDUAL = 6
FEW_INLIERS = 7
OUT_OF_RANGE = 8
NO_INTERSECTION = 9
ROOT_GAP = 10
NOT_CONCAVE = 11
AMBIGUOUS_ROLE = 12
WRONG_SIDE = 13
CORNER_HIDDEN = 14
BAD_SIGMA = 15
BAD_ANGLE_SIGMA = 16
BEVEL_HIDDEN = 17
NOISE_MISMATCH = 18


def reason(code: int, detail: float, params: Mapping[str, float]) -> str:
    """The reason text for a kernel status ``code`` with its ``detail`` value."""
    if code == OK:
        return ""
    if code == TOO_FEW_POINTS:
        return f"too few points: {detail:.0f} valid, need >= {params['min_points']:.0f}"
    if code == NO_SURFACE:
        return (f"no edge in the field of view: a surface has only {detail:.0f} inlier points,"
                f" need >= {params['min_seg_points']:.0f}")
    if code == NO_HEIGHT:
        return (f"no edge in the field of view: step height {detail * 1e3:.3f} mm"
                f" < min_height {params['min_height'] * 1e3:.3f} mm")
    if code == NO_ANGLE:
        return (f"no edge in the field of view: surfaces meet at {math.degrees(detail):.2f} deg"
                f" < min_angle {math.degrees(params['min_angle']):.2f} deg")
    if code == NO_GROOVE:
        return (f"no groove in the field of view: no run of points deeper than min_depth"
                f" {params['min_depth'] * 1e3:.3f} mm (deepest run {detail:.0f} points)")
    if code == BAD_RESIDUAL:
        return (f"fit residual too large: rms {detail * 1e3:.4f} mm"
                f" > max_rms {params['max_rms'] * 1e3:.4f} mm")
    if code == FEW_INLIERS:
        return (f"fit residual too large: only {detail:.1%} of the points fit the model,"
                f" need >= {params['min_inlier_fraction']:.1%}")
    if code == OUT_OF_RANGE:
        return (f"feature outside the range: {detail * 1e3:.3f} mm beyond the measured points"
                f" (range_margin {params['range_margin'] * 1e3:.3f} mm)")
    if code == NO_INTERSECTION:
        return "no edge in the field of view: the fitted lines do not intersect"
    if code == ROOT_GAP:
        return (f"no edge in the field of view: the lines meet {detail * 1e3:.3f} mm from their"
                f" nearest points > max_gap {params['max_gap'] * 1e3:.3f} mm")
    if code == NOT_CONCAVE:
        return ("no edge in the field of view: the two surfaces do not form an inside corner seen"
                " from the sensor (each must rise towards the sensor from the root)")
    if code == AMBIGUOUS_ROLE:
        return (f"base and wall cannot be told apart: both are inclined about equally to the"
                f" sensor (differ by {math.degrees(detail):.1f} deg); give base_side (+1 / -1)")
    if code == WRONG_SIDE:
        return (f"no surface on the base side: the base plate should lie on the"
                f" {'+' if detail > 0 else '-'}y side of the root (base_side), the fitted lines do"
                f" not")
    if code == CORNER_HIDDEN:
        return (f"corner hidden: rays lost at the corner leave a worst-case pivot error of"
                f" {detail * 1e3:.3f} mm > max_hidden_error {params['max_hidden_error'] * 1e3:.3f} mm")
    if code == BAD_SIGMA:
        return (f"feature point too uncertain: predicted sigma {detail * 1e3:.4f} mm"
                f" > max_sigma {params['max_sigma'] * 1e3:.4f} mm")
    if code == BAD_ANGLE_SIGMA:
        return (f"angle too uncertain: predicted sigma {math.degrees(detail):.3f} deg"
                f" > max_angle_sigma {math.degrees(params['max_angle_sigma']):.3f} deg")
    if code == BEVEL_HIDDEN:
        if detail < 0.0:
            return "bevel hidden: the groove shows one straight surface, not two bevels"
        if math.isinf(detail):
            return ("bevel hidden: a bevel's line does not meet its plate top at the top's edge (the"
                    " surface next to the top is a root face or the backing)")
        return (f"bevel hidden: {detail * 1e3:.3f} mm lost between a plate top's edge and its bevel"
                f" > max_bevel_gap {params['max_bevel_gap'] * 1e3:.3f} mm (over more than 3 rays, or"
                f" farther than the surfaces' spacing allows)")
    if code == NOISE_MISMATCH:
        return (f"fit residual too large: one surface's robust noise, in range terms, is {detail:.1f}"
                f" times the other's (> 3): a third surface among its points")
    return f"unknown status {code}"
