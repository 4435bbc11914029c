"""Study ``compensation``: approximate positioning with and without the paper's eq. 8.

Paper sec. 4: with approximate positioning (fly-by) the robot does not reach a correction
point; eq. 7 then mistakes the robot's own offset for a deviation of the work object, eq. 8
subtracts it using the pose reported at the trigger. How large is the effect against the
fly-by zone, the speed and the trigger jitter, and what does each choice cost in
measurement-run time, fly-by against stop-and-go?
"""

from __future__ import annotations

import sys
from dataclasses import replace

from pathcorr.cell.loader import load_cell
from pathcorr.simulation.montecarlo import MonteCarlo, monte_carlo
from planner.points import run_times
from studies.common import StudyResult, cell_facts, change, new_figure, progress, study_cli

NAME = "compensation"
FULL = {"speeds": (0.1, 0.25, 0.5, 1.0), "zones": (0.0, 0.005, 0.01, 0.02, 0.04, 0.08),
        "jitters": (0.0, 0.1e-3, 0.5e-3, 1e-3, 2e-3), "jitter_speed": 0.5, "runs": 50}
QUICK = {"speeds": (0.25,), "zones": (0.0, 0.04), "jitters": (), "jitter_speed": 0.25, "runs": 4}
JITTER_ZONE = 0.04
"""Zone radius (m) of the jitter sweep."""
MODE, SPEED, ZONE, JITTER, TIME, EQ7, EQ8, JOINT, UNFLAGGED, FLAGGED, RUNS = range(11)
"""Column indices of the study's rows."""


def variant(cell, speed: float, zone: float, jitter: float):
    """The cell with every correction point at ``speed`` (m/s), inner points at ``zone`` (m)
    (points that stop exactly in the cell, where the path turns, keep stopping) and the
    sensor's trigger jitter ``jitter`` (s, 1-sigma)."""
    points = tuple(replace(p, speed=speed, zone=zone if p.zone > 0 else 0.0) for p in cell.measurement.points)
    return replace(cell, measurement=replace(cell.measurement, points=points),
                   sensor=replace(cell.sensor, trigger_jitter=jitter))


def _cases(p: dict, cell) -> list[tuple[str, float, float, float]]:
    default_jitter = cell.sensor.trigger_jitter
    cases = [("fly-by", v, z, default_jitter) for v in p["speeds"] for z in p["zones"]]
    cases += [("fly-by", p["jitter_speed"], JITTER_ZONE, j) for j in p["jitters"]
              if ("fly-by", p["jitter_speed"], JITTER_ZONE, j) not in cases]
    cases += [("stop", v, 0.0, default_jitter) for v in p["speeds"]]
    return cases


def run(quick: bool, seed: int) -> StudyResult:
    p = QUICK if quick else FULL
    cell = load_cell()
    cases = _cases(p, cell)
    rows = []
    with progress(len(cases) * p["runs"], NAME) as bar:
        for mode, speed, zone, jitter in cases:
            v = variant(cell, speed, zone, jitter)
            mc = monte_carlo(v, p["runs"], seed=seed, mode="flyby" if mode == "fly-by" else "stop",
                             with_bound=False, progress=lambda _: bar.update(1))
            flyby, stop = run_times(v)
            rows.append([mode, speed * 1e3, zone * 1e3, jitter * 1e3, flyby if mode == "fly-by" else stop,
                         MonteCarlo.rms(mc.eq7) * 1e3, MonteCarlo.rms(mc.eq8) * 1e3,
                         MonteCarlo.rms(mc.joint) * 1e3, MonteCarlo.rms(mc.joint, where=~mc.flagged) * 1e3,
                         int(mc.flagged.sum()), p["runs"]])
    default_jitter = cell.sensor.trigger_jitter * 1e3
    return StudyResult(
        name=NAME, title="Compensation of approximate positioning (eq. 7 vs eq. 8)", quick=quick, seed=seed,
        question=("How much does compensating the robot's approximate positioning (paper eq. 8) improve "
                  "the per-point corrections over eq. 7, depending on the fly-by zone, the speed and the "
                  "trigger jitter? What does the measurement run cost in time, fly-by against stop-and-go?"),
        setup=_setup(p, cell),
        answer=_answer(rows, default_jitter, p["jitter_speed"] * 1e3),
        headers=("motion", "speed [mm/s]", "zone [mm]", "trigger jitter [ms]", "run time [s]",
                 "eq. 7 RMS [mm]", "eq. 8 RMS [mm]", "joint RMS [mm]",
                 "joint RMS without flagged points [mm]", "points flagged as outliers", "runs"),
        rows=tuple(tuple(r) for r in rows),
        figure=_figure(rows, default_jitter, p["jitter_speed"] * 1e3))


