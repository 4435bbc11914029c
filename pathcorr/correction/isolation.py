"""One point's failure costs that point: failed points, their reasons and the reported-pose gate.

A correction point can fail for a whole run without the run failing:

* its training failed (feature not found at the nominal or at too many moves, the robot
  could not reach its pose): the point is *untrained* and never measured;
* the robot could not reach it in the measurement run;
* its feature was not found in the run's profile (:class:`pathcorr.correction.pipeline.Features`);
* the pose the robot reported at its trigger is absurd (:func:`gate_offsets`);
* its measured feature change stands for a displacement far beyond the trained range
  (:func:`gate_range`): the linear model is not valid there, and a feature found that far
  from its nominal is as often the wrong edge (a sheet's end, another seam at the view's
  border) as the right one.

A failed point has no measurement (``Features.ok`` False, its values NaN); the joint estimate
fills it from its neighbours with its predicted sigma, and the report names it with its
reason. Every reason names the point, its feature and the program (:func:`point_failure`).

The reported-pose gate. The robot's displacement ``x - x0`` at the trigger (training frame)
is expected within what approximate positioning, the work object's placement and the
correction limits explain; a point whose displacement is larger than :data:`GATE_FACTOR`
times that is failed ("reported pose 1000000 mm from nominal"), because eq. 8 would turn it
into a correction of the same size. Per point, translation (m)::

    GATE_FACTOR * (zone + 3 |placement_sigma_t| + 3 |placement_sigma_r| |p_tcp|
                   + limits.translation + largest training step + absolute accuracy)

and rotation (rad) ``GATE_FACTOR * (3 |placement_sigma_r| + limits.rotation + largest
training step)``, with the measurement robot's limits and accuracy and ``p_tcp`` the
point's nominal TCP position in the work object.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from pathcorr.cell.model import Cell
from pathcorr.correction.pointwise import EXTRAPOLATION_LIMIT

GATE_FACTOR = 3.0
"""How many times the explainable displacement a reported pose may be off before it is absurd."""

PROGRAM = "measure"
"""The measurement program's name in the cell file (``[programs.measure]``)."""


def point_failure(cell: Cell, point: int, what: str) -> str:
    """The reason of a failed correction point: names the point, its feature and the program."""
    p = cell.measurement.points[point]
    return f"point {p.name!r} (feature {p.feature!r}, program {PROGRAM!r}): {what}"


def reported_gates(cell: Cell) -> tuple[np.ndarray, np.ndarray]:
    """Largest plausible translation (N,) m and rotation (N,) rad of ``x - x0`` (module docstring)."""
    robot = cell.measurement_robot
    sig = cell.workobject.placement_sigma
    sig_t, sig_r = float(np.linalg.norm(sig[:3])), float(np.linalg.norm(sig[3:]))
    gate_t, gate_r = [], []
    for p in cell.measurement.points:
        rot = np.array([d.startswith("r") for d in p.dofs])
        steps = np.asarray(p.steps, dtype=float)
        step_t = float(steps[~rot].max()) if np.any(~rot) else 0.0
        step_r = float(steps[rot].max()) if np.any(rot) else 0.0
        lever = float(np.linalg.norm(p.T_wobj_tcp[:3, 3]))
        gate_t.append(p.zone + 3 * sig_t + 3 * sig_r * lever + robot.limits.translation + step_t
                      + robot.accuracy.absolute)
        gate_r.append(3 * sig_r + robot.limits.rotation + step_r)
    return GATE_FACTOR * np.array(gate_t), GATE_FACTOR * np.array(gate_r)


def gate_offsets(cell: Cell, robot_offset: np.ndarray) -> dict[int, str]:
    """Points whose reported displacement ``robot_offset`` (N, 6; m, rad) is absurd, with reasons.

    A non-finite displacement is absurd too (the robot reported no usable pose).
    """
    gate_t, gate_r = reported_gates(cell)
    off = np.asarray(robot_offset, dtype=float)
    t, r = np.linalg.norm(off[:, :3], axis=1), np.linalg.norm(off[:, 3:], axis=1)
    out = {}
    for i in np.flatnonzero(~np.isfinite(t) | ~np.isfinite(r) | (t > gate_t) | (r > gate_r)):
        if not (np.isfinite(t[i]) and np.isfinite(r[i])):
            what = "reported pose is not finite"
        elif t[i] > gate_t[i]:
            what = f"reported pose {t[i] * 1e3:.0f} mm from nominal (gate {gate_t[i] * 1e3:.0f} mm)"
        else:
            what = (f"reported pose {np.degrees(r[i]):.1f} deg from nominal "
                    f"(gate {np.degrees(gate_r[i]):.1f} deg)")
        out[int(i)] = point_failure(cell, int(i), what)
    return out


def gate_range(cell: Cell, range_ratio: np.ndarray | None) -> dict[int, str]:
    """Points whose excursion ``range_ratio`` (N,; elemental steps,
    :func:`pathcorr.correction.pointwise.range_ratio`) is beyond
    :data:`~pathcorr.correction.pointwise.EXTRAPOLATION_LIMIT`, with reasons."""
    if range_ratio is None:
        return {}
    ratio = np.nan_to_num(np.asarray(range_ratio, dtype=float), nan=0.0)
    return {int(i): point_failure(cell, int(i), f"far beyond the trained range: {ratio[i]:.1f} elemental "
                                  f"steps (limit {EXTRAPOLATION_LIMIT:.0f}); train with larger steps")
            for i in np.flatnonzero(ratio > EXTRAPOLATION_LIMIT)}


def mark_failed(features, reasons: Mapping[int, str]):
    """``features`` (:class:`pathcorr.correction.pipeline.Features`) with the points in
    ``reasons`` failed: ``ok`` False, values NaN, the reason given (it replaces the feature
    extraction's: a point failed before its profile was taken has no profile worth a reason)."""
    if not reasons:
        return features
    values, ok, reason = features.values.copy(), features.ok.copy(), list(features.reason)
    for i, why in reasons.items():
        values[i], ok[i], reason[i] = np.nan, False, why
    return type(features)(values, ok, tuple(reason), features.rms)
