"""Profile: where one recompute run's time goes, stage by stage, in one process.

Run from the repository root, on the archive :mod:`benchmarks.recompute` made (its cache):

    .venv/bin/python -m benchmarks.recompute_profile [--cache DIR] [--runs 1000] [--batches 20]

Each batch of 8 runs goes through exactly what a worker does (:mod:`pathcorr.recompute.worker`:
the batch read, then per run the steps of :func:`pathcorr.recompute.core.recompute_run` timed
one by one, the comparison, the result and the write of the batch's results in place),
into a hard-linked copy of the archive (deleted afterwards). Printed: per stage the median
over the batches of the ms per run, with the 10th-90th percentile, and its share; the
load average. The shares hold under load (every stage slows alike); the ms do not. Baseline
of the same run: the same results written one node per run (``add_result``), as before
batch results, under another name.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from estimation.shared import estimate_shared
from pathcorr.archive import add_result, list_runs, open_archive
from pathcorr.archive.results import OUTCOME_ARRAYS, PIPELINE
from pathcorr.correction.pipeline import Features, checked, estimation_problem, point_corrections
from pathcorr.recompute.core import Recomputed, RecomputeSettings, changes, recompute_run, result_name
from pathcorr.recompute.worker import (
    OLD_ARRAYS,
    RUN_ARRAYS,
    Job,
    compute_batch,
    in_place_result,
    read_each,
    view_batch,
    worker_context,
    write_in_place,
)
from pathcorr.texttables import table
from planner.distribute import distribute

STAGES = ("read", "eq. 7/8", "estimation problem", "prior + shared lookup", "estimate (shared)",
          "consistency check", "planner (3 programs)", "compare", "result node", "write")
BASELINE = "baseline: write one node per run"
"""Not a stage: the same results written as before batch results (``add_result``, one node per run)."""


def profile_batch(job: Job, run_ids: tuple[str, ...], t: dict[str, float]) -> None:
    """One batch through the worker's steps, seconds added to ``t`` per stage."""
    start = time.perf_counter()
    archive = open_archive(job.archive)
    nodes = read_each(archive, [f"runs/{r}" for r in run_ids], names=RUN_ARRAYS)
    olds = read_each(archive, [f"runs/{r}/results/{PIPELINE}" for r in run_ids],
                     skip=tuple(a for a in OUTCOME_ARRAYS if a not in OLD_ARRAYS))
    t["read"] += time.perf_counter() - start
    settings = job.settings.estimation
    results = {}
    for run_id, node, old in zip(run_ids, nodes, olds, strict=True):
        a, at = node.arrays, node.attrs
        ctx = worker_context(job.archive, at["cell_id"], at["training_id"], job.settings.backend)
        marks = [time.perf_counter()]
        corrections = point_corrections(ctx.model, Features(a["features"], a["ok"], tuple(at["reason"]),
                                                            a["rms"]), a["robot_offset"], ctx.R_wobj_train)
        marks.append(time.perf_counter())
        problem = estimation_problem(ctx.cell, corrections, ctx.cov)
        marks.append(time.perf_counter())
        prior = ctx.prior(problem)
        common = ctx.shared(problem, prior)
        marks.append(time.perf_counter())
        est, path = estimate_shared(problem, settings, common)
        marks.append(time.perf_counter())
        est, consistency = checked(ctx.cell, est, prior)
        marks.append(time.perf_counter())
        tables = distribute(ctx.plan, est)
        marks.append(time.perf_counter())
        new = Recomputed(corrections, est, tables, consistency, path)
        changes(ctx, a["eq8"], old, new)
        marks.append(time.perf_counter())
        results[run_id] = in_place_result(job, at["training_id"], new,
                                          None if old is None else old.attrs.get("previous_run"))
        marks.append(time.perf_counter())
        for stage, (u, v) in zip(STAGES[1:-1], zip(marks, marks[1:], strict=False), strict=True):
            t[stage] += v - u
    start = time.perf_counter()
    write_in_place(job, results)
    t["write"] += time.perf_counter() - start
    start = time.perf_counter()  # the baseline: one node per run, as before batch results
    target = open_archive(job.archive, mode="a")
    for run_id, result in results.items():
        add_result(target, run_id, f"{job.name}.single", result)
    t[BASELINE] += time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cache", type=Path,
                        default=Path(tempfile.gettempdir()) / "pathcorr-bench-recompute")
    parser.add_argument("--runs", type=int, default=1000, help="the cached archive's size")
    parser.add_argument("--seed", type=int, default=20261213)
    parser.add_argument("--batches", type=int, default=20)
    args = parser.parse_args()
    source = args.cache / f"{args.runs}x200-seed{args.seed}" / "runs.zarr"
    if not source.exists():
        raise SystemExit(f"no archive at {source}: make it with python -m benchmarks.recompute --cache "
                         f"{args.cache} --runs {args.runs}")
    scratch = Path(tempfile.mkdtemp(prefix="profile-", dir=args.cache))
    try:
        copy = scratch / "a.zarr"
        shutil.copytree(source, copy, copy_function=os.link)  # write-once: links are safe
        ids = [i.run_id for i in list_runs(open_archive(copy))]
        settings = RecomputeSettings()
        job = Job(str(copy), None, settings, result_name(None, settings))
        warm = compute_batch(job, tuple(ids[:8]))  # caches built, sizes compiled; checked against
        view_batch(warm)                           # the worker's own recompute_run below
        batches = [tuple(ids[i:i + 8]) for i in range(8, 8 + 8 * args.batches, 8)]
        node = open_archive(copy).read_node(f"runs/{ids[0]}", names=RUN_ARRAYS)
        ctx = worker_context(str(copy), node.attrs["cell_id"], node.attrs["training_id"], settings.backend)
        a = node.arrays
        ref = recompute_run(ctx, settings.estimation, Features(a["features"], a["ok"],
                                                               tuple(node.attrs["reason"]), a["rms"]),
                            a["robot_offset"])
        assert np.array_equal(ref.estimate.corrections, warm[0][0].new.estimate.corrections)
        per_batch = {s: [] for s in (*STAGES, BASELINE)}
        before = os.getloadavg()
        for b in batches:
            t = dict.fromkeys((*STAGES, BASELINE), 0.0)
            profile_batch(job, b, t)
            for s in per_batch:
                per_batch[s].append(1e3 * t[s] / len(b))
        total = sum(np.median(per_batch[s]) for s in STAGES)
        rows = [[s, f"{np.median(v):.2f}", f"{np.percentile(v, 10):.2f}-{np.percentile(v, 90):.2f}",
                 f"{100 * np.median(v) / total:.0f}"] for s, v in per_batch.items() if s != BASELINE]
        rows.append(["sum of medians", f"{total:.2f}", "", "100"])
        single = per_batch[BASELINE]
        rows.append([BASELINE, f"{np.median(single):.2f}",
                     f"{np.percentile(single, 10):.2f}-{np.percentile(single, 90):.2f}",
                     f"{np.median(single) / np.median(per_batch['write']):.1f}x the batch write"])
        print(f"{8 * len(batches)} runs of 200 points in {len(batches)} batches of 8, one process; "
              f"load {'/'.join(f'{x:.2f}' for x in before)} -> "
              f"{'/'.join(f'{x:.2f}' for x in os.getloadavg())}\n")
        print(table(["stage", "ms per run (median)", "10-90 %", "share %"], rows))
        print(f"\nat most {1e3 / total:.0f} runs/s per worker at this load, before dask")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