def _setup(p: dict, cell) -> str:
    mm = lambda values: ", ".join(f"{v * 1e3:g}" for v in values)  # noqa: E731
    return " ".join([
        f"The default {cell_facts(cell)}, every point at one speed ({mm(p['speeds'])} mm/s) and",
        f"every inner point with one fly-by zone radius ({mm(p['zones'])} mm, capped by the motion at",
        "half the distance to the neighbouring point; points where the path turns to another feature",
        f"stop exactly), trigger latency {cell.sensor.trigger_latency * 1e3:g} ms and jitter",
        f"{cell.sensor.trigger_jitter * 1e3:g} ms (1-sigma)"
        + (f"; a jitter sweep ({mm(p['jitters'])} ms) at {p['jitter_speed'] * 1e3:g} mm/s and "
           f"{JITTER_ZONE * 1e3:g} mm zones" if p["jitters"] else ""),
        "; stop-and-go (exact stop and 50 ms settling at every point) at each speed.",
        f"{p['runs']} simulated work objects per case, the same in every case (placement, production",
        "deviations, robot repeatability and kinematic errors, sensor noise); errors are RMS over runs and",
        "points of the translation error in the trained DOFs at the correction points. Run time: the",
        "fly-by (or stop-and-go) motion of the measurement program.",
    ]).replace(" ;", ";")


def _get(rows, mode, speed, zone, jitter) -> list:
    return next(r for r in rows if r[MODE] == mode and r[SPEED] == speed and r[ZONE] == zone
                and r[JITTER] == jitter)


def _jitter_rows(rows, speed: float) -> list:
    """The jitter sweep: fly-by rows at ``speed`` (mm/s) and the sweep's zone, by jitter."""
    sweep = [r for r in rows if r[MODE] == "fly-by" and r[ZONE] == JITTER_ZONE * 1e3 and r[SPEED] == speed]
    return sorted(sweep, key=lambda r: r[JITTER])


def _answer(rows, jitter0, js) -> tuple[str, ...]:
    flyby = [r for r in rows if r[MODE] == "fly-by" and r[JITTER] == jitter0]
    speeds = sorted({r[SPEED] for r in flyby})
    zones = sorted({r[ZONE] for r in flyby})
    v, z = (250.0 if 250.0 in speeds else speeds[0]), max(zones)
    big, exact = _get(rows, "fly-by", v, z, jitter0), _get(rows, "fly-by", v, 0.0, jitter0)
    out = [f"Compensation helps as soon as the zones are non-zero: at {v:g} mm/s with {z:g} mm zones "
           f"eq. 7 is off by {big[EQ7]:.3f} mm RMS, eq. 8 by {big[EQ8]:.3f} mm "
           f"({big[EQ7] / big[EQ8]:.1f} times less); with exact positioning (zone 0) they are "
           f"{exact[EQ7]:.3f} and {exact[EQ8]:.3f} mm."]
    worse = [r for r in rows if r[JOINT] > 1.1 * r[EQ8]]
    if worse:
        flagged = sum(r[FLAGGED] for r in rows)
        still = max(rows, key=lambda r: r[UNFLAGGED] / r[EQ8])
        out.append(f"At the correction points the joint estimate is more than 10 % worse than eq. 8 in "
                   f"{len(worse)} of {len(rows)} cases. Mostly it flagged correct measurements as outliers "
                   f"({flagged} point x work objects over all cases, the same work objects in every case: "
                   f"see the estimators study); without those points it is at most "
                   f"{change(still[UNFLAGGED], still[EQ8])} eq. 8 ({still[MODE]} at {still[SPEED]:g} mm/s"
                   + ("" if still[UNFLAGGED] < 1.1 * still[EQ8] else
                      ": its noise model charges speed x trigger timing along the motion also when the "
                      "robot stops, so it distrusts the points where the path turns to the next feature")
                   + ").")
    else:
        out.append(f"The joint estimate adds little at the correction points ({big[JOINT]:.3f} mm).")
    for zone in zones[1:] if len(speeds) > 1 else ():
        at = [_get(rows, "fly-by", s, zone, jitter0) for s in speeds]
        worst = max(at, key=lambda r: r[EQ7])
        eq8 = [r[EQ8] for r in at]
        out.append(f"Zone {zone:g} mm: eq. 7 up to {worst[EQ7]:.3f} mm (at {worst[SPEED]:g} mm/s), eq. 8 "
                   f"{min(eq8):.3f} to {max(eq8):.3f} mm over the speeds.")
    if len(speeds) > 1:
        slow, fast = (_get(rows, "fly-by", s, z, jitter0) for s in (speeds[0], speeds[-1]))
        out.append(f"Speed: from {speeds[0]:g} to {speeds[-1]:g} mm/s ({z:g} mm zones) the fly-by run "
                   f"shrinks from {slow[TIME]:.1f} s to {fast[TIME]:.1f} s while eq. 8 goes from "
                   f"{slow[EQ8]:.3f} to {fast[EQ8]:.3f} mm (the trigger latency and jitter act along the "
                   f"motion).")
    jit = _jitter_rows(rows, js)
    if len(jit) > 1:
        lo, hi = jit[0], jit[-1]
        out.append(f"Trigger jitter at {js:g} mm/s: {lo[JITTER]:g} ms gives eq. 8 {lo[EQ8]:.3f} mm, "
                   f"{hi[JITTER]:g} ms {hi[EQ8]:.3f} mm ({js * hi[JITTER] * 1e-3:.2f} mm of path at "
                   f"1-sigma, mostly along the seam, which is not corrected).")
    for s in speeds:
        stop, fly = _get(rows, "stop", s, 0.0, jitter0), _get(rows, "fly-by", s, z, jitter0)
        out.append(f"At {s:g} mm/s stop-and-go takes {stop[TIME]:.1f} s for {stop[EQ8]:.3f} mm, fly-by "
                   f"with {z:g} mm zones {fly[TIME]:.1f} s for {fly[EQ8]:.3f} mm with eq. 8 "
                   f"({fly[EQ7]:.3f} mm with eq. 7): {100 * (1 - fly[TIME] / stop[TIME]):.0f} % shorter.")
    return tuple(out)


