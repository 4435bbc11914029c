"""The cell's geometry checked before any robot moves: what ``pathcorr run`` would find.

``pathcorr cell check`` runs, on the nominal models only (no simulated truth): every point of
every program reached by its robot in one configuration along the program (as the run walks
it, :func:`pathcorr.kinematics.configuration.walk_configured`), the sensor's view of each
correction point's feature at the nominal pose and at each elemental move of its training (a
noise-free simulated profile must give the feature), and the training's posedness per point
(S from those features: a trained DOF the sensor cannot see is named). Each problem names the
program, the point, its feature and the field to change. Pure: a :class:`Cell` in, problems out.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pathcorr.cell.model import Cell, build_robot
from pathcorr.correction.extraction import extraction_params
from pathcorr.correction.point_noise import cell_feature_noise
from pathcorr.correction.training import train_from_samples, training_offsets
from pathcorr.features import extract_batch
from pathcorr.geometry import apply_correction, inverse, rotate_correction
from pathcorr.kinematics.configuration import walk_configured
from pathcorr.sensor.laser import simulate_profiles


@dataclass(frozen=True)
class GeometryProblem:
    """A point a run would lose: ``where`` (program, point, feature), why and what to change."""

    where: str
    message: str

    def __str__(self) -> str:
        return f"{self.where}: {self.message}"


def _reach(cell: Cell) -> list[GeometryProblem]:
    out = []
    programs = [("measure", cell.measurement.robot, cell.measurement.points)]
    programs += [(p.name, p.robot, p.points) for p in cell.applications]
    for program, robot_name, points in programs:
        config = cell.robot(robot_name)
        robot = build_robot(config)
        T = np.stack([inverse(config.T_world_base) @ cell.workobject.T_world_wobj @ p.T_wobj_tcp
                      @ inverse(config.T_flange_tcp) for p in points])
        wanted = [p.configuration if program == "measure" else None for p in points]
        _, _, failed = walk_configured(robot, T, wanted, config.home, [p.name for p in points])
        for p, why in zip(points, failed, strict=True):
            if why:
                out.append(GeometryProblem(
                    f"programs.{program}: point {p.name!r} (feature {p.feature!r})",
                    f"robot {robot_name!r} cannot reach it ({why}); change the point's position "
                    f"(at_mm) or tilt_deg, or robots.{robot_name}.base"))
    return out


def _view_and_posedness(cell: Cell) -> list[GeometryProblem]:
    out = []
    spec = replace(cell.sensor.spec, noise_sigma=0.0, outlier_fraction=0.0, dropout_fraction=0.0)
    T_tcp_sensor = inverse(cell.sensor.T_sensor_tcp)
    rng = np.random.default_rng(0)
    # the feature noise the station weighs the training by (NaN for a feature no point sees:
    # those points fail at their nominal view before it is used)
    sigma = np.sqrt(np.diagonal(cell_feature_noise(cell), axis1=1, axis2=2))
    for i, p in enumerate(cell.measurement.points):
        where = f"programs.measure: point {p.name!r} (feature {p.feature!r})"
        feature = cell.workobject.feature(p.feature)
        offsets = training_offsets(p.dofs, dict(zip(p.dofs, p.steps, strict=True)))
        poses = np.stack([
            inverse(apply_correction(p.T_wobj_tcp, rotate_correction(p.R_wobj_train, d)) @ T_tcp_sensor)
            @ p.T_wobj_feature for d in offsets])
        batch = extract_batch(simulate_profiles(poses, feature.section, spec, rng), feature.section.kind,
                              **extraction_params(cell, i))
        if not batch.ok[0]:
            out.append(GeometryProblem(where, f"the sensor does not see the feature at the nominal pose "
                                              f"({batch.reason[0]}); change the point's tilt_deg or the "
                                              "sensor mount (sensor.mount)"))
            continue
        lost = [i for i in range(1, len(offsets)) if not batch.ok[i]]
        if lost:
            moves = ", ".join(f"{_move(offsets[i])} ({batch.reason[i]})" for i in lost[:3])
            out.append(GeometryProblem(where, f"the sensor loses the feature at {len(lost)} of the "
                                              f"training's elemental moves: {moves}; reduce the steps "
                                              "(step_mm / step_deg) or change the point's tilt_deg"))
            continue
        training = train_from_samples(offsets, batch.values, p.dofs, value_sigma=sigma[i])
        if training.ill_posed_dofs:
            out.append(GeometryProblem(where, f"the sensor cannot see {', '.join(training.ill_posed_dofs)} "
                                              f"(rank {training.rank} of {len(p.dofs)}): leave "
                                              f"{'it' if len(training.ill_posed_dofs) == 1 else 'them'} out "
                                              "of the point's dofs, or they are left to the prior"))
    return out


def _move(offset: np.ndarray) -> str:
    k = int(np.flatnonzero(offset)[0])
    name = ("x", "y", "z", "rx", "ry", "rz")[k]
    v = offset[k] * 1e3 if k < 3 else np.degrees(offset[k])
    return f"{name} {v:+.3g} {'mm' if k < 3 else 'deg'}"


def geometry_problems(cell: Cell) -> tuple[GeometryProblem, ...]:
    """Every point a run of ``cell`` would lose to its geometry, in program order."""
    return (*_reach(cell), *_view_and_posedness(cell))
