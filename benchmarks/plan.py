"""Benchmark: the whole plan of one run, estimate + limits + distribution, 500 points x 3 robots.

Run from the repository root as a module; it pins itself to one CPU:

    .venv/bin/python -m benchmarks.plan [--points 500] [--repeats 30]

Issue 20's target: <= 10 ms median on one core when no limit binds, <= 40 ms when 10 %
of the points bind. Per repeat, timed together:

* the joint estimate of a synthetic run of N = ``--points`` correction points
  (:mod:`estimation.synthetic`, three features, default settings (huber), the program's
  prior prepared as a station keeps it: :func:`estimation.prepare_prior`);
* :func:`planner.distribute.distribute` of the default cell with its three application
  programs replaced by N path points each (:func:`benchmarks.planner.dense_cell`), for the
  real joint estimate of one simulated run of the default cell with its work-object
  rotation about z set to 0 ("no limit binds") or to the angle at which 10 % of the points
  exceed a per-point limit (:func:`benchmarks.planner.angle_for`).

Baseline, in the same run and interleaved with it (the machine's speed varies by 2x within
minutes): the same distribution on a plan without its per-program caches
(``ProgramPlan.prediction = None``: the bridge coefficients and the pose Jacobian at the
path points computed again every run, as before 2026-12-18); the ratio is printed. Medians
with the 10th-90th percentile spread over the repeats, and the load average.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from collections.abc import Callable

import numpy as np

from benchmarks.planner import angle_for, binding_fraction, dense_cell, placed
from estimation import EstimationSettings, estimate, prepare_prior
from estimation.synthetic import make_layout, sample
from pathcorr.cell.loader import load_cell
from pathcorr.simulation.job import run_job
from pathcorr.texttables import table
from planner.distribute import distribute, plan_cell

TARGETS_MS = {"no limit binds": 10.0, "10 % bind": 40.0}


def interleaved(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, np.ndarray]:
    """Wall ms of each candidate per repeat, the candidates in turn (after one warm-up each)."""
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[k].append(1e3 * (time.perf_counter() - start))
    return {k: np.array(v) for k, v in times.items()}


def spread(t: np.ndarray) -> str:
    """Median [10th-90th percentile] ms."""
    lo, mid, hi = np.percentile(t, [10, 50, 90])
    return f"{mid:.2f} [{lo:.2f}-{hi:.2f}]"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    base = load_cell()
    plan = plan_cell(dense_cell(base, args.points))
    bare = dataclasses.replace(plan, programs=tuple(dataclasses.replace(p, prediction=None)
                                                    for p in plan.programs))
    job_estimate = run_job(base).run.estimate
    problem, _ = sample(np.random.default_rng(20), make_layout(args.points))
    prior, settings = prepare_prior(problem), EstimationSettings()
    cases = {"no limit binds": placed(job_estimate, 0.0),
             "10 % bind": placed(job_estimate, angle_for(plan, job_estimate, 0.10))}
    rows, notes = [], []
    for case, est in cases.items():
        assert all(a.rows == b.rows for a, b in zip(distribute(plan, est).values(),  # the same tables
                                                    distribute(bare, est).values(), strict=True))
        before = os.getloadavg()[0]
        t = interleaved({
            "plan": lambda est=est: (estimate(problem, settings, prior), distribute(plan, est)),
            "estimate": lambda: estimate(problem, settings, prior),
            "distribute": lambda est=est: distribute(plan, est),
            "distribute, no cache (baseline)": lambda est=est: distribute(bare, est)}, args.repeats)
        ratio = np.median(t["distribute, no cache (baseline)"]) / np.median(t["distribute"])
        target = TARGETS_MS[case]
        rows.append([case, f"{100 * binding_fraction(plan, est):.1f}", spread(t["plan"]),
                     spread(t["estimate"]), spread(t["distribute"]),
                     spread(t["distribute, no cache (baseline)"]), f"{ratio:.2f}",
                     f"{target:g}", "met" if np.median(t["plan"]) <= target else "not met",
                     f"{before:.2f} -> {os.getloadavg()[0]:.2f}"])
    print(f"N = {args.points} correction points (estimate) and {args.points} path points x "
          f"{len(plan.programs)} robots (distribute), {args.repeats} repeats, one core; "
          "ms: median [10th-90th percentile]\n")
    print(table(["case", "points beyond a limit %", "plan = estimate + distribute", "estimate", "distribute",
                 "distribute, no cache (baseline)", "baseline / cached", "target ms", "target",
                 "load 1 min"], rows))
    print("\n".join(notes))


if __name__ == "__main__":
    main()