def _figure(rows, jitter0, js):
    fig = new_figure(15.0, 4.6)
    ax1, ax2, ax3 = fig.subplots(1, 3)
    flyby = [r for r in rows if r[MODE] == "fly-by" and r[JITTER] == jitter0]
    speeds = sorted({r[SPEED] for r in flyby})
    colors = dict(zip(speeds, ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"), strict=False))
    for s in speeds:
        rs = sorted((r for r in flyby if r[SPEED] == s), key=lambda r: r[ZONE])
        z = [r[ZONE] for r in rs]
        ax1.plot(z, [r[EQ7] for r in rs], "--x", color=colors[s], label=f"eq. 7, {s:g} mm/s")
        ax1.plot(z, [r[EQ8] for r in rs], "-o", ms=4, color=colors[s], label=f"eq. 8, {s:g} mm/s")
    ax1.set(xlabel="fly-by zone radius [mm]", ylabel="RMS error at the correction points [mm]",
            title=f"Zone and speed (jitter {jitter0:g} ms)")
    jit = _jitter_rows(rows, js)
    for col, label, style in ((EQ7, "eq. 7", "--x"), (EQ8, "eq. 8", "-o"), (JOINT, "joint estimate", ":s")):
        ax2.plot([r[JITTER] for r in jit], [r[col] for r in jit], style, label=label)
    ax2.set(xlabel="trigger jitter, 1-sigma [ms]", ylabel="RMS error at the correction points [mm]",
            title=f"Trigger jitter ({js:g} mm/s, {JITTER_ZONE * 1e3:g} mm zones)")
    z = max(r[ZONE] for r in flyby)
    fly = [_get(rows, "fly-by", s, z, jitter0) for s in speeds]
    stop = [_get(rows, "stop", s, 0.0, jitter0) for s in speeds]
    ax3.plot([r[TIME] for r in fly], [r[EQ8] for r in fly], "-o", label=f"fly-by {z:g} mm zones, eq. 8")
    ax3.plot([r[TIME] for r in fly], [r[EQ7] for r in fly], "--x", label=f"fly-by {z:g} mm zones, eq. 7")
    ax3.plot([r[TIME] for r in stop], [r[EQ8] for r in stop], "-s", label="stop-and-go (eq. 7 = eq. 8)")
    for r, offset in [(r, (4, 5)) for r in fly] + [(r, (-8, -13)) for r in stop]:
        ax3.annotate(f"{r[SPEED]:g}", (r[TIME], r[EQ8]), textcoords="offset points", xytext=offset,
                     fontsize=7)
    ax3.set(xlabel="measurement run time [s]", ylabel="RMS error at the correction points [mm]",
            title="Run time vs accuracy (labels: speed in mm/s)")
    for ax in (ax1, ax2, ax3):
        ax.set_ylim(bottom=0.0)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return fig


def main(argv: list[str] | None = None) -> int:
    """``pathcorr study compensation [--quick] [--out DIR] [--seed N]``."""
    return study_cli(NAME, run, argv)


if __name__ == "__main__":
    sys.exit(main())
