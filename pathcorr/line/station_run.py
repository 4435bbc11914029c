"""One work object at one downstream station: its estimate and tables from its re-finds.

The one computation that the simulated line job (:mod:`pathcorr.simulation.line_job`) and the
line server (:mod:`pathcorr.interface.line_hub`) both run, so that what a station's robots
receive over the wire is what the in-process job computes: the measurement run's estimate
carried to the station (:func:`estimation.line_shape.carry_shape`, the shape change
accumulated since the measurement), the station's estimate from its re-finds
(:func:`estimation.line.estimate_station`), and the planner's tables of the station's
programs (limits, reach, the safety rule), refused as a whole when the station stops on
unseen DOFs (``on_unobservable = "stop"``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from estimation.line import LineSettings, RefindSet, StationEstimate, estimate_station
from estimation.line_shape import CarriedShape, carry_shape
from pathcorr.correction.pipeline import RunResult, refused
from pathcorr.line.model import Line, Station
from planner.distribute import CellPlan, distribute


def carried(line: Line, station: Station, measurement: RunResult) -> CarriedShape:
    """The measurement run's shape as it arrives at ``station`` (the changes on the way added)."""
    k = line.stations.index(station)
    return carry_shape(measurement.estimate, line.accumulated_deformation(k), line.deformation_length)


def upstream_refusal(measurement: RunResult) -> str:
    """Why the measurement run's shape must not be carried ("" when it may): the run was refused
    by the consistency check (``on_mismatch = "refuse"``)."""
    c = measurement.consistency
    return f"the measurement run was refused ({c.message})" if c is not None and c.action == "refuse" else ""


def solve_station(station: Station, shape: CarriedShape, refinds: RefindSet, z: np.ndarray, plan: CellPlan,
                  settings: LineSettings | None = None) -> tuple[StationEstimate, dict]:
    """The station's estimate and the tables of every program of ``plan`` from the re-finds ``z``.

    ``z`` (m, 3) m: each re-find's values along its rows (NaN: not found). Tables are all
    rejected when the station stops (unseen DOFs with ``on_unobservable = "stop"``; the
    estimate's ``reason`` says which).
    """
    settings = replace(settings or LineSettings(), stop_on_unobservable=station.on_unobservable == "stop")
    est = estimate_station(shape, refinds, z, station.placement_sigma, settings)
    tables = distribute(plan, est)
    return est, refused(tables) if est.stopped else tables
