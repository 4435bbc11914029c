"""Study ``estimators``: per-point eq. 8 vs the joint estimate vs a frame shift only vs the bound.

The paper corrects each point on its own (eq. 8); a global position correction (its sec. 1,
bundle adjustment) would estimate only the work object's pose. The joint estimate does both
with the correlation of the deviations along a feature. How far apart are they, at the
correction points and between them, how close does the joint estimate come to the Bayesian
Cramer-Rao bound, and what do failed points and outliers change?
"""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np

from estimation import EstimationSettings, estimate
from pathcorr.cell.loader import load_cell
from pathcorr.simulation.montecarlo import MonteCarlo, monte_carlo
from pathcorr.stats import rms
from planner.points import requirements
from studies.common import (
    StudyResult,
    at_tcp,
    cell_facts,
    change,
    eq8_at,
    judged_error,
    new_figure,
    plain_log_axes,
    progress,
    stack_needed,
    study_cli,
)

NAME = "estimators"
FULL = {"lengths": (0.025, 0.05, 0.1, 0.2, 0.4, 1.0), "runs": 100, "corrupt_runs": 100}
QUICK = {"lengths": (0.1,), "runs": 5, "corrupt_runs": 3}
CORRUPT_LENGTH = 0.1
"""Correlation length (m) of the scenario with failed points and outliers (the default cell's)."""
CORRUPT = (0.05, 0.02)
"""Fractions of failed features and gross outliers per run in that scenario."""
TINY = 1e-6
"""Deviation prior (m, rad) of the frame-shift-only estimate: the deviations are pinned to 0."""
LINEAR = EstimationSettings(robust="none")
ESTIMATORS = ("eq. 8", "frame shift only", "joint estimate", "bound")
INTERPOLATED = "eq. 8, interpolated"
UNFLAGGED = "joint estimate, flagged points left out"
"""At the correction points only: the joint estimate where it flagged no outlier."""
"""At the application points only: eq. 8 of the neighbouring correction points, interpolated."""
SCENARIO, L, WHERE, ESTIMATOR, RMS, RUNS, FLAGGED = range(7)
"""Column indices of the study's rows."""


def in_training(problem, c_wobj: np.ndarray) -> np.ndarray:
    """Corrections (N, 6) in wobj axes -> each point's training frame, untrained DOFs 0."""
    R = problem.R_wobj_train
    c = np.concatenate([np.einsum("nji,nj->ni", R, c_wobj[:, :3]), np.einsum("nji,nj->ni", R, c_wobj[:, 3:])],
                       axis=1)
    return np.where(problem.dof_mask, c, 0.0)


def _keep(cell, req):
    def keep(result, truth):
        problem = result.estimate.problem
        shift = estimate(replace(problem, deviation_sigma=np.full(6, TINY)), LINEAR)
        linear = estimate(problem, LINEAR)
        needed = stack_needed(cell, truth)
        q = (req.feature, req.arclength, req.p_feature)
        _, cov = linear.predict(*q)
        cov = (req.lever @ cov @ np.swapaxes(req.lever, 1, 2))[:, :3, :3]
        judged = np.swapaxes(req.axes, 1, 2) @ cov @ req.axes
        return {
            "shift": in_training(problem, shift.corrections) - truth.trained,
            "app eq. 8": judged_error(req, eq8_at(cell, result.corrections, req, False), needed),
            f"app {INTERPOLATED}": judged_error(req, eq8_at(cell, result.corrections, req, True), needed),
            "app frame shift only": judged_error(req, at_tcp(req, shift.predict(*q)[0]), needed),
            "app joint estimate": judged_error(req, at_tcp(req, result.estimate.predict(*q)[0]), needed),
            "app bound": np.trace(judged, axis1=1, axis2=2),
        }
    return keep


def _rows(scenario: str, length: float, mc: MonteCarlo, runs: int, points: list[str]) -> list:
    kept = {k: np.concatenate([r[k].ravel() if k.startswith("app") else r[k] for r in mc.results])
            for k in mc.results[0]}
    flagged = mc.flagged.sum(axis=0)
    which = " ".join(f"{points[i]}x{flagged[i]}" for i in np.flatnonzero(flagged))
    if which:
        which += f" (their eq. 8 error: {MonteCarlo.rms(mc.eq8, where=mc.flagged) * 1e3:.3f} mm RMS)"
    at_points = [MonteCarlo.rms(mc.eq8), MonteCarlo.rms(kept["shift"].reshape(mc.eq8.shape)),
                 MonteCarlo.rms(mc.joint), MonteCarlo.rms_of_variance(mc.bound),
                 MonteCarlo.rms(mc.joint, where=~mc.flagged)]
    names = (*ESTIMATORS, INTERPOLATED)
    at_apps = [rms(kept[f"app {e}"]) for e in ESTIMATORS[:3]] + [float(np.sqrt(np.mean(kept["app bound"])))] \
        + [rms(kept[f"app {INTERPOLATED}"])]
    return ([[scenario, length * 1e3, "correction points", e, v * 1e3, runs,
              which if e.startswith("joint") else ""]
             for e, v in zip((*ESTIMATORS, UNFLAGGED), at_points, strict=True)]
            + [[scenario, length * 1e3, "application points", e, v * 1e3, runs, ""]
               for e, v in zip(names, at_apps, strict=True)])


