"""Benchmark: the joint estimate (GTSAM) against the scipy sparse floor, N = 50 .. 2000.

Run from the repository root as a module (as a script its own name would shadow the
``estimation`` package); it pins itself to one CPU:

    .venv/bin/python -m benchmarks.estimation [--sizes 50 200 500 2000] [--repeats 20]

For each N, one synthetic run (three features, (y, z, rx)-like masks, placement drawn
from 2 mm / 1 mrad) is solved repeatedly; medians are printed in ms:

* ``build / solve / marg``: one Gauss-Newton step by hand: the graph (prior graph,
  linearised measurement factors), GTSAM's sequential elimination with the Bayes net's
  blocks read and back-substituted, and all marginals (selected inversion, correction
  covariances);
* ``gtsam.Marginals``: GTSAM's own route to the marginals of all variables of the same graph
  (two points each, :mod:`estimation.keys`, and the pose), for comparison (no neighbour
  blocks between variables, no pose cross blocks);
* ``estimate none``: the full :func:`estimation.estimate`, linear-Gaussian, from scratch
  (GTSAM calls in brackets); ``prepared none / huber``: the same with the program-only
  prior graph built beforehand (:func:`estimation.prepare_prior`), as for repeated runs
  of one robot program; ``back to back``: ``prepared none`` repeated alone, run after run
  (as a station solves consecutive runs; the interleaved columns share the caches with the
  other candidates); ``in GTSAM``: of that, the mean time inside GTSAM's compiled calls
  (cProfile, :mod:`benchmarks.native`), the floor no Python-side work removes;
* ``scipy``: build + ``spsolve`` of the normal equations of the same linearised problem,
  mean only (:mod:`estimation.baseline`): the floor; ``ratio`` = estimate none / scipy,
  ``ratio prep.`` = prepared none / scipy.

For N = 500 a last line states the prepared figures against the target (<= 10 ms on one
core) beside the floor of the same run: the machine's speed varies, the floor shows by how
much.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import gtsam
import numpy as np

from benchmarks.native import native_seconds
from estimation import EstimationSettings, estimate, prepare_prior
from estimation import graph as gtsam_graph
from estimation.baseline import sparse_step
from estimation.factors import factor_groups, measurement_factors
from estimation.keys import pose_key
from estimation.linearised import linearise_measurements, linearise_pose
from estimation.marginals import posterior_covariances
from estimation.model import pose_correction_jacobian, whiten_measurements
from estimation.prior import build_chain
from estimation.synthetic import make_layout, sample

TARGET_N, TARGET_MS = 500, 10.0
"""The issue's speed target: build + solve + all marginals of N = 500 points."""


def interleaved_ms(fns: dict[str, Callable[[], object]],
                   repeats: int) -> tuple[dict[str, float], dict[str, object]]:
    """Median wall time (ms) of each ``fn()`` over ``repeats`` rounds, and its last result.

    The candidates take turns within each round, so a change of machine load hits all of
    them alike (the machine is shared).
    """
    times: dict[str, list[float]] = {name: [] for name in fns}
    results: dict[str, object] = {}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            results[name] = fn()
            times[name].append(time.perf_counter() - start)
    return {name: 1e3 * float(np.median(t)) for name, t in times.items()}, results


def bench(n: int, repeats: int, rng: np.random.Generator) -> dict[str, float | str]:
    """All timings for one problem size ``n``."""
    problem, _ = sample(rng, make_layout(n, rotations=True, placement_sigma=(2e-3, 1e-3)))
    everyone = np.arange(int(problem.measured.any(axis=1).sum()))
    chain = build_chain(problem)
    ordering = gtsam_graph.elimination_ordering(n)

    def build():
        meas = whiten_measurements(problem)
        lin = linearise_measurements(meas, linearise_pose(np.zeros(6), problem.p_wobj),
                                     np.ones(everyone.size))
        groups = factor_groups(meas, chain)
        linear = gtsam_graph.assemble(gtsam_graph.prior_graph(problem, chain),
                                      measurement_factors(meas, lin, groups, n,
                                                          np.arange(groups.size)))
        return linear, gtsam.VariableIndex(linear)

    linear, index = build()
    solution = gtsam_graph.solve(linear, chain, ordering, index)

    def marginals():
        return posterior_covariances(solution.blocks, chain,
                                     pose_correction_jacobian(solution.theta, problem.p_wobj))

    def gtsam_marginals():
        m = gtsam.Marginals(linear, solution.bayes_net.optimize())
        return [m.marginalCovariance(k) for k in range(pose_key(n) + 1)]

    prior = prepare_prior(problem)
    weights = np.ones(everyone.size)
    times, results = interleaved_ms({
        "build": build,
        "solve": lambda: gtsam_graph.solve(linear, chain, ordering, index),
        "marg": marginals,
        "gtsam.Marginals": gtsam_marginals,
        "estimate none": lambda: estimate(problem, EstimationSettings(robust="none")),
        "prepared none": lambda: estimate(problem, EstimationSettings(robust="none"), prior),
        "prepared huber": lambda: estimate(problem, EstimationSettings(robust="huber"), prior),
        "scipy": lambda: sparse_step(problem, build_chain(problem), whiten_measurements(problem),
                                     np.zeros(6), weights),
    }, repeats)
    # The same prepared solve run after run, as a station sees it (no other candidate between
    # the repeats to evict the caches).
    settings = EstimationSettings(robust="none")
    back_to_back = []
    for _ in range(repeats):
        start = time.perf_counter()
        estimate(problem, settings, prior)
        back_to_back.append(time.perf_counter() - start)
    times["back to back"] = 1e3 * float(np.median(back_to_back))
    times["in GTSAM"] = 1e3 * native_seconds(
        lambda: [estimate(problem, settings, prior) for _ in range(repeats)]) / repeats
    row: dict[str, float | str] = {"N": n, **times}
    for name in ("estimate none", "prepared none", "prepared huber"):
        row[name] = f"{times[name]:7.2f} ({results[name].iterations})"
    row["ratio"] = f"{times['estimate none'] / times['scipy']:5.2f}"
    row["ratio prep."] = f"{times['prepared none'] / times['scipy']:5.2f}"
    return row


def main(argv: list[str] | None = None) -> None:
    """Print the benchmark table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[50, 200, 500, 2000])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    rng = np.random.default_rng(args.seed)
    estimate(sample(rng, make_layout(30))[0])  # load the compiled kernels once
    columns = ["N", "build", "solve", "marg", "gtsam.Marginals", "estimate none",
               "prepared none", "back to back", "in GTSAM", "prepared huber", "scipy", "ratio", "ratio prep."]
    print(" | ".join(f"{c:>14}" for c in columns))
    for n in args.sizes:
        row = bench(n, max(3, args.repeats if n <= 500 else args.repeats // 4), rng)
        print(" | ".join(f"{row[c]:>14.2f}" if isinstance(row[c], float) else f"{row[c]!s:>14}"
                         for c in columns))
        if n == TARGET_N:
            print(f"N = {n}, prior prepared: {row['back to back']:.2f} ms back to back, "
                  f"{row['prepared none'].split()[0]} ms interleaved (target <= {TARGET_MS:g} ms "
                  f"on one core); the scipy floor took {row['scipy']:.2f} ms in this run")


if __name__ == "__main__":
    main()
