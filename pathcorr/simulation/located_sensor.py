"""The simulated world of a measurement robot that pre-locates the work object over the interface.

A robot under ``pathcorr robot-sim --located`` measures ``<wo>/locate`` at the taught poses,
asks for its LOCATION (:mod:`pathcorr.interface.location`) and measures ``<wo>`` with its
measurement program's frame shifted by it. A real sensor sees wherever the robot went; the
simulator's sensor has to be told where the robot moves: :class:`LocatingSensor` hears of every
new run (the hub calls :meth:`LocatingSensor.run_begin`) and, for a run ``<wo>`` whose
``<wo>/locate`` run is finished with a usable location, moves its world the way that robot
moves (the same LOCATION, float32 as on the wire). Every other run is at the taught poses, so
a robot that never sends ``/locate`` runs sees exactly :class:`SimulatedSensor`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pathcorr.cell.model import Cell
from pathcorr.interface import messages as m
from pathcorr.interface.location import location_of, shift_pose, usable
from pathcorr.simulation.runs import MeasurementPlan, plan_measurement
from pathcorr.simulation.sensor_source import SimulatedSensor

LOCATE_SUFFIX = "/locate"
"""A located work object ``wo`` is first measured as ``wo + LOCATE_SUFFIX``."""


def shifted_plan(cell: Cell, T_shift: np.ndarray, mode: str = "flyby") -> MeasurementPlan:
    """The measurement program's motion with every taught pose moved to ``T_shift @ T_wobj_tcp``
    (``T_shift`` (4, 4), work-object frame, m): the program's frame shifted by it."""
    points = tuple(replace(p, T_wobj_tcp=T_shift @ p.T_wobj_tcp) for p in cell.measurement.points)
    return plan_measurement(replace(cell, measurement=replace(cell.measurement, points=points)), mode)


def wire_location(loc: m.Location) -> m.Location:
    """``loc`` as the robot receives it: every value rounded to float32."""
    f32 = lambda v: tuple(float(x) for x in np.float32(v))  # noqa: E731
    return replace(loc, shift_mm_deg=f32(loc.shift_mm_deg), sigma_mm_deg=f32(loc.sigma_mm_deg))


class LocatingSensor(SimulatedSensor):
    """:class:`SimulatedSensor` whose world follows a pre-locating robot (module docstring)."""

    def __init__(self, cell: Cell, seed: int | None = None, mode: str = "flyby") -> None:
        super().__init__(cell, seed, mode)
        self.mode = mode
        self.taught_plan = self.plan
        self.location: m.Location | None = None
        """The LOCATION the current run is shifted by (None: at the taught poses)."""

    def run_begin(self, workobject: str, station) -> None:
        """A new run of ``workobject`` at ``station``: where the robot will move for it."""
        self.plan, self.location = self.taught_plan, None
        if workobject.endswith(LOCATE_SUFFIX):
            return
        run = station.finished_run(workobject + LOCATE_SUFFIX)
        if run is None:
            return
        loc = wire_location(location_of(run))
        if usable(loc):
            self.plan, self.location = shifted_plan(self.cell, shift_pose(loc), self.mode), loc

    def training_profile(self, point: int, offset: np.ndarray) -> np.ndarray:
        """Trainings are at the taught poses, also after a shifted run was dropped (ABORT)."""
        plan, self.plan = self.plan, self.taught_plan
        try:
            return super().training_profile(point, offset)
        finally:
            self.plan = plan

    def run_profiles(self, triggers: np.ndarray) -> np.ndarray:
        try:
            return super().run_profiles(triggers)
        finally:  # trainings and the next run start from the taught poses
            self.plan = self.taught_plan
