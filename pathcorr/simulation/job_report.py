"""Reports of a simulated job: the per-point table, the summary and the run JSON.

Units at this edge: mm and degrees. The JSON format is documented in docs/run-json.md.
"""

from __future__ import annotations

import numpy as np

from pathcorr import __version__
from pathcorr.geometry import correction_to_mm_deg, dof_indices
from pathcorr.simulation.job import JobResult, Score
from pathcorr.stats import rms
from pathcorr.texttables import table
from planner.outcome import ProgramOutcome, outcome_lines, run_outcomes

RUN_JSON_FORMAT = "pathcorr-run/1"


def _trained(values: np.ndarray, dofs: tuple[str, ...]) -> str:
    """The trained DOFs of a correction (6,) in mm / deg as one compact string."""
    v = correction_to_mm_deg(values)[dof_indices(dofs)]
    return " ".join("nan" if not np.isfinite(x) else f"{x:+.3f}" for x in v)


def point_table(result: JobResult) -> str:
    """One row per correction point: eq. 8 correction, truth, error and flags."""
    c, truth = result.corrections, result.truth.trained
    joint, sigma2 = result.joint, result.joint_variance
    rows = []
    for i, p in enumerate(result.cell.measurement.points):
        rows.append([
            p.name, p.feature, ",".join(p.dofs), _trained(c.eq8[i], p.dofs),
            _trained(truth[i], p.dofs), _trained(c.eq8[i] - truth[i], p.dofs),
            _trained(joint[i], p.dofs), _trained(joint[i] - truth[i], p.dofs),
            np.sqrt(sigma2[i]) * 1e3, "; ".join(result.flags(i)) or "-",
        ])
    return table(
        ["point", "feature", "DOFs", "eq. 8 [mm|deg]", "truth [mm|deg]", "eq. 8 error",
         "joint [mm|deg]", "joint error", "1-sigma [mm]", "flags"], rows
    )


def _score_row(name: str, s: Score) -> list[object]:
    return [name, s.rms_translation * 1e3, s.max_translation * 1e3,
            np.degrees(s.rms_rotation), np.degrees(s.max_rotation), s.points]


SCORE_LABELS = {
    "none": "no correction",
    "eq7": "paper eq. 7 (no compensation)",
    "eq8": "paper eq. 8 (compensated)",
    "joint": "joint estimate (GTSAM)",
}


def summary_table(result: JobResult) -> str:
    """RMS and max error of each method against the simulator's truth (trained DOFs)."""
    rows = [_score_row(SCORE_LABELS.get(k, k), s) for k, s in result.scores().items()]
    est = result.run.estimate
    return "\n".join([
        table(["method", "RMS [mm]", "max [mm]", "RMS [deg]", "max [deg]", "points"], rows),
        f"joint estimate: predicted RMS {result.joint_predicted_rms * 1e3:.3f} mm "
        f"(observed {result.scores()['joint'].rms_translation * 1e3:.3f} mm), "
        f"{int(est.outlier.sum())} outliers, {est.iterations} iterations",
        *([f"consistency: {result.run.consistency.line()}"] if result.run.consistency else []),
        "work-object pose correction: " + _trained(est.theta, ("x", "y", "z", "rx", "ry", "rz"))
        + " [mm|deg] +- " + _trained(np.sqrt(np.diag(est.T_cov)), ("x", "y", "z", "rx", "ry", "rz")),
    ])


def training_lines(result: JobResult) -> list[str]:
    """One line per ill-posed training (unobservable or ill-conditioned DOFs)."""
    return [
        t.summary(p.name)
        for p, t in zip(result.cell.measurement.points, result.trainings, strict=True)
        if t is not None and t.is_ill_posed
    ]


def failure_lines(result: JobResult) -> list[str]:
    """The failed points (no measurement in the run; filled by the estimate) and why."""
    failed = result.failures()
    if not failed:
        return ["failed points: none"]
    return [f"failed points ({len(failed)}; filled by the estimate from their neighbours):",
            *(f"  {name}: {reason}" for name, reason in failed)]


def _status_counts(table) -> str:
    counts: dict[str, int] = {}
    for r in table.rows:
        counts[r.status] = counts.get(r.status, 0) + 1
    return " ".join(f"{k} {v}" for k, v in sorted(counts.items()))


def outcomes(result: JobResult) -> list[ProgramOutcome]:
    """What each application program's robot gets, row by row (:mod:`planner.outcome`)."""
    return run_outcomes(result.cell, {p.name: result.run.tables[p.name] for p in result.cell.applications})


def robot_table(result: JobResult) -> str:
    """One row per application program: statuses, predicted 1-sigma and the applied error."""
    rows = []
    for program in result.cell.applications:
        tab = result.run.tables[program.name]
        err = np.linalg.norm(result.applied[program.name], axis=1)
        err = err[np.isfinite(err)]
        sigma = np.array([r.sigma for r in tab.rows if r.sigma > 0])
        rows.append([program.name, program.robot, tab.frame, tab.vendor, len(tab.rows),
                     _status_counts(tab), rms(sigma) * 1e3, rms(err) * 1e3,
                     float(err.max() * 1e3) if len(err) else float("nan"),
                     result.cell.robot(program.robot).process_tolerance * 1e3])
    listing = [line for o in outcomes(result) for line in outcome_lines(o)]
    return "\n".join([
        table(["program", "robot", "frame", "vendor", "points", "statuses", "1-sigma [mm]",
               "applied error RMS [mm]", "max [mm]", "1-sigma tolerance [mm]"], rows),
        "", "what each robot gets:", *listing])


