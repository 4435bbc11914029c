"""Study ``robots``: who applies the corrections, and what the joint estimate recovers.

Paper sec. 6: if the measuring robot also applies, its repeatability counts (a tenth of a
millimetre or two); if another robot applies, its absolute accuracy does (several tenths).
The same measurement runs are applied to the default cell's weld, clean and inspect paths
twice, by the measuring robot and by each program's own robot, with three ways of turning
the measurement into corrections at the application points: the paper's per-point eq. 8
of the nearest correction point, eq. 8 interpolated along the feature, and the joint
estimate as the planner distributes it (:func:`planner.distribute.distribute`).
"""

from __future__ import annotations

import sys

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from pathcorr.cell.loader import load_cell
from pathcorr.cell.model import build_robot
from pathcorr.geometry import apply_correction, correction_between, rotate_correction
from pathcorr.simulation.montecarlo import monte_carlo
from pathcorr.simulation.runs import Mover
from pathcorr.simulation.truth import draw_robots
from pathcorr.stats import rms
from planner.distribute import distribute, plan_cell
from planner.points import requirements
from studies.common import (
    StudyResult,
    cell_facts,
    change,
    eq8_at,
    judged_error,
    new_figure,
    progress,
    stack_needed,
    study_cli,
)

NAME = "robots"
FULL = {"runs": 100}
QUICK = {"runs": 3}
SCENARIOS = (("clean sensor", 0.0, 0.0), ("5 % failed, 2 % outliers", 0.05, 0.02))
"""(name, fraction of failed features, fraction of gross outliers) per run."""
ESTIMATORS = ("eq. 8, nearest point", "eq. 8, interpolated", "joint estimate")
UNLIMITED = ("ok", "predicted")
"""Table statuses of rows scored: the planner applies the estimate as it is (a row a limit
clipped or rejected measures the limits, not the accuracy; it is counted instead)."""
APPLIERS = ("measuring robot", "application robot")
SCENARIO, PROGRAM, ROBOT, APPLIER, ACCURACY, ESTIMATOR, RMS, P95, INSIDE, TOLERANCE, SCORED, RUNS = range(12)
"""Column indices of the study's rows."""


def joint_at(plan, estimate) -> tuple[np.ndarray, np.ndarray]:
    """The planner's correction tables of one run, every row in wobj axes, program order,
    and which rows it applies as estimated (status ok or predicted: not clipped by a limit,
    not rejected or flagged)."""
    tables = [distribute(plan, estimate)[p.program.name] for p in plan.programs]
    corrections = np.concatenate([rotate_correction(p.R_frame_wobj.T, t.corrections)
                                  for p, t in zip(plan.programs, tables, strict=True)])
    return corrections, np.isin(np.concatenate([t.statuses for t in tables]), UNLIMITED)


def _keep(cell, plan, req):
    def keep(result, truth):
        joint, unlimited = joint_at(plan, result.estimate)
        return ([eq8_at(cell, result.corrections, req, False), eq8_at(cell, result.corrections, req, True),
                 joint], stack_needed(cell, truth), unlimited)
    return keep


def applied_errors(cell, req, corrections: np.ndarray, needed: np.ndarray, applier: str,
                   rng: np.random.Generator) -> np.ndarray:
    """Error norms (Q,) m across the seam of corrections (Q, 6) applied by ``applier``.

    ``"measuring robot"``: it repeats the poses it measured from, so its own kinematic errors
    cancel and only its repeatability adds (isotropic, ``a / sqrt(3)`` per axis). Otherwise
    each program's robot is a freshly drawn true robot (kinematic errors sized to its
    absolute accuracy, plus repeatability) moving to the corrected nominal poses.
    """
    if applier == APPLIERS[0]:
        a = cell.measurement_robot.accuracy.repeatability / np.sqrt(3.0)
        realised = corrections + np.concatenate([a * rng.standard_normal((len(corrections), 3)),
                                                 np.zeros((len(corrections), 3))], axis=1)
        return judged_error(req, realised, needed)
    robots, out, k = draw_robots(cell, rng), [], 0
    for prog in cell.applications:
        config = cell.robot(prog.robot)
        mover = Mover(config, build_robot(config), robots[config.name], cell.workobject.T_world_wobj,
                      config.home.copy())
        for p in prog.points:
            T_cmd = apply_correction(p.T_wobj_tcp, corrections[k])
            out.append(correction_between(p.T_wobj_tcp, mover.actual(mover.joints_for(T_cmd), rng)))
            k += 1
    return judged_error(req, np.array(out), needed)