def run(quick: bool, seed: int) -> StudyResult:
    p = QUICK if quick else FULL
    cell = load_cell()
    req = requirements(cell)
    rows = []
    clean, corrupt = "clean sensor", f"{CORRUPT[0] * 100:g} % failed, {CORRUPT[1] * 100:g} % outliers"
    with progress(len(p["lengths"]) * p["runs"] + p["corrupt_runs"], NAME) as bar:
        cases = [(clean, length, 0.0, 0.0, p["runs"]) for length in p["lengths"]]
        cases.append((corrupt, CORRUPT_LENGTH, *CORRUPT, p["corrupt_runs"]))
        for scenario, length, fail, outliers, runs in cases:
            variant = replace(cell, workobject=replace(cell.workobject, correlation_length=length))
            mc = monte_carlo(variant, runs, seed=seed, keep=_keep(variant, req), fail=fail,
                             outliers=outliers, progress=lambda _: bar.update(1))
            rows += _rows(scenario, length, mc, runs, [q.name for q in cell.measurement.points])
    return StudyResult(
        name=NAME, title="Estimators: eq. 8, frame shift, joint estimate, bound", quick=quick, seed=seed,
        question=("How do the paper's per-point corrections (eq. 8), a global frame shift only (the work "
                  "object's pose, no local deviations) and the joint estimate compare, at the correction "
                  "points and between them, and how close does the joint estimate come to the Bayesian "
                  "Cramer-Rao bound? What do failed points and outliers change?"),
        setup=_setup(p, cell, corrupt),
        answer=_answer(rows, clean, corrupt),
        headers=("scenario", "L [mm]", "where", "estimator", "RMS error [mm]", "runs",
                 "points flagged as outliers (x times)"),
        rows=tuple(tuple(r) for r in rows),
        figure=_figure(rows, clean, corrupt))


def _setup(p, cell, corrupt) -> str:
    lengths = ", ".join(f"{x * 1e3:g}" for x in p["lengths"])
    return " ".join([
        f"The default {cell_facts(cell)}, with the correlation length",
        f"of the deviations L = {lengths} mm (simulator truth and estimation prior alike), {p['runs']}",
        f"simulated work objects each (one seed for all cases), and {p['corrupt_runs']} with {corrupt} at",
        f"L = {CORRUPT_LENGTH * 1e3:g} mm. Estimators: eq. 8 per point (at the application points: the",
        "nearest correction point's); the frame shift only (the joint estimate with the deviations pinned",
        f"to 0 by a {TINY:g} prior, no robust loss); the joint estimate (Huber loss, outlier test); the",
        "bound (Bayesian Cramer-Rao: the linear-Gaussian posterior covariance). Errors: RMS translation",
        "error in the trained DOFs at the correction points, and across the seam at the application",
        "points (eq. 8 is scored only where its feature was found).",
    ])


def _get(rows, scenario, length_mm, where, estimator) -> float:
    return next(r[RMS] for r in rows if r[SCENARIO] == scenario and r[L] == length_mm and r[WHERE] == where
                and r[ESTIMATOR] == estimator)


