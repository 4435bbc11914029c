"""The true world of a line: per station the placement, the shape changed on the way, robots.

* Station 0 (the measurement station) is the cell's world (:func:`pathcorr.simulation.truth.draw_truth`'s
  model): placement from the cell's ``placement_sigma``, the OU production deviations.
* Each later station: a new placement drawn from its fixture's ``placement_sigma``
  (independent of the previous ones), and the deviations of the station before plus an OU
  field of 1-sigma ``deformation_sigma`` and correlation length ``deformation_length``.
* Robots: each station has its own physical robots (the cell's models, own kinematic errors);
  the measuring robot is the measurement station's everywhere (a full re-measurement at a
  station uses an identically trained sensor robot).
* Re-finds: the true feature point's displacement along each row plus N(0, noise^2); a
  failure (probability ``refind_fail``) gives NaN, an outlier (``refind_outlier``) a gross
  error of ``outlier_range`` with a random sign along its rows.

Deviations are sampled at every position of interest: correction points, application path
points and the re-find points of all stations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pathcorr.line.model import Line, Station
from pathcorr.line.refinds import refind_set
from pathcorr.simulation.truth import Truth, draw_robots, ou_samples, positions_of_interest


@dataclass(frozen=True)
class LineTruth:
    """One work object's truth along the line: ``stations[k]`` the world at station ``k``."""

    stations: tuple[Truth, ...]


def line_positions(line: Line) -> dict[str, np.ndarray]:
    """Sorted unique arclengths (k,) per feature: the cell's positions and every re-find's."""
    pos = {k: list(v) for k, v in positions_of_interest(line.cell).items()}
    for s in line.stations:
        for r in s.refinds:
            pos[r.feature].append(r.at)
    return {k: np.unique(np.round(np.array(v, dtype=float), 12)) for k, v in pos.items()}


def line_robots(line: Line, rng: np.random.Generator, measuring=None) -> tuple[dict, ...]:
    """True robots per station; the measuring robot shared: ``measuring`` (the one the
    points were trained with) or the first station's draw."""
    out = [draw_robots(line.cell, rng) for _ in line.stations]
    meas = line.cell.sensor.robot
    for robots in out:
        robots[meas] = out[0][meas] if measuring is None else measuring
    return tuple(out)


def draw_line_truth(line: Line, rng: np.random.Generator, robots: tuple[dict, ...]) -> LineTruth:
    """Draw one work object's world at every station of ``line``."""
    cell = line.cell
    wobj = cell.workobject
    positions = line_positions(line)
    deviations = {name: ou_samples(pos, wobj.production_sigma, wobj.correlation_length, rng)
                  for name, pos in positions.items()}
    truths = [Truth(wobj.placement_sigma * rng.standard_normal(6), positions, deviations, robots[0])]
    for k, station in enumerate(line.stations[1:], start=1):
        deviations = {name: dev + ou_samples(positions[name], station.deformation_sigma,
                                             line.deformation_length, rng)
                      for name, dev in deviations.items()}
        truths.append(Truth(station.placement_sigma * rng.standard_normal(6), positions, deviations,
                            robots[k]))
    return LineTruth(tuple(truths))


def refind_values(line: Line, station: Station, truth: Truth, rng: np.random.Generator) -> np.ndarray:
    """Simulated re-find values (m, 3) m along each re-find's rows (unused rows NaN)."""
    rs = refind_set(line.cell, station)
    sim = line.simulation
    z = np.full((len(rs.names), 3), np.nan)
    for j, r in enumerate(station.refinds):
        T_nom = line.cell.workobject.feature(r.feature).frame_at(r.at)
        true_point = truth.T_wobj_feature(T_nom, truth.deviation(r.feature, r.at))[:3, 3]
        k = rs.n_rows[j]
        value = rs.axes[j, :k] @ (true_point - T_nom[:3, 3]) + r.noise * rng.standard_normal(k)
        draw = rng.random()
        if draw < sim.refind_fail:
            continue
        if draw < sim.refind_fail + sim.refind_outlier:
            value = value + rng.choice([-1.0, 1.0]) * rng.uniform(*sim.outlier_range)
        z[j, :k] = value
    return z
