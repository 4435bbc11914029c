"""The simulated measurement robot driving a station in-process, as the robot interface would.

Training: every correction point in program order, the nominal then the elemental moves
of :func:`pathcorr.correction.training.training_offsets`. Measurement run: every point with the pose
the controller reports at its trigger (the fly-by plan of the simulated sensor's world).
A point the robot cannot reach, or whose training fails, fails alone
(:meth:`Station.training_failed`, :meth:`Station.point_failed`); the others go on.
"""

from __future__ import annotations

from dataclasses import replace

from pathcorr.cell.model import Cell
from pathcorr.correction.pipeline import RunResult
from pathcorr.correction.station import Station
from pathcorr.correction.training import training_offsets
from pathcorr.errors import KinematicsError, TrainingError
from pathcorr.simulation.runs import plan_measurement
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


def measure_located(station: Station, sensor: SimulatedSensor, workobject: str) -> RunResult:
    """The pre-locating design: a first run as :func:`measure`, then the run that counts with
    every correction point's pose moved by the first run's work-object pose correction
    (``T @ T_wobj_tcp``, as a robot shifts its program's frame), so that the features stand
    near their trained relation to the sensor even where the placement moved them out of the
    view of the taught poses. Eq. 8's ``P (x - x0)`` carries the shift: the robot reports where
    it was. Returns the second run's result (the first is kept in the station's runs too)."""
    located = measure(station, sensor, f"{workobject}/locate").estimate.T
    cell = sensor.cell
    points = tuple(replace(p, T_wobj_tcp=located @ p.T_wobj_tcp) for p in cell.measurement.points)
    shifted = replace(cell, measurement=replace(cell.measurement, points=points))
    nominal_plan = sensor.plan
    sensor.plan = plan_measurement(shifted)
    try:
        return measure(station, sensor, workobject)
    finally:
        sensor.plan = nominal_plan