def _answer(rows, clean, corrupt) -> tuple[str, ...]:
    lengths = sorted({r[L] for r in rows if r[SCENARIO] == clean})
    ref = CORRUPT_LENGTH * 1e3 if CORRUPT_LENGTH * 1e3 in lengths else lengths[0]
    cp, ap = "correction points", "application points"
    e8, sh, jo, bo = (_get(rows, clean, ref, cp, e) for e in ESTIMATORS)
    a8, ash, ajo, abo = (_get(rows, clean, ref, ap, e) for e in ESTIMATORS)
    flagged = next(r[FLAGGED] for r in rows if r[SCENARIO] == clean and r[L] == ref and r[WHERE] == cp
                   and r[ESTIMATOR] == "joint estimate")
    unflagged = _get(rows, clean, ref, cp, UNFLAGGED)
    out = [f"At the correction points (L = {ref:g} mm) the joint estimate is {jo:.4f} mm RMS, "
           f"{change(jo, e8)} eq. 8 ({e8:.4f} mm); the bound is {bo:.4f} mm "
           f"(joint / bound = {jo / bo:.2f})"
           + (f". On this clean sensor it flagged outliers (point x work objects): {flagged}; where it "
              f"flagged none it is {unflagged:.4f} mm (joint / bound = {unflagged / bo:.2f}): rejecting a "
              f"correct measurement, above all at the end of a feature where only one neighbour predicts "
              f"it, costs more than the joint estimate gains." if flagged else "."),
           f"Between the points it matters: at the application points the joint estimate is {ajo:.3f} mm, "
           f"{change(ajo, a8)} the nearest point's eq. 8 ({a8:.3f} mm; bound {abo:.3f} mm); eq. 8 "
           f"interpolated along the feature gives {_get(rows, clean, ref, ap, INTERPOLATED):.3f} mm.",
           f"A frame shift alone leaves the local deviations: {sh:.3f} mm at the correction points and "
           f"{ash:.3f} mm at the application points."]
    if len(lengths) > 1:
        cells = ((cp, "joint estimate"), (cp, "eq. 8"), (ap, "joint estimate"), (ap, "frame shift only"))
        first, last = ([_get(rows, clean, x, where, e) for where, e in cells]
                       for x in (lengths[0], lengths[-1]))
        out.append(f"From L = {lengths[0]:g} to {lengths[-1]:g} mm the joint estimate at the correction "
                   f"points goes from {change(first[0], first[1])} eq. 8 to {change(last[0], last[1])} it "
                   f"(neighbours agree more when the deviations are smoother); at the application points "
                   f"its error goes from {first[2]:.3f} to {last[2]:.3f} mm, the frame shift's from "
                   f"{first[3]:.3f} to {last[3]:.3f} mm.")
    c8, cjo = (_get(rows, corrupt, CORRUPT_LENGTH * 1e3, cp, e) for e in ("eq. 8", "joint estimate"))
    ca8, cajo = (_get(rows, corrupt, CORRUPT_LENGTH * 1e3, ap, e) for e in ("eq. 8", "joint estimate"))
    out.append(f"With {corrupt} eq. 8 degrades to {c8:.3f} mm at the correction points and {ca8:.3f} mm "
               f"at the application points; the joint estimate stays at {cjo:.3f} and {cajo:.3f} mm.")
    return tuple(out)


def _figure(rows, clean, corrupt):
    fig = new_figure(15.0, 4.6)
    ax1, ax2, ax3 = fig.subplots(1, 3)
    lengths = sorted({r[L] for r in rows if r[SCENARIO] == clean})
    styles = dict(zip((*ESTIMATORS, INTERPOLATED), ("--x", ":s", "-o", "-+", "-.^"), strict=True))
    colors = dict(zip((*ESTIMATORS, INTERPOLATED), ("tab:gray", "tab:orange", "tab:blue", "k", "tab:green"),
                      strict=True))
    for ax, where in ((ax1, "correction points"), (ax2, "application points")):
        for e in ESTIMATORS + ((INTERPOLATED,) if where == "application points" else ()):
            ax.plot(lengths, [_get(rows, clean, x, where, e) for x in lengths], styles[e], color=colors[e],
                    label=e if where.startswith("c") or e != "eq. 8" else "eq. 8, nearest point")
        ax.set(xscale="log", yscale="log", xlabel="correlation length L of the deviations [mm]",
               ylabel="RMS error [mm]", title=f"At the {where} (clean sensor)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        plain_log_axes(ax)
    ref = CORRUPT_LENGTH * 1e3
    groups = [(s, w) for s in (clean, corrupt) for w in ("correction points", "application points")]
    if ref not in lengths:
        groups = [g for g in groups if g[0] == corrupt]
    width = 0.2
    for i, e in enumerate(ESTIMATORS):
        heights = [_get(rows, s, ref, w, e) for s, w in groups]
        ax3.bar([g + (i - 1.5) * width for g in range(len(groups))], heights, width, color=colors[e],
                edgecolor="k", lw=0.5, label=e)
    ax3.set_xticks(range(len(groups)), [f"{w}\n{'clean' if s == clean else 'failed + outliers'}"
                                        for s, w in groups], fontsize=8)
    ax3.set(yscale="log", ylabel="RMS error [mm]", title=f"Failed points and outliers (L = {ref:g} mm)")
    ax3.grid(True, axis="y", which="both", alpha=0.3)
    ax3.legend(fontsize=7)
    plain_log_axes(ax3)
    return fig


def main(argv: list[str] | None = None) -> int:
    """``pathcorr study estimators [--quick] [--out DIR] [--seed N]``."""
    return study_cli(NAME, run, argv)


if __name__ == "__main__":
    sys.exit(main())
