"""Study ``density``: error at the application points vs correction points per metre.

Paper sec. 6: an offline system samples the path at discrete correction points, less densely
than an online system correcting every interpolation cycle (~10 ms). How many points per
metre does a line need, how does that depend on the correlation length of the production
deviations, and what does the correction-point planner save against even spacing?

Predicted errors come from the joint estimate's posterior covariance (exact for the
linear-Gaussian model: :func:`planner.points.evaluate`); a Monte-Carlo run of the
simulator checks them at a few layouts.
"""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np

from pathcorr.cell.loader import load_cell
from pathcorr.simulation.montecarlo import monte_carlo
from pathcorr.stats import rms
from planner.points import (
    evaluate,
    even_positions,
    feature_models,
    layout_cell,
    make_design,
    plan_even,
    plan_points,
    run_times,
)
from studies.common import (
    StudyResult,
    at_tcp,
    cell_facts,
    judged_error,
    new_figure,
    plain_log_axes,
    progress,
    stack_needed,
    study_cli,
)

NAME = "density"
TARGET = 1.0e-3
"""Tolerance (m) of every application point for the planner's choice, at :data:`CONFIDENCE`."""
CONFIDENCE = 0.95
IPO_CYCLE = 0.010
"""Interpolation cycle (s) of an online system: the reference samples every cycle."""
FULL = {"lengths": (0.05, 0.1, 0.2, 0.4),
        "densities": (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 180),
        "mc_densities": (4, 8, 16, 32), "runs": 60}
QUICK = {"lengths": (0.05, 0.2), "densities": (2, 8, 32), "mc_densities": (), "runs": 3}
MC_LENGTH = 0.1
"""Correlation length (m) of the Monte-Carlo check (the default cell's)."""


def _with_length(cell, length: float):
    return replace(cell, workobject=replace(cell.workobject, correlation_length=length))


def _row(length, layout, design, positions, ev) -> list:
    count = int(sum(len(p) for p in positions))
    span = sum(t.hi - t.lo for t in design.templates)
    return [length * 1e3, layout, count, count / span, rms(ev.correction_rms) * 1e3,
            float(ev.error.max() * 1e3), run_times(layout_cell(design, positions))[0], float("nan"), 0]


def _monte_carlo(design, positions, runs: int, seed: int, bar) -> float:
    """Observed RMS correction error (m) across the seam at the application points."""
    cell = layout_cell(design, positions)
    req = design.requirements

    def keep(result, truth):
        mean, _ = result.estimate.predict(req.feature, req.arclength, req.p_feature)
        return judged_error(req, at_tcp(req, mean), stack_needed(cell, truth))

    mc = monte_carlo(cell, runs, seed=seed, with_bound=False, keep=keep, progress=lambda _: bar.update(1))
    return rms(np.concatenate(mc.results))


def _density_for(x: np.ndarray, y: np.ndarray, level: float) -> float:
    """Density (log-interpolated) at which the decreasing curve ``y(x)`` reaches ``level``."""
    if y.min() > level:
        return float("nan")
    return float(np.exp(np.interp(np.log(level), np.log(y[::-1]), np.log(x[::-1]))))


L, LAYOUT, POINTS, PER_M, RMS, WORST, FLYBY, MC_RMS, MC_RUNS = range(9)
"""Column indices of the study's rows."""


def run(quick: bool, seed: int) -> StudyResult:
    p = QUICK if quick else FULL
    cell = load_cell()
    models = feature_models(cell, seed)
    speed = float(np.median([q.speed for q in cell.measurement.points]))
    reference = 1.0 / (speed * IPO_CYCLE)
    checked = MC_LENGTH if MC_LENGTH in p["lengths"] else p["lengths"][0]
    rows = []
    with progress((len(p["mc_densities"]) + 1) * p["runs"], NAME) as bar:
        for length in p["lengths"]:
            design = make_design(_with_length(cell, length), TARGET, CONFIDENCE, models=models)
            plan = plan_points(design)
            layouts = [("even", d in p["mc_densities"], even_positions(design, d)) for d in p["densities"]]
            layouts += [("10 ms reference", False, even_positions(design, reference)),
                        ("planner", True, plan.positions),
                        ("even, meets target", False, plan_even(design, plan.attained).positions)]
            for layout, simulate, positions in layouts:
                row = _row(length, layout, design, positions, evaluate(design, positions))
                if simulate and length == checked:
                    row[MC_RMS] = _monte_carlo(design, positions, p["runs"], seed, bar) * 1e3
                    row[MC_RUNS] = p["runs"]
                rows.append(row)
    floor = _one_measurement_rms(design)
    robot95 = float(np.max(design.quantile * design.requirements.robot_sigma)) * 1e3
    return StudyResult(
        name=NAME, title="Correction-point density", quick=quick, seed=seed,
        question=("How does the correction error at the application points depend on the number of "
                  "correction points per metre, for different correlation lengths of the production "
                  "deviations? What does the correction-point planner save against even spacing, and "
                  "what would an online-like sampling every 10 ms of path give?"),
        setup=_setup(p, cell, reference, speed, checked),
        answer=_answer(p, rows, floor, robot95, checked),
        headers=("L [mm]", "layout", "points", "points per m", "RMS correction error [mm]",
                 "worst error @95% incl. robot [mm]", "fly-by run [s]", "Monte-Carlo RMS [mm]",
                 "Monte-Carlo runs"),
        rows=tuple(tuple(r) for r in rows),
        figure=_figure(rows, floor, robot95))


