"""Planning a station's re-finds: how many, where, in which directions (``pathcorr plan refind``).

Candidates: along every feature every ``step`` (100 mm), of the kinds the station's own
re-finds are (touch searches along the three work-object axes, laser features), with the
noise of the station's own re-finds of that kind. They are ordered greedily by
:func:`estimation.line_design.plan_refinds` (D-optimal on the pose information in units of
the fixture prior); for every count the station's estimate is formed with the chosen
re-finds (:func:`estimation.line.estimate_station`; its covariances do not depend on the
values measured) and the planner's predicted 1-sigma at every application point of the
station (largest axis, the robot's accuracy included: what :func:`planner.distribute.distribute`
compares with the robot's process tolerance) is reported. The carried shape comes from one
measurement run (simulated by the caller). Reach of the candidate poses is not checked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimation.line import RefindSet, estimate_station
from estimation.line_design import plan_refinds
from estimation.line_shape import CarriedShape
from pathcorr.geometry import DOF_NAMES
from pathcorr.line.model import Line, Station
from pathcorr.texttables import table
from planner.distribute import CellPlan, point_estimates

STEP = 0.1
"""m between candidate positions along a feature."""
DEFAULT_NOISE = {"touch": 1e-4, "laser": 5e-5}
"""1-sigma (m) of a candidate kind the station has no re-find of."""


@dataclass(frozen=True)
class RefindCount:
    """What the first ``count`` planned re-finds achieve at the station."""

    count: int
    added: str
    pose_sigma: np.ndarray
    unseen: tuple[str, ...]
    worst_sigma: dict[str, float]
    inside: dict[str, float]


def candidates(line: Line, station: Station, step: float = STEP) -> tuple[RefindSet, list[str]]:
    """Candidate re-finds of ``station`` and a description of each."""
    noise = dict(DEFAULT_NOISE)
    for kind in noise:
        own = [r.noise for r in station.refinds if r.kind == kind]
        if own:
            noise[kind] = max(own)
    kinds = {r.kind for r in station.refinds} & set(DEFAULT_NOISE) or {"touch"}
    rows = []
    for f_index, f in enumerate(line.cell.workobject.features):
        for at in np.arange(0.0, f.length + 1e-9, step):
            T = f.frame_at(float(at))
            for axis in range(3 if "touch" in kinds else 0):
                a = np.zeros((3, 3))
                a[0, axis] = 1.0
                rows.append((f"touch {DOF_NAMES[axis]} on {f.name} at {at * 1e3:.0f} mm", f_index, at,
                             T[:3, 3], a, 1, noise["touch"]))
            if "laser" not in kinds:
                continue
            a = np.zeros((3, 3))
            a[:2] = T[:3, 1:3].T
            rows.append((f"laser on {f.name} at {at * 1e3:.0f} mm", f_index, at, T[:3, 3], a, 2,
                         noise["laser"]))
    names = [r[0] for r in rows]
    rs = RefindSet(tuple(f"C{i}" for i in range(len(rows))),
                   *(np.array([r[k] for r in rows]) for k in range(1, 7)))
    return rs, names


def _subset(rs: RefindSet, idx: np.ndarray) -> RefindSet:
    fields = ("feature", "arclength", "p_wobj", "axes", "n_rows", "noise")
    return RefindSet(tuple(rs.names[i] for i in idx), *(getattr(rs, f)[idx] for f in fields))


def plan_station(line: Line, station: Station, shape: CarriedShape, plan: CellPlan,
                 count: int = 8) -> list[RefindCount]:
    """Greedy re-finds for ``station`` and what each count achieves (module docstring)."""
    rs, names = candidates(line, station)
    programs = [p for p in plan.programs if p.program.name in station.programs]
    p_eval = np.concatenate([p.p_feature for p in programs])
    order = plan_refinds(shape, rs, station.placement_sigma, count, p_eval).order
    out = []
    for k in range(1, order.size + 1):
        chosen = _subset(rs, order[:k])
        points = shape.points(chosen.feature, chosen.arclength)
        mean = shape.mean(points)[:, :3]
        z = np.full((k, 3), np.nan)
        for j in range(k):  # the values the carried shape expects: covariances do not depend on them
            z[j, :chosen.n_rows[j]] = chosen.axes[j, :chosen.n_rows[j]] @ mean[j]
        est = estimate_station(shape, chosen, z, station.placement_sigma)
        worst, inside = {}, {}
        for p in programs:
            _, cov = point_estimates(p, est)
            lam = np.linalg.eigvalsh(cov[:, :3, :3] + p.accuracy**2 * np.eye(3))[:, -1]
            sigma = np.sqrt(np.maximum(lam, 0.0))
            worst[p.program.name] = float(sigma.max())
            inside[p.program.name] = float(np.mean(sigma <= p.robot.process_tolerance))
        out.append(RefindCount(k, names[order[k - 1]], np.sqrt(np.diag(est.T_cov)), est.unobservable,
                               worst, inside))
    return out


def refind_report(line: Line, station: Station, counts: list[RefindCount], plan: CellPlan) -> str:
    """The plan as text: one row per count, the recommendation."""
    programs = [p for p in plan.programs if p.program.name in station.programs]
    head = ["re-finds", "added", "pose 1-sigma max [mm]", "max [deg]", "unseen DOFs"]
    for p in programs:
        head += [f"{p.program.name} worst 1-sigma [mm]", f"{p.program.name} inside tolerance"]
    rows = []
    for c in counts:
        row = [c.count, c.added, float(c.pose_sigma[:3].max() * 1e3),
               float(np.degrees(c.pose_sigma[3:].max())), ",".join(c.unseen) or "-"]
        for p in programs:
            row += [c.worst_sigma[p.program.name] * 1e3, f"{100 * c.inside[p.program.name]:.0f} %"]
        rows.append(row)
    ok = [c for c in counts if all(v == 1.0 for v in c.inside.values()) and not c.unseen]
    tol = ", ".join(f"{p.program.name} {p.robot.process_tolerance * 1e3:g} mm" for p in programs)
    verdict = (f"{ok[0].count} re-finds see every pose DOF and keep every application point inside its "
               f"robot's tolerance ({tol})" if ok else
               f"no count up to {counts[-1].count} keeps every application point inside its tolerance "
               f"({tol}): the robots' own accuracy or the carried shape limit it")
    return "\n".join([
        f"line {line.name!r}, station {station.name!r}: fixture 1-sigma "
        f"{station.placement_sigma[0] * 1e3:g} mm / {np.degrees(station.placement_sigma[3]):g} deg; "
        f"candidates every {STEP * 1e3:g} mm on every feature (touch along x, y, z; laser), chosen "
        "greedily (D-optimal on the pose); reach not checked",
        "", table(head, rows), "", verdict])
