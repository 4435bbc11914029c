"""A simulated line's world per work object, drawn from the seed and the work-object id alone.

The line server's sensor (the measurement station's profiles), the simulated robots of every
station (their re-find values, the truth they score against) and the in-process reference job
run in different processes and in any order; they agree because each work object's world
comes from ``(seed, work-object id)`` only, never from a shared random stream:

* the truth at every station (:func:`pathcorr.simulation.line_truth.draw_line_truth`: the
  placements, the shape changed on the way, each station's robots drawn again per work
  object, the measuring robot the trained one);
* each downstream station's re-find values (its own stream per station: noise, failures,
  outliers as the line file says).

:class:`LineSensor` is the server side: the simulated sensor of the measurement station
(:class:`pathcorr.simulation.sensor_source.SimulatedSensor`, training and runs as ``pathcorr
run``) whose world is switched to the work object a run begins for.
"""

from __future__ import annotations

import zlib
from collections import OrderedDict

import numpy as np

from pathcorr.cell.model import Cell
from pathcorr.line.model import Line, Station
from pathcorr.simulation.line_truth import LineTruth, draw_line_truth, line_robots, refind_values
from pathcorr.simulation.sensor_source import SimulatedSensor

CACHED = 16
"""Work objects whose truth a world keeps (a truth is recomputed when asked for again later)."""


class LineWorld:
    """The true world of each work object of a simulated line (``seed``: the line job's).

    ``measuring``: the measuring robot's truth, the one the correction points were trained
    with (``SimulatedSensor(cell, seed).truth.robots[sensor robot]``; drawn from the seed
    when None).
    """

    def __init__(self, line: Line, seed: int | None = None, measuring=None) -> None:
        self.line = line
        self.seed = line.simulation.seed if seed is None else seed
        cell = line.cell
        if measuring is None:
            measuring = SimulatedSensor(cell, self.seed).truth.robots[cell.sensor.robot]
        self.measuring = measuring
        self._truths: OrderedDict[str, LineTruth] = OrderedDict()

    def _rng(self, workobject: str, stream: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, 18, zlib.crc32(workobject.encode()), stream])

    def truth(self, workobject: str) -> LineTruth:
        """The work object's world at every station (placements, deviations, robots)."""
        if workobject not in self._truths:
            rng = self._rng(workobject, 0)
            self._truths[workobject] = draw_line_truth(self.line, rng,
                                                       line_robots(self.line, rng, self.measuring))
            while len(self._truths) > CACHED:
                self._truths.popitem(last=False)
        return self._truths[workobject]

    def refinds(self, station: Station, workobject: str) -> np.ndarray:
        """(m, 3) m the station's re-find values for the work object (NaN: not found)."""
        k = self.line.stations.index(station)
        return refind_values(self.line, station, self.truth(workobject).stations[k], self._rng(workobject, k))


class LineSensor(SimulatedSensor):
    """The measurement station's simulated sensor on a line: a run's profiles come from the
    world of the work object of the run (:meth:`begin`); training as :class:`SimulatedSensor`."""

    def __init__(self, line: Line, seed: int | None = None) -> None:
        cell: Cell = line.cell
        super().__init__(cell, line.simulation.seed if seed is None else seed)
        self.world = LineWorld(line, line.simulation.seed if seed is None else seed,
                               self.truth.robots[cell.sensor.robot])

    def begin(self, workobject: str) -> None:
        """The next run's work object: its world at the measurement station."""
        self.truth = self.world.truth(workobject).stations[0]