def run(quick: bool, seed: int) -> StudyResult:
    p = QUICK if quick else FULL
    cell = load_cell()
    plan = plan_cell(cell)
    req = requirements(cell)
    programs = np.array(req.program)
    rng = np.random.default_rng([seed, 7])
    rows = []
    with progress(len(SCENARIOS) * p["runs"], NAME) as bar:
        for scenario, fail, outliers in SCENARIOS:
            mc = monte_carlo(cell, p["runs"], seed=seed, with_bound=False, keep=_keep(cell, plan, req),
                             progress=lambda _: bar.update(1), fail=fail, outliers=outliers)
            errors = {(e, a): np.concatenate([applied_errors(cell, req, run_c[i], needed, a, rng)
                                              for run_c, needed, _ in mc.results])
                      for i, e in enumerate(ESTIMATORS) for a in APPLIERS}
            scored = np.concatenate([unlimited for _, _, unlimited in mc.results])
            names = np.tile(programs, p["runs"])
            for prog in cell.applications:
                robot = cell.robot(prog.robot)
                for a in APPLIERS:
                    acc = cell.measurement_robot.accuracy.repeatability if a == APPLIERS[0] \
                        else robot.accuracy.absolute
                    for e in ESTIMATORS:
                        mine = names == prog.name
                        err = errors[(e, a)][mine & scored]
                        rows.append([scenario, prog.name, robot.name, a, acc * 1e3, e, rms(err) * 1e3,
                                     float(np.quantile(err, 0.95) * 1e3),
                                     float(np.mean(err <= robot.process_tolerance) * 100),
                                     robot.process_tolerance * 1e3, float(100 * scored[mine].mean()),
                                     p["runs"]])
    return StudyResult(
        name=NAME, title="Measuring robot vs application robots", quick=quick, seed=seed,
        question=("How accurate are the same corrections when the measuring robot applies them "
                  "(repeatability) and when another robot does (absolute accuracy)? What does the joint "
                  "estimate recover over the paper's per-point corrections?"),
        setup=_setup(cell, p["runs"]),
        answer=_answer(rows, cell),
        headers=("scenario", "program", "robot", "applied by", "accuracy [mm]", "corrections",
                 "RMS error [mm]", "95 % error [mm]", "inside tolerance [%]", "tolerance [mm]",
                 "points scored [%]", "runs"),
        rows=tuple(tuple(r) for r in rows),
        figure=_figure(rows, cell))


def _setup(cell, runs: int) -> str:
    meas = cell.measurement_robot
    return " ".join([
        f"The default {cell_facts(cell)}; measuring robot {meas.name}",
        f"(repeatability {meas.accuracy.repeatability * 1e3:g} mm); the application points lie between",
        f"and beside the correction points. {runs} simulated work objects per scenario (the same in both)",
        f"({'; '.join(s[0] for s in SCENARIOS)}). Corrections at the application points from the nearest",
        "correction point's eq. 8, eq. 8 linearly interpolated along the feature, or the joint estimate",
        "through the planner's tables (limits, reach, flags). Applied either by the measuring robot (its own",
        "kinematic errors cancel: it repeats the poses it measured from, so its repeatability remains) or by",
        "the program's robot, drawn anew per work object with kinematic errors sized to its absolute",
        "accuracy (its program is the nominal geometry). Error: the translation between the needed and",
        "the reached TCP across the seam (y, z of the feature frame), RMS and 95 % quantile over points",
        "and work objects; 'inside' counts points within the robot's process tolerance. Scored are the",
        "points the planner applies as estimated (status ok or predicted) for every method alike: a",
        "correction clipped or rejected at a robot's correction limits (large placements) says nothing",
        "about accuracy; the share scored is in the table.",
    ])


def _get(rows, scenario, program, applier, estimator) -> list:
    return next(r for r in rows if r[SCENARIO] == scenario and r[PROGRAM] == program and r[APPLIER] == applier
                and r[ESTIMATOR] == estimator)


