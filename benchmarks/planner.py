"""Benchmark: the planner on N = 500 path points x 3 robots (default cell, dense programs).

Run from the repository root as a module (as a script its name would shadow the
``planner`` package); it pins itself to one CPU:

    .venv/bin/python -m benchmarks.planner [--points 500] [--repeats 20] [--full]

The default cell's three application robots get synthetic programs of N points each
along the sill (weld1, clean1) and the roof (inspect1), all with the weld robot's limits
(5 mm, 2 deg, 30 mm/m). The estimate is the real joint estimate of one simulated run
(:func:`pathcorr.simulation.job.run_job`) with its work-object rotation about z set to 0 ("no limit
binds") or to the angle at which 10 % of all points exceed a per-point limit (a conveyor
placement error: the correction grows along the features until the translation limit
binds at their ends).

Printed (medians): the whole :func:`planner.distribute` over the three robots with
either QP backend; per robot the limits re-solve with cvxpy + Clarabel (compiled DPP
problems, binding segments only) against Clarabel's own API on the same segments in the
same run (the floor), their ratio, and the linearised kinematic check; then the CasADi
NLP per point (ipopt, warm-started at the nominal joints). ``--full`` also times the
whole N-point QP (one segment) in both backends (the cvxpy compile takes a while).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from collections.abc import Callable

import numpy as np

from pathcorr.cell.loader import load_cell
from pathcorr.cell.model import ApplicationProgram, Cell, PathPoint, nominal_tcp_on_feature
from pathcorr.simulation.job import run_job
from pathcorr.texttables import table
from planner.distribute import distribute, plan_cell, point_estimates
from planner.limits import limit_metric
from planner.segments import point_violations


def dense_cell(cell: Cell, n: int) -> Cell:
    """The cell with each application program replaced by ``n`` points along one feature."""
    weld = cell.robot("weld1")
    robots = tuple(dataclasses.replace(r, limits=weld.limits) if r.role != "measure" else r
                   for r in cell.robots)
    programs = []
    for name, robot, feature, start, stop in (("weld", "weld1", "sill", 0.03, 1.17),
                                              ("clean", "clean1", "sill", 0.03, 1.17),
                                              ("inspect", "inspect1", "roof", 0.03, 1.07)):
        f = cell.workobject.feature(feature)
        points = []
        for k, at in enumerate(np.linspace(start, stop, n)):
            T_feature = f.frame_at(float(at))
            points.append(PathPoint(f"P{k + 1:03d}", feature, float(at),
                                    nominal_tcp_on_feature(T_feature, np.zeros(3)), T_feature))
        programs.append(ApplicationProgram(name, robot, tuple(points)))
    return dataclasses.replace(cell, robots=robots, applications=tuple(programs))


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn()`` in ms over ``repeats`` calls (after one warm-up)."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def placed(estimate, angle: float):
    """The estimate with its work-object rotation about z set to ``angle`` rad (a conveyor
    placement error whose correction grows along the features)."""
    theta = np.array(estimate.theta, copy=True)
    theta[5] = angle
    return dataclasses.replace(estimate, theta=theta)


def binding_fraction(plan, estimate) -> float:
    """Fraction of all program points whose estimate is beyond a per-point limit."""
    bad = [point_violations(point_estimates(pp, estimate)[0], pp.robot.limits) for pp in plan.programs]
    return float(np.mean(np.concatenate(bad)))


def angle_for(plan, estimate, fraction: float) -> float:
    """The z rotation (rad) at which ``fraction`` of the points exceed a limit (bisection)."""
    lo, hi = 0.0, 0.05
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if binding_fraction(plan, placed(estimate, mid)) < fraction else (lo, mid)
    return hi


def limits_rows(case: str, plans: dict, est, repeats: int) -> list[list[str]]:
    """Per robot: the limits re-solve in both backends on the same run, and the linear check."""
    out = []
    tables = distribute(plans["cvxpy"], est)
    for pp, pf in zip(plans["cvxpy"].programs, plans["clarabel"].programs, strict=True):
        c, cov = point_estimates(pp, est)
        linked = np.ones(c.shape[0] - 1, dtype=bool)
        res = pp.limits.solve(c, cov, linked)
        t_cvx = median_ms(lambda pp=pp, c=c, cov=cov, linked=linked: pp.limits.solve(c, cov, linked), repeats)
        t_cla = median_ms(lambda pf=pf, c=c, cov=cov, linked=linked: pf.limits.solve(c, cov, linked), repeats)
        t_lin = median_ms(lambda pp=pp, c=c: pp.feasibility.needs_nlp(c), repeats)
        statuses = tables[pp.program.name].statuses
        out.append([case, pp.robot.name, f"{tables[pp.program.name].solve_time * 1e3:.1f}",
                    f"{int(point_violations(c, pp.robot.limits).sum())}",
                    f"{len(res.segments)}/{sum(b - a for a, b in res.segments)}/{res.solves}",
                    f"{t_cvx:.2f}", f"{t_cla:.2f}", f"{t_cvx / t_cla:.1f}" if res.solves else "-",
                    f"{t_lin * 1e3:.0f}",
                    " ".join(f"{k}={statuses.count(k)}" for k in ("ok", "clipped", "rejected", "predicted")
                             if statuses.count(k))])
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--full", action="store_true", help="also time the whole N-point QP")
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    base = load_cell()
    cell = dense_cell(base, args.points)
    estimate = run_job(base).run.estimate
    start = time.perf_counter()
    plans = {b: plan_cell(cell, backend=b) for b in ("cvxpy", "clarabel")}
    print(f"plan_cell (both backends): {time.perf_counter() - start:.2f} s; N = {args.points} points x "
          f"{len(cell.applications)} robots, {args.repeats} repeats, one core\n")
    cases = {"no limit binds": placed(estimate, 0.0),
             "10 % bind": placed(estimate, angle_for(plans["cvxpy"], estimate, 0.10))}
    totals, rows = [], []
    for case, est in cases.items():
        for b, plan in plans.items():
            t = median_ms(lambda est=est, plan=plan: distribute(plan, est), args.repeats)
            totals.append([case, b, f"{binding_fraction(plan, est) * 100:.1f}", f"{t:.1f}"])
        rows += limits_rows(case, plans, est, args.repeats)
    print("Whole planning step, distribute() over the three robots:")
    print(table(["case", "QP backend", "points beyond a limit %", "median ms"], totals))
    print("\nPer robot (cvxpy plan; limits re-solved on the same run in both backends):")
    print(table(["case", "robot", "table ms", "beyond", "segs/pts/solves", "limits cvxpy ms",
                 "limits clarabel ms", "ratio", "lin. check us", "statuses"], rows))

    nlp_rows = []
    for pp in plans["cvxpy"].programs:
        c, cov = point_estimates(pp, estimate)
        feas = pp.feasibility
        W = limit_metric(cov, pp.robot.limits)
        times, reached = [], 0
        for i in np.linspace(0, feas.n - 1, 20).astype(int):
            start = time.perf_counter()
            reached += feas.solve(int(i), c[i], W[i], None, None).reached
            times.append(time.perf_counter() - start)
        nlp_rows.append([pp.robot.name, f"{1e3 * np.median(times):.2f}", f"{1e3 * np.max(times):.2f}",
                         f"{reached}/{len(times)}"])
    print("\nCasADi NLP (ipopt) per point, 20 points per robot:")
    print(table(["robot", "median ms", "max ms", "reached"], nlp_rows))

    if args.full:
        full = []
        for backend, plan in plans.items():
            pp = plan.programs[0]
            c, cov = point_estimates(pp, cases["10 % bind"])
            whole, linked = [(0, c.shape[0])], np.ones(c.shape[0] - 1, dtype=bool)
            start = time.perf_counter()
            pp.limits._solve_group(whole, c, cov, linked)
            first = time.perf_counter() - start
            t = median_ms(lambda pp=pp, c=c, cov=cov, whole=whole, linked=linked:
                          pp.limits._solve_group(whole, c, cov, linked), max(3, args.repeats // 4))
            full.append([backend, f"{first * 1e3:.0f}", f"{t:.1f}"])
        print(f"\nThe whole {args.points}-point QP of weld1 as one segment:")
        print(table(["backend", "first solve (compile) ms", "re-solve ms"], full))


if __name__ == "__main__":
    main()
