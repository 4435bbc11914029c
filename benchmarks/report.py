"""Benchmark: the page of a 500-point run (issue 19: under 2 s on one core).

Run from the repository root as a module; it pins itself to one CPU:

    .venv/bin/python -m benchmarks.report [--points 500] [--repeats 5]

The run: the default cell's joint estimate of one simulated run
(:func:`pathcorr.simulation.job.run_job`), predicted (:meth:`estimation.Estimate.predict`) at
N correction points spread evenly over the cell's features, with N-point programs for each of
the three application robots (:func:`benchmarks.planner.dense_cell`) whose tables hold the
predicted corrections and 1-sigma; every 20th correction point and table row is flagged, so
the page draws its rings and reasons too. Timed (median): building the view, writing the page
(HTML text and file), and the same for the default run itself; the baseline is writing the
same number of bytes with ``Path.write_text``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.planner import dense_cell, median_ms
from pathcorr.cell.loader import load_cell
from pathcorr.report.files import write_run_page
from pathcorr.report.sources import view_of_job
from pathcorr.report.view import view_of_run
from pathcorr.simulation.job import run_job
from pathcorr.texttables import table
from planner.table import CorrectionRow, CorrectionTable


def dense_points(cell, n: int):
    """The cell with ``n`` correction points spread over its features (the first point's DOFs)."""
    template = cell.measurement.points[0]
    feats = cell.workobject.features
    share = np.array([f.length for f in feats])
    counts = np.maximum(1, np.round(n * share / share.sum()).astype(int))
    counts[-1] += n - counts.sum()
    points = []
    for f, k in zip(feats, counts, strict=True):
        for j, at in enumerate(np.linspace(0.02 * f.length, 0.98 * f.length, k)):
            T_f = f.frame_at(float(at))
            T_tcp = T_f @ np.linalg.inv(template.T_wobj_feature) @ template.T_wobj_tcp
            points.append(dataclasses.replace(template, name=f"{f.name[:2].upper()}{j + 1:03d}",
                                              feature=f.name, at=float(at), T_wobj_tcp=T_tcp,
                                              T_wobj_feature=T_f))
    return dataclasses.replace(cell, measurement=dataclasses.replace(cell.measurement, points=tuple(points)))


def predicted(estimate, cell, points):
    index = {f.name: i for i, f in enumerate(cell.workobject.features)}
    return estimate.predict(np.array([index[p.feature] for p in points]), np.array([p.at for p in points]),
                            np.array([p.T_wobj_tcp[:3, 3] for p in points]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    base = load_cell()
    job = run_job(base)
    est = job.run.estimate
    cell = dense_points(dense_cell(base, args.points), args.points)
    mean, cov = predicted(est, cell, cell.measurement.points)
    tables = {}
    for prog in cell.applications:
        m, c = predicted(est, cell, prog.points)
        sigma = np.sqrt(np.linalg.eigvalsh(c[:, :3, :3])[:, -1])
        rows = tuple(CorrectionRow(p.name, k, "flagged" if k % 20 == 7 else "ok", m[k], float(sigma[k]))
                     for k, p in enumerate(prog.points))
        tables[prog.name] = CorrectionTable(prog.robot, prog.name, "wobj", "generic", rows, 0.0)
    n = len(cell.measurement.points)
    flags = [["outlier"] if i % 20 == 3 else [] for i in range(n)]
    condition = np.full(n, 3.0)
    consistency = job.run.consistency.summary() if job.run.consistency else None

    def view():
        return view_of_run("benchmark", cell, mean, cov, est.theta, est.T_cov, tables, condition, flags,
                           consistency)

    with tempfile.TemporaryDirectory() as tmp:
        v = view()
        size = write_run_page(v, tmp, "dense").stat().st_size
        text = "x" * size
        rows = [
            ["view (N points, 3 x N rows)", median_ms(view, args.repeats)],
            ["page written (HTML + file)", median_ms(lambda: write_run_page(v, tmp, "dense"), args.repeats)],
            ["view + page: the whole report", median_ms(lambda: write_run_page(view(), tmp, "dense"),
                                                       args.repeats)],
            ["default run (42 points): view + page",
             median_ms(lambda: write_run_page(view_of_job(job), tmp, "default"), args.repeats)],
            [f"baseline: write_text of {size / 1e6:.2f} MB",
             median_ms(lambda: Path(tmp, "plain.txt").write_text(text), args.repeats)],
        ]
    print(f"report of a run with {n} correction points and 3 programs x {args.points} rows, one core "
          f"(median of {args.repeats}); page {size / 1e6:.2f} MB")
    print(table(["what", "time [ms]"], rows))
    print(f"whole report / baseline write: {rows[2][1] / max(rows[4][1], 1e-9):.0f}x; "
          f"budget 2000 ms: {'met' if rows[2][1] < 2000 else 'NOT met'}")


if __name__ == "__main__":
    main()
