"""Plausibility of a valid cell: values that load but look like unit slips.

A cell file speaks mm and degrees; a value written in metres (``translation_mm = 0.005``
meant as 5 mm) loads, then makes a run reject every row or report a sigma far from the truth.
:func:`doubts` lists such values, each naming the file's field, the value in the file's units
and what it probably meant. They are warnings (``pathcorr cell check`` prints them; ``--strict``
turns them into errors), never silent changes. Pure: a :class:`Cell` in, doubts out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pathcorr.cell.model import Cell

LIMIT_RANGE_MM = (0.05, 100.0)
"""Correction limits outside this range (mm) look like a unit slip."""
ROTATION_RANGE_DEG = (0.01, 45.0)
"""Rotation limits outside this range (deg) look like a unit slip."""
SIGMA_FLOOR_MM = 1e-3
"""Placement or production 1-sigma below 1 um (but not 0) looks like metres written as mm."""
ORIGIN_MM = 10.0
"""A base or work object this close to the world origin (but not at it) ..."""
CELL_SPAN_MM = 500.0
"""... while the cell's robots and work object are this far apart looks like metres."""


@dataclass(frozen=True)
class Doubt:
    """A value that loads but looks wrong: ``field`` (path in the cell file) and why."""

    field: str
    message: str

    def __str__(self) -> str:
        return f"{self.field}: {self.message}"


def _mm(v: float) -> str:
    return f"{v * 1e3:.6g} mm"


def _robot_doubts(cell: Cell) -> list[Doubt]:
    out = []
    lo, hi = LIMIT_RANGE_MM
    for r in cell.robots:
        at = f"robots.{r.name}"
        t = r.limits.translation * 1e3
        if not lo <= t <= hi:
            out.append(Doubt(f"{at}.limits.translation_mm", f"{t:.6g} mm is outside the usual "
                             f"{lo:g}-{hi:g} mm of a correction limit (written in metres?)"))
        rot = float(np.degrees(r.limits.rotation))
        if not ROTATION_RANGE_DEG[0] <= rot <= ROTATION_RANGE_DEG[1]:
            out.append(Doubt(f"{at}.limits.rotation_deg", f"{rot:.6g} deg is outside the usual "
                             f"{ROTATION_RANGE_DEG[0]:g}-{ROTATION_RANGE_DEG[1]:g} deg (written in rad?)"))
        if r.process_tolerance < r.accuracy.repeatability:
            out.append(Doubt(f"{at}.process_tolerance_mm", f"{_mm(r.process_tolerance)} is below the "
                             f"robot's repeatability ({_mm(r.accuracy.repeatability)}): no correction "
                             "can meet it (written in metres?)"))
        for name in ("repeatability", "absolute"):
            v = getattr(r.accuracy, name)
            if v < 1e-6:
                out.append(Doubt(f"{at}.accuracy.{name}_mm", f"{_mm(v)} is below 1 um, finer than any "
                                 "industrial robot (written in metres?)"))
    return out


def _sigma_doubts(cell: Cell) -> list[Doubt]:
    out = []
    for name in ("placement_sigma", "production_sigma"):
        sigma = getattr(cell.workobject, name)[:3]
        small = (sigma > 0.0) & (sigma < SIGMA_FLOOR_MM * 1e-3)
        if np.any(small):
            values = ", ".join(f"{v * 1e3:.6g}" for v in sigma)
            out.append(Doubt(f"workobject.{name}_mm", f"[{values}] mm: below 1 um, no work object is "
                             "placed or made that well (written in metres?)"))
    return out


def _origin_doubts(cell: Cell) -> list[Doubt]:
    places = {f"robots.{r.name}.base.xyz_mm": r.T_world_base[:3, 3] for r in cell.robots}
    places["workobject.pose.xyz_mm"] = cell.workobject.T_world_wobj[:3, 3]
    points = np.array(list(places.values()))
    span = float(np.max(np.linalg.norm(points[:, None] - points[None], axis=-1)))
    if span < CELL_SPAN_MM * 1e-3:
        return []
    out = []
    for field, p in places.items():
        d = float(np.linalg.norm(p))
        if 0.0 < d < ORIGIN_MM * 1e-3:
            out.append(Doubt(field, f"{_mm(d)} from the world origin while the cell spans "
                                    f"{span:.3g} m (written in metres?)"))
    return out


def doubts(cell: Cell) -> tuple[Doubt, ...]:
    """Every value of ``cell`` that looks like a unit slip, in file order of the checks."""
    return (*_robot_doubts(cell), *_sigma_doubts(cell), *_origin_doubts(cell))