def _answer(rows, cell) -> tuple[str, ...]:
    clean, corrupt = SCENARIOS[0][0], SCENARIOS[1][0]
    near, interp, joint = ESTIMATORS
    own, other = APPLIERS
    out = []
    for prog in cell.applications:
        o = [_get(rows, clean, prog.name, own, e) for e in ESTIMATORS]
        x = [_get(rows, clean, prog.name, other, e) for e in ESTIMATORS]
        out.append(f"{prog.name} (tolerance {o[0][TOLERANCE]:g} mm): applied by the measuring robot the "
                   f"error is {o[2][RMS]:.3f} mm RMS with the joint estimate, {o[0][RMS]:.3f} mm with the "
                   f"nearest point's eq. 8 and {o[1][RMS]:.3f} mm interpolated; applied by {x[0][ROBOT]} "
                   f"(absolute accuracy {x[0][ACCURACY]:g} mm) {x[2][RMS]:.3f}, {x[0][RMS]:.3f} and "
                   f"{x[1][RMS]:.3f} mm ({x[2][INSIDE]:.0f} % of its points inside the tolerance with "
                   f"the joint estimate, {o[2][INSIDE]:.0f} % for the measuring robot).")
    own_j = np.mean([_get(rows, clean, p.name, own, joint)[RMS] for p in cell.applications])
    other_j = np.mean([_get(rows, clean, p.name, other, joint)[RMS] for p in cell.applications])
    own_n = np.mean([_get(rows, clean, p.name, own, near)[RMS] for p in cell.applications])
    other_n = np.mean([_get(rows, clean, p.name, other, near)[RMS] for p in cell.applications])
    own_i = np.mean([_get(rows, clean, p.name, own, interp)[RMS] for p in cell.applications])
    out.append(f"Another robot applying multiplies the error by {other_j / own_j:.1f} (joint estimate, mean "
               f"over the programs: {own_j:.3f} -> {other_j:.3f} mm): "
               + ("its absolute accuracy dominates, as the paper says. " if other_j > 1.2 * own_j else
                  "here it does not dominate. ")
               + f"The joint estimate's error is {change(own_j, own_n)} the nearest point's eq. 8 when "
               f"the measuring robot applies and {change(other_j, other_n)} it when another robot "
               f"does; on a clean sensor eq. 8 interpolated along the feature is "
               f"{change(own_i, own_j)} the joint estimate: between good measurements, interpolating "
               f"them is most of the gain.")
    c_near = np.mean([_get(rows, corrupt, p.name, own, near)[P95] for p in cell.applications])
    c_int = np.mean([_get(rows, corrupt, p.name, own, interp)[P95] for p in cell.applications])
    c_joint = np.mean([_get(rows, corrupt, p.name, own, joint)[P95] for p in cell.applications])
    c_j_rms = np.mean([_get(rows, corrupt, p.name, own, joint)[RMS] for p in cell.applications])
    c_n_rms = np.mean([_get(rows, corrupt, p.name, own, near)[RMS] for p in cell.applications])
    out.append(f"With {corrupt}, the 95 % error (measuring robot, mean over the programs) is "
               f"{c_near:.3f} mm for the nearest eq. 8, {c_int:.3f} mm interpolated and {c_joint:.3f} mm "
               f"for the joint estimate (RMS {c_n_rms:.3f} vs {c_j_rms:.3f} mm): failed points are bridged "
               f"and outliers voted out.")
    return tuple(out)


def _figure(rows, cell):
    fig = new_figure(13.0, 4.8)
    axes = fig.subplots(1, len(SCENARIOS), sharey=True)
    colors = dict(zip(ESTIMATORS, ("tab:gray", "tab:orange", "tab:blue"), strict=True))
    width = 0.12
    names = [p.name for p in cell.applications]
    for ax, (scenario, _, _) in zip(axes, SCENARIOS, strict=True):
        for g, prog in enumerate(names):
            for j, applier in enumerate(APPLIERS):
                for i, e in enumerate(ESTIMATORS):
                    r = _get(rows, scenario, prog, applier, e)
                    x = g + (j * len(ESTIMATORS) + i - 2.5) * width
                    ax.bar(x, r[RMS], width, color=colors[e], hatch="//" if j else None,
                           edgecolor="k", lw=0.5)
                    ax.plot([x - width / 2, x + width / 2], [r[P95]] * 2, color="k", lw=1.5)
            tol = _get(rows, scenario, prog, APPLIERS[0], ESTIMATORS[0])[TOLERANCE]
            ax.plot([g - 0.42, g + 0.42], [tol] * 2, "r--", lw=1)
        ax.set_xticks(range(len(names)), [f"{n}\n({cell.robot(p.robot).name})" for n, p in
                                          zip(names, cell.applications, strict=True)])
        ax.set(title=scenario, ylabel="error across the seam [mm]")
        ax.grid(True, axis="y", alpha=0.3)
    handles = [Patch(facecolor=colors[e], edgecolor="k", label=e) for e in ESTIMATORS]
    handles += [Patch(facecolor="w", edgecolor="k", label="applied by the measuring robot"),
                Patch(facecolor="w", edgecolor="k", hatch="//", label="applied by the program's robot"),
                Line2D([], [], color="k", label="95 % quantile (bar: RMS)"),
                Line2D([], [], color="r", ls="--", label="process tolerance")]
    axes[0].legend(handles=handles, fontsize=7, loc="upper left")
    return fig


def main(argv: list[str] | None = None) -> int:
    """``pathcorr study robots [--quick] [--out DIR] [--seed N]``."""
    return study_cli(NAME, run, argv)


if __name__ == "__main__":
    sys.exit(main())
