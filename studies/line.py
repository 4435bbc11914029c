"""Study ``line``: a multi-station line, accuracy at each station against the number of re-finds.

The default line (``cells/default-line.toml``, docs/lines.md): the side panel is measured at
its first station and carried to two more, where it is clamped again. At each downstream
station three ways to its robots' tables are compared on the same simulated work objects,
applied by that station's own robots in its true world: re-finding the placement with the
first k of the station's re-finds against the carried shape (:mod:`estimation.line`),
carrying the measurement station's tables unchanged, and a full measurement run at the
station. The cycle time each costs at the station is the re-finds' time (the assumed
durations below) plus the solve, or the measurement run's motion.
"""

from __future__ import annotations

import sys

import numpy as np

from pathcorr.line.loader import load_line
from pathcorr.simulation.line_job import LineJob, pooled
from studies.common import StudyResult, new_figure, plain_log_axes, progress, study_cli

NAME = "line"
FULL = {"runs": 40, "all_counts": True}
QUICK = {"runs": 2, "all_counts": False}
REFIND_SECONDS = {"touch": 2.5, "laser": 0.6, "point": 1.0}
"""Assumed duration (s) of one re-find: a touch search (approach, search, retract), a laser
feature taken on the way, a 3-D point with a camera or probe."""
STATION, PROGRAM, METHOD, REFINDS, ERROR, PREDICTED, RATIO, VS_FULL, CYCLE, ROWS = range(10)


