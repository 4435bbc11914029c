"""The simulator as a sensor source for the station (:class:`pathcorr.correction.station.SensorSource`)."""

from __future__ import annotations

import numpy as np

from pathcorr.cell.model import Cell
from pathcorr.simulation.runs import plan_measurement, simulate_measurement_run, training_measure
from pathcorr.simulation.truth import draw_truth


class SimulatedSensor:
    """The simulator as a sensor: the same world, randomness and order as ``pathcorr run``.

    Seeded like :func:`pathcorr.simulation.job.run_job`, a robot that trains the points in program
    order and then performs one measurement run receives the very same profiles. The
    simulated robot moves as the cell's measurement program says, so the run's profiles
    are those of that motion.
    """

    def __init__(self, cell: Cell, seed: int | None = None, mode: str = "flyby") -> None:
        self.cell = cell
        self.rng = np.random.default_rng(cell.simulation.seed if seed is None else seed)
        self.truth = draw_truth(cell, self.rng)
        self._measure: dict[int, object] = {}
        self.plan = plan_measurement(cell, mode)

    def training_profile(self, point: int, offset: np.ndarray) -> np.ndarray:
        if point not in self._measure:
            self._measure[point] = training_measure(self.cell, self.truth, point, self.rng,
                                                    self.plan.configurations[point], self.plan.q[point])
        return self._measure[point](offset)

    def run_profiles(self, triggers: np.ndarray) -> np.ndarray:
        raw, _ = simulate_measurement_run(self.cell, self.truth, self.rng, plan=self.plan)
        return raw.profiles