def run_text(result: JobResult) -> str:
    """The whole human-readable report of a job."""
    cell = result.cell
    head = [
        f"cell {cell.name!r}, seed {result.seed}, motion {result.mode}: "
        f"{len(cell.measurement.points)} correction points, measurement run "
        f"{result.raw.motion_time:.2f} s",
        "corrections in each point's training frame (x along the seam, z the surface normal)",
        "",
    ]
    ill = training_lines(result)
    train = ["training: all points well-posed"] if not ill else ["training: ill-posed points:", *ill]
    return "\n".join([
        *head, *train, *failure_lines(result), "", point_table(result), "", summary_table(result), "",
        "application robots (1-sigma: predicted, largest axis, incl. the robot's accuracy; "
        "applied error: 3-D, the robot's own errors included, against the simulator's truth)",
        robot_table(result),
    ])


def _mm_deg(v: np.ndarray) -> list[float | None]:
    return [None if not np.isfinite(x) else round(float(x), 6) for x in correction_to_mm_deg(v)]


def _score_json(s: Score) -> dict[str, float | int]:
    return {
        "rms_mm": s.rms_translation * 1e3, "max_mm": s.max_translation * 1e3,
        "rms_deg": float(np.degrees(s.rms_rotation)), "max_deg": float(np.degrees(s.max_rotation)),
        "points": s.points,
    }


def points_of(result: JobResult) -> tuple:
    """The correction points of the job's cell."""
    return result.cell.measurement.points


def run_json(result: JobResult) -> dict:
    """The run as a JSON-ready dict (format :data:`RUN_JSON_FORMAT`, docs/run-json.md)."""
    c, truth = result.corrections, result.truth
    eq8_wobj = c.in_wobj(c.eq8)
    joint = result.joint
    points = []
    for i, p in enumerate(result.cell.measurement.points):
        t = result.trainings[i]
        points.append({
            "name": p.name, "feature": p.feature, "at_mm": round(p.at * 1e3, 6), "dofs": list(p.dofs),
            "feature_ok": bool(c.features.ok[i]), "feature_reason": c.features.reason[i],
            "flags": result.flags(i),
            "training": None if t is None else {
                "rank": t.rank, "condition": float(t.condition), "unobservable": list(t.unobservable),
                "ill_conditioned": list(t.ill_conditioned), "dropped_samples": len(t.dropped)},
            "robot_offset_mm_deg": _mm_deg(c.robot_offset[i]),
            "eq7_mm_deg": _mm_deg(c.eq7[i]),
            "eq8_mm_deg": _mm_deg(c.eq8[i]),
            "eq8_wobj_mm_deg": _mm_deg(eq8_wobj[i]),
            "truth_mm_deg": _mm_deg(truth.trained[i]),
            "error_mm_deg": _mm_deg(c.eq8[i] - truth.trained[i]),
            "joint_mm_deg": _mm_deg(joint[i]),
            "joint_error_mm_deg": _mm_deg(joint[i] - truth.trained[i]),
            "joint_sigma_mm": float(np.sqrt(result.joint_variance[i]) * 1e3),
        })
    est = result.run.estimate
    robots = {}
    for program, o in zip(result.cell.applications, outcomes(result), strict=True):
        t = result.run.tables[program.name]
        rows = t.vendor_rows()
        for row, e, need in zip(rows, result.applied[program.name],
                                result.truth.applications[program.name], strict=True):
            row["truth_wobj_mm_deg"] = _mm_deg(need)
            applied = np.all(np.isfinite(e))
            row["applied_error_mm"] = float(np.linalg.norm(e) * 1e3) if applied else None
        robots[program.name] = {
            "robot": t.robot, "frame": t.frame, "vendor": t.vendor, "on_reject": o.on_reject,
            "tolerance_mm": o.tolerance_mm, "stop": o.stop,
            "attention": {"clipped": [{"point": n, "limit": lim, "by": v} for n, lim, v in o.clipped],
                          "rejected": list(o.rejected), "flagged": list(o.flagged), "held": list(o.held),
                          "predicted": list(o.predicted),
                          "out_of_tolerance": [{"point": n, "sigma_mm": s} for n, s in o.out_of_tolerance]},
            "rows": rows}
    return {
        "format": RUN_JSON_FORMAT,
        "software": f"pathcorr {__version__}",
        "cell": result.cell.name,
        "cell_source": result.cell.source,
        "seed": result.seed,
        "mode": result.mode,
        "motion_time_s": result.raw.motion_time,
        "points": points,
        "summary": {k: _score_json(s) for k, s in result.scores().items()},
        "estimate": {
            "placement_mm_deg": _mm_deg(est.theta),
            "placement_sigma_mm_deg": _mm_deg(np.sqrt(np.diag(est.T_cov))),
            "iterations": est.iterations, "converged": bool(est.converged),
            "outliers": [p.name for p, o in zip(points_of(result), est.outlier, strict=True) if o],
            "predicted_rms_mm": result.joint_predicted_rms * 1e3,
            "consistency": result.run.consistency.summary() if result.run.consistency else None,
        },
        "robots": robots,
    }
