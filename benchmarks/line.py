"""Benchmark: a downstream station's solve, 6 re-finds against 500 carried points.

Run from the repository root as a module; it pins itself to one CPU:

    .venv/bin/python -m benchmarks.line [--points 500] [--repeats 30]

One synthetic measurement run (:mod:`estimation.synthetic`, three features) is estimated
jointly; its shape is carried to a station with six 1-D touch re-finds of 0.1 mm noise,
chosen by :func:`estimation.line_design.plan_refinds` among searches along x, y and z at 24
points spread over the features (so that every pose DOF is seen). Medians in ms, candidates
interleaved round by round (the machine is shared):

* ``carry``: :func:`estimation.line_shape.carry_shape` (once per work object and station);
* ``prepare``: :func:`estimation.line.prepare_station` (the carried shape at the re-finds and
  at the 500 points, their cross covariances: before the work object arrives);
* ``solve``: :func:`estimation.line.estimate_station` on the prepared station (GTSAM
  Gauss-Newton on the pose and the carried translations, leave-one-out norms, observability,
  corrections and covariances at all 500 points): what the station's cycle waits for;
* ``joint estimate``: the baseline of the same run: the measurement station's own joint
  estimate of these 500 points with its prior prepared (what a full re-measurement at the
  station would cost the estimator, before its measurement run's time).
"""

from __future__ import annotations

import os

# One BLAS thread, set before numpy loads OpenBLAS: on a shared 2-core machine its threads
# make the small products of a station solve (a few hundred microseconds) take 20 ms or more.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks.estimation import interleaved_ms  # noqa: E402
from estimation import estimate, prepare_prior  # noqa: E402
from estimation.line import RefindSet, estimate_station, prepare_station  # noqa: E402
from estimation.line_design import plan_refinds  # noqa: E402
from estimation.line_shape import carry_shape  # noqa: E402
from estimation.model import pose_correction  # noqa: E402
from estimation.synthetic import make_layout, sample  # noqa: E402


def touch_candidates(problem, spots: int = 24, noise: float = 1e-4) -> RefindSet:
    """Touch searches along x, y and z at ``spots`` points spread over the correction points."""
    idx = np.repeat(np.linspace(0, problem.n_points - 1, spots).astype(int), 3)
    axes = np.zeros((idx.size, 3, 3))
    axes[np.arange(idx.size), 0, np.arange(idx.size) % 3] = 1.0
    return RefindSet(tuple(f"T{j + 1}" for j in range(idx.size)), problem.feature[idx],
                     problem.arclength[idx], problem.p_wobj[idx], axes, np.ones(idx.size, dtype=np.int64),
                     np.full(idx.size, noise))


def subset(rs: RefindSet, idx: np.ndarray) -> RefindSet:
    """The re-finds ``idx`` of ``rs``."""
    fields = ("feature", "arclength", "p_wobj", "axes", "n_rows", "noise")
    return RefindSet(tuple(rs.names[i] for i in idx), *(getattr(rs, f)[idx] for f in fields))


def main(argv: list[str] | None = None) -> None:
    """Print the benchmark table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    rng = np.random.default_rng(args.seed)
    problem, _ = sample(rng, make_layout(args.points))
    prior = prepare_prior(problem)
    est = estimate(problem, prior=prior)
    deformation = np.array([5e-5] * 3 + [1.7e-4] * 3)
    shape = carry_shape(est, deformation, 0.1)
    sigma = np.array([1e-3] * 3 + [2.6e-3] * 3)
    candidates = touch_candidates(problem)
    rs = subset(candidates, plan_refinds(shape, candidates, sigma, 6, problem.p_wobj).order)
    theta = sigma * rng.standard_normal(6)
    idx = [int(np.argmin(np.abs(problem.arclength - s) + 1e3 * (problem.feature != f)))
           for f, s in zip(rs.feature, rs.arclength, strict=True)]
    true = pose_correction(theta, rs.p_wobj)[:, :3] + est.deviations[idx, :3]
    z = np.full((6, 3), np.nan)
    z[:, 0] = np.einsum("ji,ji->j", rs.axes[:, 0], true) + 1e-4 * rng.standard_normal(6)
    prepared = prepare_station(shape, rs)
    first = estimate_station(prepared, None, z, sigma)  # compiles nothing new, checks the set
    ms, _ = interleaved_ms({
        "carry": lambda: carry_shape(est, deformation, 0.1),
        "prepare": lambda: prepare_station(shape, rs),
        "solve": lambda: estimate_station(prepared, None, z, sigma),
        "joint estimate": lambda: estimate(problem, prior=prior),
    }, args.repeats)
    print(f"{args.points} carried points, 6 touch re-finds: unseen DOFs {first.unobservable or 'none'}, "
          f"pose error {np.abs(first.theta - theta)[:3].max() * 1e3:.3f} mm "
          f"(1-sigma {np.sqrt(np.diag(first.T_cov)[:3]).max() * 1e3:.3f} mm), "
          f"{first.iterations} GTSAM eliminations")
    cols = ["carry", "prepare", "solve", "joint estimate"]
    print(" | ".join(f"{c:>14}" for c in cols + ["solve / joint"]))
    print(" | ".join(f"{ms[c]:>14.2f}" for c in cols) + f" | {ms['solve'] / ms['joint estimate']:>14.2f}")


if __name__ == "__main__":
    main()
