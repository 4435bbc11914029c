"""The report of a correction-point plan for people: what it is asked, what it achieves (mm, s).

:func:`plan_report` gives the requirements per program, the layouts compared, the chosen points
and the predicted error along each feature (:func:`feature_profile`).
"""

from __future__ import annotations

import numpy as np

from .criterion import evaluate
from .design import PointsDesign, requirements_at
from .effort import BEST_EFFORT, met_as_asked, shortfalls
from .selection import PointsPlan


def feature_profile(plan: PointsPlan, step: float = 0.01) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Predicted 1-sigma correction error (m, worst judged axis, without the robot) along
    each planned feature: ``{feature: (arclength (K,) m, sigma (K,) m)}`` every ``step`` m."""
    cell, names, ats = plan.design.cell, [], []
    for t in plan.design.templates:
        length = cell.workobject.feature(t.name).length
        grid = np.append(np.arange(0.0, length, step), length)
        names += [t.name] * len(grid)
        ats.append(grid)
    at = np.concatenate(ats)
    sigma = evaluate(plan.design, plan.positions, at=requirements_at(cell, names, at)).correction_sigma
    names = np.array(names)
    return {t.name: (at[names == t.name], sigma[names == t.name]) for t in plan.design.templates}


def plan_report(plan: PointsPlan, others: tuple[PointsPlan, ...] = (),
                asked: PointsDesign | None = None) -> str:
    """The plan for people: requirements per program, the layouts compared, the chosen
    points and the predicted error along each feature (mm, s).

    ``asked``: the design as asked, when ``plan`` was made for a :func:`best_effort` one;
    "met" and "all met" are always judged against the tolerances asked, over every
    application point (a point planned as a best effort, or given up, is not met).
    """
    from pathcorr.texttables import table

    design, req, ev = plan.design, plan.design.requirements, plan.evaluation
    asked = design if asked is None else asked
    met = met_as_asked(plan, asked)
    cell = design.cell
    pct = f"{design.confidence * 100:g} %"
    out = [f"correction-point plan for cell {cell.name!r} ({cell.source})",
           f"criterion: each application point's error across its seam (the trained translational "
           f"DOFs) inside its tolerance with probability >= {pct}: joint estimate + robot accuracy"]
    rows = []
    for prog in cell.applications:
        m = np.array(req.program) == prog.name
        robot = cell.robot(prog.robot)
        own = robot.name == cell.sensor.robot
        a = robot.accuracy.repeatability if own else robot.accuracy.absolute
        floor = design.quantile[m] * req.robot_sigma[m]
        rows.append([prog.name, robot.name, "repeatability" if own else "absolute", a * 1e3,
                     float(asked.requirements.target[m].max() * 1e3), float(floor.max() * 1e3),
                     float(req.target[m].max() * 1e3), int(m.sum()), int(plan.attained[m].sum()),
                     int(met[m].sum()), float(ev.error[m].max() * 1e3)])
    out += ["", table(["program", "robot", "accuracy", "[mm]", "tolerance [mm]", f"robot alone @{pct} [mm]",
                       "planned to [mm]", "points", "planned for", "met", f"worst error @{pct} [mm]"], rows)]
    unreachable = ~asked.reachable
    if unreachable.any():
        out.append(f"{int(unreachable.sum())} application points cannot meet their tolerance whatever "
                   f"the correction points: their robot's accuracy alone exceeds it"
                   + (f" (planned as a best effort: within {BEST_EFFORT:g} x the robot alone)"
                      if design is not asked else ""))
    rows = []
    for p in (plan, *others):
        span = sum(t.hi - t.lo for t in design.templates)
        r = p.evaluation.ratio[plan.attained]
        short = int((~met_as_asked(p, asked)).sum())
        rows.append([p.method, p.count, p.count / span if span > 0 else float("nan"), p.flyby_time,
                     p.stop_time, float(r.max(initial=0.0)),
                     "yes" if not short else f"no ({short} of {len(met)} outside)"])
    out += ["", table(["layout", "points", "per metre", "fly-by run [s]", "stop-and-go run [s]",
                       "worst error / planned-to (planned for)", "all met (tolerance asked)"], rows)]
    for short in shortfalls(plan, asked):
        total = int(np.sum(np.array(req.program) == short.program))
        out.append(f"not met: program {short.program!r}, {len(short.points)} of {total} points (worst "
                   f"{short.worst * 1e3:.3f} mm for {short.tolerance * 1e3:.3f} mm): {short.reason}")
    rows = []
    for t, pos in zip(design.templates, plan.positions, strict=True):
        on = req.feature == t.index
        gaps = np.diff(np.sort(pos)) * 1e3
        rows.append([t.name, len(pos), f"{t.lo * 1e3:.0f}..{t.hi * 1e3:.0f}",
                     f"{gaps.min():.0f}..{gaps.max():.0f}" if len(gaps) else "-",
                     float(ev.error[on & plan.attained].max(initial=0.0) * 1e3),
                     float(ev.ratio[on & plan.attained].max(initial=0.0))])
    out += ["", table(["feature", "points", "candidates [mm]", "spacing [mm]",
                       f"worst error @{pct} [mm] (planned-for points)", "worst error / tolerance"], rows)]
    out += ["", "chosen points (path order, arclength in mm):"]
    for t, pos in zip(design.templates, plan.positions, strict=True):
        names = [p.name for p in plan.cell.measurement.points if p.feature == t.name]
        out.append(f"  {t.name}: " + (", ".join(f"{n} {a * 1e3:.0f}" for n, a in zip(names, pos, strict=True))
                                      or "none"))
    out += ["", "predicted 1-sigma correction error across the seam along each feature, without the "
                "robot (largest in each 100 mm, mm):"]
    for name, (at, sigma) in feature_profile(plan).items():
        bins = np.floor(at / 0.1 + 1e-9).astype(int)
        out.append(f"  {name}: " + "  ".join(f"{100 * b}-: {sigma[bins == b].max() * 1e3:.3f}"
                                             for b in np.unique(bins)))
    return "\n".join(out)
