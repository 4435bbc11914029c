"""The frozen, validated line: stations in order, each with its programs and re-finds (SI units).

A line is built on one cell (:class:`pathcorr.cell.model.Cell`): the cell is the
measurement station (its sensor robot runs the measurement program there), its work object
and features are the ones carried down the line, and its application programs and robot
models are what the stations run. Each station is its own set of physical robots of those
models, with the work object placed by that station's fixture (nominal placement relative
to the station's robots as in the cell; the error of each clamping is ``placement_sigma``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pathcorr.cell.model import Cell
from pathcorr.errors import CellError

REFIND_KINDS = ("touch", "laser", "point")
"""Re-find measurement kinds: a 1-D touch search along a direction, a laser feature (the
feature point across the seam and along the surface normal: 2 rows), a 3-D point."""

ON_UNOBSERVABLE = ("prior", "stop")
"""What a station does with pose DOFs its re-finds cannot see: take them from the fixture's
prior with its sigma (named and flagged), or stop (no tables)."""

REFIND_ROWS = {"touch": 1, "laser": 2, "point": 3}
"""Measurement rows of one re-find of each kind."""


@dataclass(frozen=True)
class Refind:
    """One re-find measurement at a station.

    Attributes:
        name: its name (unique in the station).
        kind: one of :data:`REFIND_KINDS`.
        feature: the feature it finds; ``at`` (m) the arclength of the feature point.
        robot: the station robot that takes it.
        noise: 1-sigma (m) of each of its rows (the robot's local accuracy included).
        direction: (3,) unit search direction, work-object axes (touch only; zeros otherwise).
    """

    name: str
    kind: str
    feature: str
    at: float
    robot: str
    noise: float
    direction: np.ndarray


@dataclass(frozen=True)
class Station:
    """One station of the line.

    Attributes:
        name: the station's name.
        programs: names of the cell's application programs run here.
        measures: the cell's measurement program runs here (the first station only).
        placement_sigma: (6,) [m, rad] 1-sigma of the fixture's placement error (the prior
            of the station's pose); the measurement station uses the cell's.
        deformation_sigma: (6,) [m, rad] 1-sigma of the shape change since the previous
            station (clamping, processes), an OU field along each feature.
        on_unobservable: one of :data:`ON_UNOBSERVABLE`.
        refinds: the station's re-find measurements.
    """

    name: str
    programs: tuple[str, ...]
    measures: bool
    placement_sigma: np.ndarray
    deformation_sigma: np.ndarray
    on_unobservable: str
    refinds: tuple[Refind, ...]

    def refind(self, name: str) -> Refind:
        """The re-find called ``name``; :class:`CellError` lists the valid names otherwise."""
        for r in self.refinds:
            if r.name == name:
                return r
        raise CellError(f"station {self.name!r}: no re-find {name!r}; valid: "
                        f"{', '.join(r.name for r in self.refinds) or 'none'}")


@dataclass(frozen=True)
class LineSimulation:
    """Simulation truths of the line: re-find failures and gross outliers.

    ``refind_fail``: probability that a re-find finds nothing; ``refind_outlier``:
    probability that it is wrong by a gross error of ``outlier_range`` (m, uniform).
    """

    seed: int
    refind_fail: float = 0.0
    refind_outlier: float = 0.0
    outlier_range: tuple[float, float] = (2e-3, 5e-3)


@dataclass(frozen=True)
class Line:
    """A line: its cell, stations in order (the first one measures), its simulation truths."""

    name: str
    description: str
    source: str
    cell: Cell
    stations: tuple[Station, ...]
    deformation_length: float
    simulation: LineSimulation

    def station(self, name: str) -> Station:
        """The station called ``name``; :class:`CellError` lists the valid names otherwise."""
        for s in self.stations:
            if s.name == name:
                return s
        raise CellError(f"line {self.name!r}: no station {name!r}; valid: "
                        f"{', '.join(s.name for s in self.stations)}")

    @property
    def downstream(self) -> tuple[Station, ...]:
        """The stations after the measurement station."""
        return self.stations[1:]

    def station_robots(self, station: Station) -> tuple[str, ...]:
        """Robot names (cell models) of ``station``'s programs, in program order, unique."""
        names = [next(p.robot for p in self.cell.applications if p.name == prog)
                 for prog in station.programs]
        return tuple(dict.fromkeys(names))

    def accumulated_deformation(self, index: int) -> np.ndarray:
        """(6,) 1-sigma of the shape change from the measurement to station ``index``
        (independent changes add their variances)."""
        var = sum(s.deformation_sigma**2 for s in self.stations[1:index + 1])
        return np.sqrt(np.asarray(var, dtype=float) + np.zeros(6))