def _select(rows: list, length: float, layout: str) -> list:
    return [r for r in rows if r[L] == length * 1e3 and r[LAYOUT] == layout]


def _curve(rows: list, length: float) -> np.ndarray:
    """(K, 3) points per metre, RMS, worst error of the even layouts at ``length``."""
    return np.array([[r[PER_M], r[RMS], r[WORST]] for r in _select(rows, length, "even")])


def _one_measurement_rms(design) -> float:
    """RMS (mm) of the per-point eq. 8 noise across the seam: what one measurement knows."""
    values = []
    for t in design.templates:
        trans = [k for k, d in enumerate(("x", "y", "z")) if d in t.dofs]
        values.append(np.trace(t.noise_base[np.ix_(trans, trans)]))
    return float(np.sqrt(np.mean(values)) * 1e3)


def _setup(p: dict, cell, reference: float, speed: float, checked: float) -> str:
    lengths = ", ".join(f"{x * 1e3:g}" for x in p["lengths"])
    return " ".join([
        f"The default {cell_facts(cell)}, with the correlation length of the deviations",
        f"L = {lengths} mm. Evenly spaced",
        f"correction points over the span the cell measures ({len(p['densities'])} densities from",
        f"{p['densities'][0]} to {p['densities'][-1]} points per metre), the 10 ms reference (one point",
        f"every {speed * IPO_CYCLE * 1e3:g} mm at the measurement speed of {speed * 1e3:g} mm/s,",
        f"{reference:.0f} per metre: it measures at every application point), and the planner's choice",
        f"for a tolerance of {TARGET * 1e3:g} mm at {CONFIDENCE * 100:g} % for every application point",
        "(including its robot's absolute accuracy) against the fewest evenly spaced points meeting the",
        "same. Errors are those of the joint estimate across the seam (the trained DOFs y, z) at the",
        "application points, predicted from its posterior covariance; per-point noise from a training of",
        f"the default cell on the simulator. Monte-Carlo check: {p['runs']} simulated work objects (one",
        "seed) per layout (sensor, feature extraction, eq. 8, joint estimate) at",
        f"L = {checked * 1e3:g} mm.",
    ])


