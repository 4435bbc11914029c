"""The application robots applying a run's correction tables in the simulated world.

Each robot is commanded to its nominal path points corrected by its table's rows (rows it
may apply: ok, clipped, predicted; others keep the nominal point). Its controller solves IK
with the nominal kinematics in the configuration it walks the program in (never flipping
along it; a corrected point out of reach in that configuration is not applied); the TCP
truly lands at the true kinematics' pose plus repeatability noise. The error is that true
TCP position minus where the point truly should be (the nominal point moved by the truly
needed correction), work-object axes.

For the measuring robot applying its own corrections the kinematic error cancels (it
measured in its own frame): only its repeatability remains (paper sec. 6).
"""

from __future__ import annotations

import numpy as np

from pathcorr.cell.model import Cell
from pathcorr.errors import KinematicsError
from pathcorr.geometry import apply_correction, inverse, rotate_correction
from pathcorr.kinematics.configuration import Configuration, walk_configured
from pathcorr.simulation.runs import Mover
from pathcorr.simulation.truth import Truth

APPLIED = ("ok", "clipped", "predicted")
"""Row statuses a robot applies (docs/protocol.md, CORRECTIONS)."""


def table_in_wobj(cell: Cell, table) -> np.ndarray:
    """A table's corrections (M, 6) in work-object axes (zeros where not applied)."""
    x = np.array([r.correction if r.status in APPLIED else np.zeros(6) for r in table.rows])
    if table.frame == "base":
        R_wobj_base = (inverse(cell.workobject.T_world_wobj) @ cell.robot(table.robot).T_world_base)[:3, :3]
        x = rotate_correction(R_wobj_base, x)
    return x


def program_configurations(mover: Mover, program) -> tuple[Configuration | None, ...]:
    """The configuration (per point) the robot walks its program's nominal path in: that of its
    first point's IK from home, kept along the path
    (:func:`pathcorr.kinematics.configuration.walk_configured`); None where the nominal point
    is out of reach."""
    at = np.stack([mover.flange_pose(p.T_wobj_tcp) for p in program.points])
    _, confs, failed = walk_configured(mover.nominal, at, [None] * len(program.points),
                                       mover.config.home, [p.name for p in program.points])
    return tuple(None if why else c for c, why in zip(confs, failed, strict=True))


def applied_errors(cell: Cell, truth: Truth, needed: dict[str, np.ndarray], tables: dict,
                   rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Per program the translation error (M, 3) m, wobj axes, of the applied corrections.

    ``needed`` maps program names to the truly needed corrections (M, 6)
    (:func:`pathcorr.simulation.runs.run_truth`); rows a robot does not apply are NaN.
    """
    out = {}
    for program in cell.applications:
        table = tables[program.name]
        config = cell.robot(program.robot)
        mover = Mover.create(cell, config, truth)
        own = program.robot == cell.sensor.robot
        x = table_in_wobj(cell, table)
        err = np.full((len(program.points), 3), np.nan)
        configurations = program_configurations(mover, program)
        for i, p in enumerate(program.points):
            if table.rows[i].status not in APPLIED or configurations[i] is None:
                continue
            try:
                q = mover.joints_for(apply_correction(p.T_wobj_tcp, x[i]), configurations[i].branch(),
                                     f"point {p.name!r} of program {program.name!r}")
            except KinematicsError:  # the corrected point is out of reach: not applied
                continue
            reached = (mover.reported(q) if own else mover.actual(q, None))[:3, 3].copy()
            if cell.simulation.robot_errors:
                reached += config.accuracy.repeatability / np.sqrt(3.0) * rng.standard_normal(3)
            target = apply_correction(p.T_wobj_tcp, needed[program.name][i])[:3, 3]
            err[i] = reached - target
        out[program.name] = err
    return out
