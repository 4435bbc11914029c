"""Benchmark: Monte-Carlo measurement runs of the default cell on the simulator.

Prints a table (runs/s, ms per run) for the full simulated measurement run (a new work
object per run, the cell's robots kept; fly-by motion planned once per program; true
kinematics, profiles) and, in the same process, the baseline: the same run's profiles
alone (sensor simulation, one batch per feature), and the ratio between them.
Run: ``python benchmarks/simulation.py [--runs N]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pathcorr.cell.loader import load_cell
from pathcorr.sensor.laser import simulate_profiles
from pathcorr.simulation.runs import plan_measurement, simulate_measurement_run
from pathcorr.simulation.truth import draw_robots, draw_truth
from pathcorr.texttables import table


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    args = parser.parse_args(argv)
    cell = load_cell()
    rng = np.random.default_rng(0)
    robots = draw_robots(cell, rng)
    t0 = time.perf_counter()
    plan = plan_measurement(cell)
    plan_time = time.perf_counter() - t0
    simulate_measurement_run(cell, draw_truth(cell, rng, robots), rng, plan=plan)  # warm-up

    t0 = time.perf_counter()
    for _ in range(args.runs):
        simulate_measurement_run(cell, draw_truth(cell, rng, robots), rng, plan=plan)
    full = time.perf_counter() - t0

    T = np.stack([p.T_wobj_feature for p in cell.measurement.points])
    names = np.array([p.feature for p in cell.measurement.points])
    t0 = time.perf_counter()
    for _ in range(args.runs):
        for f in cell.workobject.features:
            idx = names == f.name
            simulate_profiles(T[idx], f.section, cell.sensor.spec, rng)
    floor = time.perf_counter() - t0

    n = len(cell.measurement.points)
    print(f"default cell: {n} correction points, {cell.sensor.spec.n_points} points per profile, "
          f"{args.runs} runs, one core")
    print(table(["what", "runs/s", "ms/run", "total [s]"], [
        ["measurement run (truth + true FK + profiles)", args.runs / full, 1e3 * full / args.runs, full],
        ["baseline: profiles only", args.runs / floor, 1e3 * floor / args.runs, floor],
    ]))
    print(f"ratio full / profiles-only: {full / floor:.2f}; "
          f"planning the program once: {plan_time * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