def _answer(p, rows, floor, robot95, checked) -> tuple[str, ...]:
    out = []
    for length in p["lengths"]:
        c, ref = _curve(rows, length), _select(rows, length, "10 ms reference")[0]
        out.append(f"L = {length * 1e3:g} mm: the RMS correction error falls from {c[0, 1]:.3f} mm at "
                   f"{c[0, 0]:.1f} points/m to {c[-1, 1]:.3f} mm at {c[-1, 0]:.0f} points/m; the 10 ms "
                   f"reference ({ref[POINTS]} points) reaches {ref[RMS]:.3f} mm.")
    c, ref = _curve(rows, checked), _select(rows, checked, "10 ms reference")[0]
    near = c[c[:, 2] <= 1.1 * robot95]
    out.append(f"More points lower the error until the sensor/robot floor: at L = {checked * 1e3:g} mm the "
               f"10 ms reference ({ref[PER_M]:.0f} points/m) leaves {ref[RMS]:.3f} mm RMS, the noise of one "
               f"eq. 8 measurement ({floor:.3f} mm, mostly the measuring robot's repeatability); including "
               f"the application robots' absolute accuracy the worst error at 95 % cannot fall below "
               f"{robot95:.3f} mm, and "
               + (f"from {near[0, 0]:.0f} points/m on it is within 10 % of that floor ({near[0, 2]:.3f} mm)."
                  if len(near) else "no even density here comes within 10 % of it."))
    curves = {x: _curve(rows, x) for x in p["lengths"]}
    level = float(np.median([cv[len(cv) // 2, 1] for cv in curves.values()]))
    need = ", ".join(f"{_density_for(cv[:, 0], cv[:, 1], level):.1f}/m for L = {x * 1e3:g} mm"
                     for x, cv in curves.items())
    out.append(f"Shorter correlation lengths need more points: {level:.3f} mm RMS takes {need}.")
    for length in p["lengths"]:
        planned = _select(rows, length, "planner")[0]
        even = _select(rows, length, "even, meets target")[0]
        ref = _select(rows, length, "10 ms reference")[0]
        saving = 100.0 * (1.0 - planned[POINTS] / even[POINTS])
        out.append(f"L = {length * 1e3:g} mm, tolerance {TARGET * 1e3:g} mm at {CONFIDENCE * 100:g} %: the "
                   f"planner needs {planned[POINTS]} points ({planned[PER_M]:.1f}/m, fly-by run "
                   f"{planned[FLYBY]:.1f} s), even spacing {even[POINTS]} ({even[PER_M]:.1f}/m, "
                   f"{even[FLYBY]:.1f} s): {saving:.0f} % fewer points; worst error {planned[WORST]:.3f} mm "
                   f"vs {even[WORST]:.3f} mm, the 10 ms reference {ref[WORST]:.3f} mm with {ref[POINTS]} "
                   f"points.")
    checks = [(r[RMS], r[MC_RMS]) for r in rows if np.isfinite(r[MC_RMS])]
    dev = max(abs(obs / pred - 1.0) for pred, obs in checks) * 100
    out.append(f"The simulator agrees with the prediction: the observed RMS is within {dev:.0f} % of the "
               f"predicted at {len(checks)} layouts (L = {checked * 1e3:g} mm, {p['runs']} simulated work "
               f"objects each).")
    return tuple(out)


def _figure(rows, floor, robot95):
    fig = new_figure(12.0, 4.8)
    ax1, ax2 = fig.subplots(1, 2)
    lengths = sorted({r[L] for r in rows})
    colors = dict(zip(lengths, ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"),
                      strict=False))
    marker = {"planner": dict(marker="*", ms=14), "10 ms reference": dict(marker="D", ms=6),
              "even, meets target": dict(marker="s", ms=8, mfc="none")}
    for mm in lengths:
        col, c = colors[mm], _curve(rows, mm * 1e-3)
        ax1.plot(c[:, 0], c[:, 1], "-o", ms=3, color=col, label=f"even spacing, L = {mm:g} mm")
        ax2.plot(c[:, 0], c[:, 2], "-o", ms=3, color=col, label=f"even spacing, L = {mm:g} mm")
        for layout, style in marker.items():
            r = _select(rows, mm * 1e-3, layout)[0]
            ax1.plot([r[PER_M]], [r[RMS]], ls="none", color=col, mec="k", **style)
            ax2.plot([r[PER_M]], [r[WORST]], ls="none", color=col, mec="k", **style)
    checks = [r for r in rows if np.isfinite(r[MC_RMS])]
    ax1.plot([r[PER_M] for r in checks], [r[MC_RMS] for r in checks], "x", ms=9, mew=2, color="k",
             label=f"Monte-Carlo (simulator), L = {checks[0][L]:g} mm" if checks else "Monte-Carlo")
    ax1.axhline(floor, color="k", ls=":", lw=1, label="one eq. 8 measurement (online, per cycle)")
    for layout, style in marker.items():
        for ax in (ax1, ax2):
            ax.plot([], [], ls="none", color="gray", mec="k",
                    label=layout.replace("planner", "planner's choice"), **style)
    ax2.axhline(TARGET * 1e3, color="k", ls="--", lw=1, label=f"tolerance {TARGET * 1e3:g} mm")
    ax2.axhline(robot95, color="k", ls=":", lw=1, label="application robot's accuracy alone")
    ax1.set(xscale="log", yscale="log", xlabel="correction points per metre",
            ylabel="RMS correction error across the seam [mm]",
            title="Correction error at the application points")
    ax2.set(xscale="log", xlabel="correction points per metre",
            ylabel=f"worst error at {CONFIDENCE * 100:g} % incl. robot accuracy [mm]",
            title="Worst application point, including its robot")
    ax1.legend(fontsize=7, loc="lower left")
    ax2.legend(fontsize=7, loc="upper right")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
    plain_log_axes(ax1)
    plain_log_axes(ax2)
    return fig


def main(argv: list[str] | None = None) -> int:
    """``pathcorr study density [--quick] [--out DIR] [--seed N]``."""
    return study_cli(NAME, run, argv)


if __name__ == "__main__":
    sys.exit(main())
