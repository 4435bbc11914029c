"""The simulated measurement robot driving a station in-process, as the robot interface would.

Training: every correction point in program order, the nominal then the elemental moves
of :func:`pathcorr.correction.training.training_offsets`. Measurement run: every point with the pose
the controller reports at its trigger (the fly-by plan of the simulated sensor's world).
A point the robot cannot reach, or whose training fails, fails alone
(:meth:`Station.training_failed`, :meth:`Station.point_failed`); the others go on.
"""

from __future__ import annotations

from pathcorr.cell.model import Cell
from pathcorr.correction.pipeline import RunResult
from pathcorr.correction.station import Station
from pathcorr.correction.training import training_offsets
from pathcorr.errors import KinematicsError, TrainingError
from pathcorr.simulation.sensor_source import SimulatedSensor


def train_station(cell: Cell, sensor: SimulatedSensor) -> Station:
    """A station with every correction point trained from ``sensor`` (program order)."""
    station = Station(cell, sensor)
    for i, p in enumerate(cell.measurement.points):
        station.train_begin(i, sensor.plan.configurations[i])
        try:
            for offset in training_offsets(p.dofs, dict(zip(p.dofs, p.steps, strict=True))):
                station.measure_at(offset)
        except KinematicsError as exc:  # the robot cannot reach the point's pose: untrained
            station.training_failed(i, exc)
            continue
        try:
            station.train_end()
        except TrainingError:
            pass  # the station recorded the point as untrained, with its reason
    return station


def measure(station: Station, sensor: SimulatedSensor, workobject: str) -> RunResult:
    """One measurement run of the station's cell through the station, as a robot would."""
    station.run_begin(workobject)
    unreachable = sensor.plan.unreachable or ("",) * len(sensor.plan.reported)
    for i, (T, why) in enumerate(zip(sensor.plan.reported, unreachable, strict=True)):
        if i in station.untrained:
            continue  # never trained: the robot skips it
        if why:
            station.point_failed(i, why)
        else:
            station.measure_point(i, T, trigger=i + 1, configuration=sensor.plan.configurations[i])
    return station.run_end()