def _counts(job: LineJob, all_counts: bool) -> dict[str, tuple[int, ...]]:
    out = {}
    for st in job.line.downstream:
        m = len(st.refinds)
        out[st.name] = tuple(range(1, m)) if all_counts else (max(1, m // 2),)
    return out


def run(quick: bool, seed: int) -> StudyResult:
    p = QUICK if quick else FULL
    line = load_line()
    job = LineJob(line, seed=seed)
    counts = _counts(job, p["all_counts"])
    runs = []
    with progress(p["runs"], NAME) as bar:
        for _ in range(p["runs"]):
            runs.append(job.run(full=True, counts=counts))
            bar.update(1)
    motion = job.sensor.plan.motion_time
    rows = []
    for st in line.downstream:
        solve = float(np.median([next(s for s in r.stations if s.station == st.name).estimate.solve_time
                                 for r in runs]))
        for prog in st.programs:
            full_rms = pooled(runs, st.name, prog, "full")[0]
            methods = [(f"refind {k}", k) for k in counts[st.name]] + [("refind", len(st.refinds))]
            for method, k in methods + [("carry", 0), ("full", 0)]:
                obs, pred, n = pooled(runs, st.name, prog, method)
                label = "re-find" if method.startswith("refind") else method
                cycle = (sum(REFIND_SECONDS[r.kind] for r in st.refinds[:k]) + solve if label == "re-find"
                         else motion if method == "full" else 0.0)
                rows.append((st.name, prog, label, k, obs * 1e3, pred * 1e3, obs / pred,
                             100.0 * (obs / full_rms - 1.0), cycle, n))
    return StudyResult(
        name=NAME, title="A line: re-finding the placement at each station against the carried shape",
        quick=quick, seed=seed,
        question=("At each downstream station of a line, how accurate are the corrections from a few "
                  "re-find measurements combined with the shape measured upstream, against carrying the "
                  "corrections unchanged and against measuring the work object again at that station, "
                  "and what does each cost in cycle time?"),
        setup=_setup(line, p["runs"], motion),
        answer=_answer(rows, line),
        headers=("station", "program", "tables from", "re-finds", "applied error RMS [mm]",
                 "predicted RMS [mm]", "observed / predicted", "vs full re-measurement [%]",
                 "cycle time at the station [s]", "rows"),
        rows=tuple(rows), figure=_figure(rows, line))


def _setup(line, runs: int, motion: float) -> str:
    parts = [f"The default line {line.name!r}: {line.description}."]
    for st in line.downstream:
        parts.append(
            f"Station {st.name!r}: fixture 1-sigma {st.placement_sigma[0] * 1e3:g} mm / "
            f"{np.degrees(st.placement_sigma[3]):g} deg per axis, shape change since the previous station "
            f"{st.deformation_sigma[0] * 1e3:g} mm / {np.degrees(st.deformation_sigma[3]):g} deg (OU, "
            f"{line.deformation_length * 1e3:g} mm), re-finds "
            + ", ".join(f"{r.name} ({r.kind}, {r.feature} at {r.at * 1e3:g} mm, {r.noise * 1e3:g} mm)"
                        for r in st.refinds) + ".")
    parts.append(
        f"{runs} simulated work objects; each station has its own robots (the cell's models, own "
        "kinematic errors); applied error: 3-D at every applied table row, the robots' own errors "
        "included, against the simulator's truth; predicted: the table's covariance plus the robot's "
        "accuracy. 're-find k' uses the station's first k re-finds (unseen pose DOFs from the fixture "
        f"prior). Cycle time: re-finds {', '.join(f'{k} {v:g} s' for k, v in REFIND_SECONDS.items())} "
        f"(assumed) plus the solve; a full re-measurement costs the measurement run ({motion:.1f} s of "
        "motion) and a sensor robot at the station; carrying costs nothing.")
    return " ".join(parts)


def _answer(rows, line) -> tuple[str, ...]:
    out = []
    for st in line.downstream:
        for prog in st.programs:
            mine = [r for r in rows if r[STATION] == st.name and r[PROGRAM] == prog]
            ref = next(r for r in mine if r[METHOD] == "re-find" and r[REFINDS] == len(st.refinds))
            carry = next(r for r in mine if r[METHOD] == "carry")
            full = next(r for r in mine if r[METHOD] == "full")
            out.append(
                f"{st.name} / {prog}: with its {len(st.refinds)} re-finds the applied error is "
                f"{ref[ERROR]:.3f} mm RMS ({ref[VS_FULL]:+.0f} % against {full[ERROR]:.3f} mm of a full "
                f"re-measurement, {carry[ERROR] / ref[ERROR]:.1f}x better than carrying, {carry[ERROR]:.3f} "
                f"mm), observed / predicted {ref[RATIO]:.2f}, for {ref[CYCLE]:.1f} s at the station "
                f"against {full[CYCLE]:.1f} s of measurement motion.")
            fewer = [r for r in mine if r[METHOD] == "re-find" and r[REFINDS] < len(st.refinds)]
            if fewer:
                out.append(f"{st.name} / {prog} with fewer re-finds: " + ", ".join(
                    f"{r[REFINDS]}: {r[ERROR]:.3f} mm (obs/pred {r[RATIO]:.2f})" if r[ROWS] else
                    f"{r[REFINDS]}: no row applied (the predicted 1-sigma is beyond the robot's tolerance)"
                    for r in fewer) + ".")
    return tuple(out)


def _figure(rows, line):
    fig = new_figure(4.0 * len(line.downstream), 3.4)
    axes = fig.subplots(1, len(line.downstream), squeeze=False)[0]
    for ax, st in zip(axes, line.downstream, strict=True):
        for i, prog in enumerate(st.programs):
            mine = [r for r in rows if r[STATION] == st.name and r[PROGRAM] == prog]
            ref = sorted((r for r in mine if r[METHOD] == "re-find"), key=lambda r: r[REFINDS])
            color = f"C{i}"
            ax.plot([r[REFINDS] for r in ref], [r[ERROR] for r in ref], "o-", color=color,
                    label=f"{prog}: re-find")
            ax.plot([r[REFINDS] for r in ref], [r[PREDICTED] for r in ref], "x:", color=color,
                    label=f"{prog}: predicted")
            full = next(r for r in mine if r[METHOD] == "full")
            carry = next(r for r in mine if r[METHOD] == "carry")
            ax.axhline(full[ERROR], color=color, ls="--", lw=1, label=f"{prog}: full re-measurement")
            ax.axhline(carry[ERROR], color=color, ls="-.", lw=1, label=f"{prog}: carried unchanged")
        ax.set_yscale("log")
        plain_log_axes(ax)
        ax.set_xticks(range(1, len(st.refinds) + 1))
        ax.set_xlabel("re-finds used")
        ax.set_ylabel("applied 3-D error RMS [mm]")
        ax.set_title(f"station {st.name}")
        ax.legend(fontsize=6)
    return fig


def main(argv: list[str] | None = None) -> int:
    return study_cli(NAME, run, argv)


if __name__ == "__main__":
    sys.exit(main())
