"""Benchmark: the limits QP on the property test's degenerate instances, many more of them.

Run from the repository root as a module (as a script its name would shadow the
``planner`` package):

    .venv/bin/python -m benchmarks.limits_degenerate [--instances 2000] [--rates property|log]

Instance ``k`` draws the property test's parameters
(``tests/test_planner_robust.py::test_random_instances_are_solved_within_the_tolerance``)
from ``random.Random(k)``: seed, 2-14 points, full / rank-deficient / near-singular
covariances, half the path steps of length 0 or not, one DOF limited to 0 or not, and the
rate limit as drawn, 1e-6, 1e-9 or 0 m/m (``--rates property``) or log-uniform in
1e-10 .. 1e-4 m/m (``--rates log``: every rate bound from 0.1 nm to 10 um per 5 mm of
limit). Each is solved with both QP backends (:data:`planner.segment_qp.BACKENDS`).

Printed per backend: instances with a failed point or a violation beyond
:data:`planner.segment_rescue.FEASIBILITY` (the property test's failures), with their
parameters; instances solved only at a coarse tied level
(:data:`planner.segment_merge.COARSE`); against the independent whole-problem solve
(``tests/test_planner_limits.py`` ``reference``, full covariances): the largest deviation
(m, rad), the instances beyond 1e-6 and the largest objective excess over the reference
(negative: the reference is the worse one); the median and largest time per instance.
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_planner_limits import reference  # noqa: E402
from test_planner_robust import objective, transformed, violation_lu  # noqa: E402

from planner.limits import LimitsProblem  # noqa: E402
from planner.segment_qp import BACKENDS, SegmentSolvers  # noqa: E402
from planner.segment_rescue import FEASIBILITY  # noqa: E402

OFF_REFERENCE = 1e-6
"""m, rad: the tolerance of tests/test_planner_limits.py against the reference."""


def parameters(k: int, rates: str) -> dict:
    """The property test's parameters of instance ``k`` (``rates``: "property" or "log")."""
    r = random.Random(k)
    p = dict(seed=r.randint(0, 2**31), n=r.randint(2, 14), cov_kind=r.choice(["full", "rank", "near"]),
             zero_steps=r.random() < 0.5)
    p["rate"] = r.choice([None, 1e-6, 1e-9, 0.0]) if rates == "property" else 10 ** r.uniform(-10, -4)
    p["zero_dof"] = r.random() < 0.5
    return p


def run(instances: int, rates: str) -> None:
    solvers = {b: SegmentSolvers(b) for b in BACKENDS}
    failed = {b: [] for b in BACKENDS}
    tied = {b: 0 for b in BACKENDS}
    off = {b: 0 for b in BACKENDS}
    deviation = {b: 0.0 for b in BACKENDS}
    excess = {b: -np.inf for b in BACKENDS}
    times = {b: [] for b in BACKENDS}
    for k in range(instances):
        p = parameters(k, rates)
        limits, distance, c, cov, linked = transformed(**p)
        expected = None
        for b, s in solvers.items():
            start = time.perf_counter()
            result = LimitsProblem(limits, distance, s).solve(c, cov, linked)
            times[b].append(time.perf_counter() - start)
            tied[b] += result.tied > 0
            if result.failed.any() or violation_lu(result.correction, limits, distance, linked) > FEASIBILITY:
                failed[b].append((k, p))
                continue
            if p["cov_kind"] != "full" or not result.segments:
                continue
            if expected is None:
                try:
                    expected = reference(limits, distance, c, cov, linked)
                except AssertionError:  # the reference did not solve: nothing to compare
                    break
            d = float(np.abs(result.correction - expected).max())
            deviation[b] = max(deviation[b], d)
            off[b] += d > OFF_REFERENCE
            excess[b] = max(excess[b], objective(result.correction, c, cov, limits)
                            / objective(expected, c, cov, limits) - 1.0)
    print(f"{instances} instances, rates {rates}")
    print(f"{'backend':9} {'failed':>6} {'tied':>5} {'max dev vs ref':>15} {'> 1e-6':>6} "
          f"{'objective vs ref':>17} {'median ms':>9} {'max ms':>7}")
    for b in BACKENDS:
        print(f"{b:9} {len(failed[b]):6d} {tied[b]:5d} {deviation[b]:15.1e} {off[b]:6d} {excess[b]:+17.1e} "
              f"{1e3 * np.median(times[b]):9.1f} {1e3 * max(times[b]):7.0f}")
    for b in BACKENDS:
        for k, p in failed[b]:
            print(f"  failed ({b}): instance {k} {p}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=2000)
    parser.add_argument("--rates", choices=("property", "log"), default="property")
    args = parser.parse_args()
    run(args.instances, args.rates)


if __name__ == "__main__":
    main()
