"""Do the work object's tolerances stay within what the sensor sees and the training spans?

A measurement run visits every correction point at its taught pose; the work object's
placement and production deviations move each feature against that pose. At 3 sigma of
those deviations (placement translation, placement rotation times the feature's lever arm
from the work-object origin, production) a feature should stay

* inside the sensor's view: across the laser line within half the fan's width, along the
  optical axis within half the measuring range (the nominal pose stands at its middle).
  A point beyond it loses its feature in some runs, and the runs that lose it are exactly
  those whose correction there is large: the estimate's fill of such points is biased
  (missing not at random) and its sigma too small;
* inside the trained range: within :data:`~pathcorr.correction.pointwise.EXTRAPOLATION_LIMIT`
  training steps per trained translation, beyond which the point is failed ("far beyond
  the trained range").

:func:`span_doubts` lists the worst point of each kind of excess as a warning of
``pathcorr cell check`` (``--strict``: an error), naming the field to change and what
would reach it. Pure: a :class:`Cell` in, doubts out (frames and units as in
:mod:`pathcorr.cell.model`: m, rad).
"""

from __future__ import annotations

import numpy as np

from pathcorr.cell.model import Cell
from pathcorr.cell.plausibility import Doubt
from pathcorr.correction.pointwise import EXTRAPOLATION_LIMIT
from pathcorr.geometry import dof_indices, inverse

SIGMAS = 3.0
"""How far into the tolerances a run is expected to go (1-sigma multiples)."""


def displacement_covariance(cell: Cell) -> np.ndarray:
    """Covariance (N, 3, 3) of each correction point's feature displacement, wobj axes (m^2):
    placement translation + rotation about the work-object origin (lever arm: the feature
    point) + production, each axis independent as the cell's sigmas say."""
    wobj = cell.workobject
    p = np.array([q.T_wobj_feature[:3, 3] for q in cell.measurement.points])
    skew = np.zeros((len(p), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -p[:, 2], p[:, 1], -p[:, 0]
    skew -= np.transpose(skew, (0, 2, 1))
    rot = np.einsum("nij,j,nkj->nik", skew, wobj.placement_sigma[3:] ** 2, skew)
    return np.diag(wobj.placement_sigma[:3] ** 2 + wobj.production_sigma[:3] ** 2) + rot


def span_doubts(cell: Cell) -> tuple[Doubt, ...]:
    """The worst point beyond the sensor's view and beyond the trained range, if any (module doc)."""
    cov = displacement_covariance(cell)
    points = cell.measurement.points
    spec = cell.sensor.spec
    half = np.array([spec.fov_width / 2.0, (spec.standoff_max - spec.standoff_min) / 2.0])
    view, steps = [], []
    for i, q in enumerate(points):
        R_sensor_wobj = inverse(q.T_wobj_tcp @ inverse(cell.sensor.T_sensor_tcp))[:3, :3]
        C = R_sensor_wobj @ cov[i] @ R_sensor_wobj.T
        view.append(SIGMAS * np.sqrt(np.diag(C)[1:]) / half)  # sensor y (laser line), z (optical axis)
        Ct = q.R_wobj_train.T @ cov[i] @ q.R_wobj_train
        idx = [k for k in dof_indices(q.dofs) if k < 3]
        step = {k: s for k, s in zip(dof_indices(q.dofs), q.steps, strict=True)}
        steps.append(max((SIGMAS * np.sqrt(Ct[k, k]) / step[k] for k in idx), default=0.0))
    view, steps = np.array(view), np.array(steps)
    out = []
    beyond = np.flatnonzero(view.max(axis=1) > 1.0)
    if beyond.size:
        w = int(beyond[np.argmax(view[beyond].max(axis=1))])
        axis = int(np.argmax(view[w]))
        what = ("across the laser line", "along the optical axis")[axis]
        limit = ("half the view", "half the measuring range")[axis]
        out.append(Doubt("workobject.placement_sigma_mm / placement_sigma_deg / production_sigma_mm",
                         f"at {SIGMAS:g} sigma the work object's tolerances move point {points[w].name!r} "
                         f"{view[w, axis] * half[axis] * 1e3:.1f} mm {what}, beyond {limit} of the sensor "
                         f"({half[axis] * 1e3:.1f} mm); {beyond.size} of {len(points)} points: in some runs "
                         "they lose their feature, and the fill of such points is biased. Tighten the "
                         "fixture, widen the view, or locate the work object first (a second pass)"))
    far = np.flatnonzero(steps > EXTRAPOLATION_LIMIT)
    if far.size:
        w = int(far[np.argmax(steps[far])])
        out.append(Doubt(f"programs.measure: step_mm of point {points[w].name!r}",
                         f"at {SIGMAS:g} sigma the work object's tolerances need {steps[w]:.1f} training "
                         f"steps at point {points[w].name!r}, beyond the {EXTRAPOLATION_LIMIT:g} the "
                         f"estimate uses ({far.size} of {len(points)} points): train with larger steps"))
    return tuple(out)
