"""The planned cell file: a cell file (TOML) with a plan's correction points, in mm and deg.

:func:`planned_cell_data` puts the plan's points into a parsed cell file,
:func:`planned_cell_text` writes it as TOML text (:func:`pathcorr.cell.toml_text.cell_toml`, the
project's one writer of the TOML the cell files use; ``dumps_toml`` is its name here).
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

import numpy as np

from pathcorr.cell.model import R_FEATURE_SENSOR, CorrectionPoint
from pathcorr.cell.toml_text import cell_toml as dumps_toml
from pathcorr.geometry import inverse, kuka_abc_from_rotation

from .selection import PointsPlan


def planned_cell_text(source_text: str, plan: PointsPlan, source_dir: Path, out_dir: Path) -> str:
    """The cell file (TOML text) ``source_text`` with the plan's correction points, to be
    written in ``out_dir`` (see :func:`planned_cell_data`; the source's comments are not kept)."""
    import tomllib

    design = plan.design
    targets = sorted({f"{t * 1e3:g}" for t in design.requirements.target})
    header = (f"Written by 'pathcorr plan points' from {design.cell.source}: {plan.count} correction "
              f"points,\nfor application tolerances of {', '.join(targets)} mm at "
              f"{design.confidence * 100:g} % confidence.\nThe source file's comments are not kept.")
    return dumps_toml(planned_cell_data(tomllib.loads(source_text), plan, source_dir, out_dir), header)


def planned_cell_data(data: dict, plan: PointsPlan, source_dir: Path, out_dir: Path) -> dict:
    """The parsed cell file ``data`` with the plan's correction points (a new dict).

    The measurement program's ``series`` and ``points`` become one ``points`` table per
    planned point with every per-point field written out (mm, deg); ``correction_point``
    links of application points and ``simulation.deviations`` (which name the old points)
    are dropped; relative URDF paths are rewritten from ``source_dir`` to ``out_dir``.
    """
    new = copy.deepcopy(data)
    measure = new["programs"]["measure"]
    measure.pop("series", None)
    measure["points"] = [_point_table(p) for p in plan.cell.measurement.points]
    for name, prog in new["programs"].items():
        if name != "measure":
            for entry in prog.get("points", []) + prog.get("series", []):
                entry.pop("correction_point", None)
    new.get("simulation", {}).pop("deviations", None)
    for robot in new.get("robots", {}).values():
        kin = robot.get("kinematics", {})
        if kin.get("type") == "urdf" and not Path(kin["urdf"]).is_absolute():
            kin["urdf"] = os.path.relpath(Path(source_dir) / kin["urdf"], out_dir)
    return new


def _point_table(p: CorrectionPoint) -> dict:
    M = R_FEATURE_SENSOR @ (inverse(p.T_wobj_feature) @ p.T_wobj_tcp)[:3, :3]
    abc = kuka_abc_from_rotation(M)
    out = {"name": p.name, "feature": p.feature, "at_mm": round(p.at * 1e3, 6), "dofs": list(p.dofs)}
    rotational = [d in ("rx", "ry", "rz") for d in p.dofs]
    if not all(rotational):
        out["step_mm"] = round(float(p.steps[np.flatnonzero(~np.array(rotational))[0]]) * 1e3, 9)
    if any(rotational):
        out["step_deg"] = round(float(np.degrees(p.steps[np.flatnonzero(rotational)[0]])), 9)
    out |= {"zone_mm": round(p.zone * 1e3, 6), "speed_mm_s": round(p.speed * 1e3, 6),
            "tilt_deg": [round(float(v), 9) + 0.0 for v in (abc[2], abc[1], abc[0])]}
    return out


