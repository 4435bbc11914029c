"""The true world of a simulated cell: work-object placement, local deviations, true robots.

This module is the only place that knows the truth; the correction pipeline never reads it.

* Placement: ``T_world_wobj_true = T_world_wobj @ correction_pose(placement)`` with
  ``placement`` (6,) [m, rad] drawn from the cell's placement 1-sigma (or set by the cell).
* Local deviations: along each feature a stationary Ornstein-Uhlenbeck field (exponential
  covariance ``sigma^2 exp(-|s - s'| / L)``, per DOF, work-object axes) sampled jointly at
  every position of interest (correction points and application path points), so a point
  of an application program that coincides with a correction point gets the same value.
  A deviation ``d`` moves the feature frame by :func:`pathcorr.geometry.apply_correction`.
* Robots: each robot's true kinematics is its nominal model with kinematic parameter errors
  sized to its absolute-accuracy figure (:meth:`pathcorr.kinematics.robot.Robot.perturbed`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pathcorr.cell.model import Cell, CorrectionPoint, PathPoint, build_robot
from pathcorr.geometry import apply_correction, correction_between, correction_pose, inverse
from pathcorr.kinematics.robot import Robot


@dataclass(frozen=True)
class Truth:
    """One draw of the true world.

    ``placement`` (6,) is the work object's pose error (correction in the wobj frame);
    ``deviations[feature]`` is a function's samples: ``positions[feature]`` (k,) m along the
    feature and the local deviation there (k, 6); ``robots`` maps names to true models.
    """

    placement: np.ndarray
    positions: dict[str, np.ndarray]
    deviations: dict[str, np.ndarray]
    robots: dict[str, Robot]

    @property
    def T_wobjnom_wobj(self) -> np.ndarray:
        """True work-object frame in the nominal one (4, 4)."""
        return correction_pose(self.placement)

    def deviation(self, feature: str, at: float) -> np.ndarray:
        """The local deviation (6,) of ``feature`` at arclength ``at`` (a sampled position)."""
        pos = self.positions[feature]
        i = int(np.argmin(np.abs(pos - at)))
        if abs(pos[i] - at) > 1e-9:
            raise KeyError(f"position {at} of feature {feature!r} was not sampled")
        return self.deviations[feature][i]

    def T_wobj_feature(self, T_wobj_feature_nominal: np.ndarray, deviation: np.ndarray) -> np.ndarray:
        """True feature frame(s) (..., 4, 4) in the NOMINAL work-object frame.

        ``T_wobj_feature_nominal`` (..., 4, 4) are the nominal frames and ``deviation``
        (..., 6) the local deviations there (:meth:`deviation`).
        """
        return self.T_wobjnom_wobj @ apply_correction(T_wobj_feature_nominal, deviation)

    def needed_corrections(self, points: Sequence[CorrectionPoint | PathPoint]) -> np.ndarray:
        """Corrections (M, 6), wobj axes, keeping each point's nominal relation to its feature.

        This is what a perfect system would apply to program points (correction points or
        application path points) that belong to a feature at a position along it.
        """
        T_tcp = np.stack([p.T_wobj_tcp for p in points])
        T_nom = np.stack([p.T_wobj_feature for p in points])
        dev = np.stack([self.deviation(p.feature, p.at) for p in points])
        T_needed = self.T_wobj_feature(T_nom, dev) @ inverse(T_nom) @ T_tcp
        return correction_between(T_tcp, T_needed)


def ou_samples(
    positions: np.ndarray, sigma: np.ndarray, length: float, rng: np.random.Generator
) -> np.ndarray:
    """Exact samples (k, 6) of a stationary OU field at sorted ``positions`` (k,) m.

    ``sigma`` (6,) is the per-DOF 1-sigma and ``length`` (m) the correlation length.
    """
    k = len(positions)
    out = np.empty((k, 6))
    out[0] = sigma * rng.standard_normal(6)
    for i in range(1, k):
        a = np.exp(-(positions[i] - positions[i - 1]) / length)
        out[i] = a * out[i - 1] + sigma * np.sqrt(1.0 - a * a) * rng.standard_normal(6)
    return out


def positions_of_interest(cell: Cell) -> dict[str, np.ndarray]:
    """Sorted unique arclengths (k,) per feature of every correction and path point."""
    pos: dict[str, list[float]] = {f.name: [] for f in cell.workobject.features}
    for p in cell.measurement.points:
        pos[p.feature].append(p.at)
    for prog in cell.applications:
        for p in prog.points:
            pos[p.feature].append(p.at)
    return {k: np.unique(np.round(np.array(v, dtype=float), 12)) for k, v in pos.items()}


def draw_robots(cell: Cell, rng: np.random.Generator) -> dict[str, Robot]:
    """True kinematic models of the cell's robots (nominal ones without robot errors)."""
    robots = {}
    for r in cell.robots:
        nominal = build_robot(r)
        robots[r.name] = (
            nominal.perturbed(rng, r.accuracy.absolute, T_flange_tcp=r.T_flange_tcp)
            if cell.simulation.robot_errors else nominal
        )
    return robots


def draw_truth(cell: Cell, rng: np.random.Generator, robots: dict[str, Robot] | None = None) -> Truth:
    """Draw one true world for ``cell``; the cell's explicit truths take precedence.

    Explicit deviations (``simulation.deviations``) are given per correction point; every
    other position then has a zero deviation. ``robots`` (from :func:`draw_robots`) keeps
    the robots of an earlier draw: a cell's robots stay, its work objects change.
    """
    sim, wobj = cell.simulation, cell.workobject
    placement = (
        sim.placement.copy() if sim.placement is not None
        else wobj.placement_sigma * rng.standard_normal(6)
    )
    positions = positions_of_interest(cell)
    deviations = {}
    for name, pos in positions.items():
        if sim.deviations is None:
            deviations[name] = ou_samples(pos, wobj.production_sigma, wobj.correlation_length, rng)
        else:
            d = np.zeros((len(pos), 6))
            for p in cell.measurement.points:
                if p.feature == name and p.name in sim.deviations:
                    d[int(np.argmin(np.abs(pos - p.at)))] = sim.deviations[p.name]
            deviations[name] = d
    return Truth(placement, positions, deviations, draw_robots(cell, rng) if robots is None else robots)
