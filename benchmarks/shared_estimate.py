"""Benchmark: the joint estimate of archived runs, each run's own GTSAM factorisation against
the training's shared one (:mod:`estimation.shared`), in one process, data in memory.

Run from the repository root (the archive of :mod:`benchmarks.recompute`, made there once):

    .venv/bin/python -m benchmarks.shared_estimate [--runs 1000] [--cache DIR] [--repeats 3]

Both candidates run on the same problems in alternating order, ``--repeats`` times; printed:
ms per run of each (median and spread over the repeats), their ratio per repeat, how each run
was solved on the shared factorisation or why on its own, and the largest difference of the
two estimates' corrections (m) and covariances (relative) over all runs.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from estimation import estimate
from estimation.shared import estimate_shared
from pathcorr.archive import list_runs, open_archive
from pathcorr.correction.pipeline import Features, estimation_problem, point_corrections
from pathcorr.recompute.core import RecomputeSettings
from pathcorr.recompute.worker import RUN_ARRAYS, read_each, worker_context
from pathcorr.texttables import table


def problems(root: Path, run_ids: list[str]) -> tuple[list, object, object]:
    """The estimation problems of the archived runs (own training), their prior and shared
    factorisation, as a recomputation's worker builds them."""
    archive = open_archive(root)
    nodes = read_each(archive, [f"runs/{r}" for r in run_ids], names=RUN_ARRAYS)
    settings = RecomputeSettings()
    ctx = worker_context(str(root), nodes[0].attrs["cell_id"], nodes[0].attrs["training_id"],
                         settings.backend)
    out = []
    for node in nodes:
        a = node.arrays
        features = Features(a["features"], a["ok"], tuple(node.attrs["reason"]), a["rms"])
        corrections = point_corrections(ctx.model, features, a["robot_offset"], ctx.R_wobj_train)
        out.append(estimation_problem(ctx.cell, corrections, ctx.cov))
    prior = ctx.prior(out[0])
    return out, prior, ctx.shared(out[0], prior)


def compare(root: Path, run_ids: list[str], repeats: int) -> list[str]:
    """The comparison's lines (see the module docstring)."""
    runs, prior, shared = problems(root, run_ids)
    settings = RecomputeSettings().estimation
    for p in runs[:10]:  # warm-up: numba caches, the shared columns of the first runs
        estimate(p, settings, prior=prior)
        estimate_shared(p, settings, shared)
    own_ms, shared_ms, rows = [], [], []
    for r in range(repeats):
        order = ("own", "shared") if r % 2 == 0 else ("shared", "own")
        for which in order:
            start = time.perf_counter()
            if which == "own":
                a = [estimate(p, settings, prior=prior) for p in runs]
                own_ms.append(1e3 * (time.perf_counter() - start) / len(runs))
            else:
                b = [estimate_shared(p, settings, shared) for p in runs]
                shared_ms.append(1e3 * (time.perf_counter() - start) / len(runs))
        rows.append([r + 1, f"{own_ms[-1]:.2f}", f"{shared_ms[-1]:.2f}",
                     f"{own_ms[-1] / shared_ms[-1]:.2f}x"])
    paths = Counter(path for _, path in b)
    pairs = [(x, y) for x, (y, _) in zip(a, b, strict=True)]
    d_corr = max(float(np.abs(x.corrections - y.corrections).max()) for x, y in pairs)
    d_cov = max(float(np.abs(x.cov - y.cov).max() / np.abs(x.cov).max()) for x, y in pairs)
    same = sum(np.array_equal(x.outlier, y.outlier) and x.iterations == y.iterations for x, y in pairs)
    ratio = np.array(own_ms) / np.array(shared_ms)
    return [table(["repeat", "own factorisation [ms/run]", "shared [ms/run]", "ratio"], rows),
            f"joint estimate of {len(runs)} archived 200-point runs: own {np.median(own_ms):.2f} ms/run "
            f"({min(own_ms):.2f}-{max(own_ms):.2f}), shared {np.median(shared_ms):.2f} ms/run "
            f"({min(shared_ms):.2f}-{max(shared_ms):.2f}); ratio median {np.median(ratio):.2f}x "
            f"({ratio.min():.2f}-{ratio.max():.2f}x)",
            f"paths: {dict(paths)}; shared rotation tolerance {shared.rotation_tolerance:.2e} rad",
            f"shared vs own: largest correction difference {d_corr:.1e} m, covariance {d_cov:.1e} relative; "
            f"{same} of {len(runs)} runs with the same outliers and iteration count"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=20261213)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cache", type=Path,
                        default=Path(tempfile.gettempdir()) / "pathcorr-bench-recompute")
    args = parser.parse_args()
    root = args.cache / f"{args.runs}x200-seed{args.seed}" / "runs.zarr"
    if not root.exists():
        raise SystemExit(f"no archive at {root}: make it with python -m benchmarks.recompute first")
    run_ids = [i.run_id for i in list_runs(open_archive(root))]
    print("\n".join(compare(root, run_ids, args.repeats)))


if __name__ == "__main__":
    main()
