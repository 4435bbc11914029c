"""Benchmark: the zarr archive against ``numpy.save`` / ``numpy.load`` of the same arrays.

Run from the repository root (pins itself to one CPU):

    .venv/bin/python -m benchmarks.archive [--runs 200] [--repeats 15]

Data: one simulated run of the default cell (42 points, profiles 1280 x 2), and the same
run stretched to 200 points without profiles. Medians in ms, candidates interleaved:

* ``append 42 + profiles`` / ``append 200``: :func:`pathcorr.archive.write_run` of one new run;
* ``read 42 + profiles`` / ``read 200``: :func:`pathcorr.archive.read_run` of one run;
* ``open for writing``: :func:`pathcorr.archive.open_archive` with ``mode="a"`` of the
  archive at its final size, which sweeps killed writers' ``*.partial`` files;
* ``field across R runs``: :func:`pathcorr.archive.read_field` of ``eq8`` of R runs of 200
  points; ``run-axis array`` is the layout not chosen (one zarr array (R, N, 6), one chunk
  per run, read in one call), for comparison;
* baseline: ``numpy.save`` of each array of the run into its own directory (plus the
  attributes as JSON) and ``numpy.load`` back: no checks, no completion record.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import zarr

from pathcorr.archive import RunRecord, open_archive, read_field, read_run, write_run
from pathcorr.cell.loader import load_cell
from pathcorr.correction.pipeline import Features, PointCorrections
from pathcorr.simulation.job import run_job

TIME = "2026-05-01T10:00:00Z"


def interleaved_ms(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median wall time (ms) of each ``fn()``; candidates take turns within each round."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: 1e3 * float(np.median(t)) for name, t in times.items()}


def stretched(run: RunRecord, n: int) -> RunRecord:
    """The run with its points repeated up to ``n`` points, without profiles."""
    def grow(a):
        return np.resize(a, (n, *np.shape(a)[1:]))

    c = run.corrections
    f = Features(grow(c.features.values), grow(c.features.ok), tuple(np.resize(c.features.reason, n)),
                 grow(c.features.rms))
    corrections = PointCorrections(f, grow(c.robot_offset), grow(c.eq7), grow(c.eq8), grow(c.R_wobj_train))
    return replace(run, point_names=tuple(f"P{i:03d}" for i in range(n)), T_wobj_tcp=grow(run.T_wobj_tcp),
                   trigger_time=grow(run.trigger_time), profiles=None, corrections=corrections)


def arrays_of(run: RunRecord) -> dict[str, np.ndarray]:
    """The arrays the archive keeps of a run (for the numpy baseline)."""
    c = run.corrections
    out = {"T_wobj_tcp": run.T_wobj_tcp, "trigger_time": run.trigger_time, "features": c.features.values,
           "ok": c.features.ok, "rms": c.features.rms, "robot_offset": c.robot_offset, "eq7": c.eq7,
           "eq8": c.eq8, "R_wobj_train": c.R_wobj_train}
    return out if run.profiles is None else {**out, "profiles": run.profiles}


def npy_save(root: Path, run: RunRecord) -> None:
    """Baseline append: one .npy per array, attributes as JSON."""
    d = root / run.run_id
    d.mkdir(parents=True)
    for name, a in arrays_of(run).items():
        np.save(d / f"{name}.npy", a)
    attrs = {"time": run.time, "reason": list(run.corrections.features.reason),
             "point_names": list(run.point_names)}
    (d / "attrs.json").write_text(json.dumps(attrs))


def npy_load(root: Path, run_id: str) -> dict[str, np.ndarray]:
    """Baseline read of one run."""
    d = root / run_id
    json.loads((d / "attrs.json").read_text())
    return {p.stem: np.load(p) for p in d.glob("*.npy")}


def main(argv: list[str] | None = None) -> None:
    """Print the benchmark table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200, help="runs read by 'field across R runs'")
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    job = run_job(load_cell(), seed=1)
    small = RunRecord.from_raw("x", TIME, "body", job.cell, job.raw, job.corrections)
    large = stretched(small, 200)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        archive = open_archive(root / "archive", mode="a")
        ids = itertools.count()
        new = lambda run: replace(run, run_id=f"r{next(ids):05d}")  # noqa: E731
        write_run(archive, replace(small, run_id="small"))
        npy_save(root / "npy", replace(small, run_id="small"))
        across = [f"many{i:04d}" for i in range(args.runs)]
        for run_id in across:
            write_run(archive, replace(large, run_id=run_id))
            npy_save(root / "npy", replace(large, run_id=run_id))
        axis = zarr.open_group(root / "run-axis", mode="w").create_array(
            "eq8", shape=(args.runs, 200, 6), chunks=(1, 200, 6), dtype="float64")
        for i in range(args.runs):
            axis[i] = large.corrections.eq8
        t = interleaved_ms({
            "append 42 + profiles": lambda: write_run(archive, new(small)),
            "append 42 + profiles, npy": lambda: npy_save(root / "npy", new(small)),
            "append 200": lambda: write_run(archive, new(large)),
            "append 200, npy": lambda: npy_save(root / "npy", new(large)),
            "read 42 + profiles": lambda: read_run(archive, "small"),
            "read 42 + profiles, npy": lambda: npy_load(root / "npy", "small"),
            "read 200": lambda: read_run(archive, across[0]),
            "read 200, npy": lambda: npy_load(root / "npy", across[0]),
            "field": lambda: read_field(archive, "eq8", across),
            "field, npy": lambda: [np.load(root / "npy" / r / "eq8.npy") for r in across],
            "field, run-axis array": lambda: axis[...],
            "open for writing": lambda: open_archive(root / "archive", mode="a"),
        }, args.repeats)
        runs = len(list((root / "archive" / "runs").iterdir()))
    rows = [("append one run, 42 points + profiles", "append 42 + profiles"),
            ("append one run, 200 points (target < 20 ms)", "append 200"),
            ("read one run, 42 points + profiles", "read 42 + profiles"),
            ("read one run, 200 points", "read 200"),
            (f"eq8 across {args.runs} runs of 200 points", "field")]
    print(f"{'operation':46s} {'zarr [ms]':>10s} {'npy [ms]':>10s} {'ratio':>6s}")
    for label, key in rows:
        z, b = t[key], t[f"{key}, npy"]
        print(f"{label:46s} {z:10.2f} {b:10.2f} {z / b:6.2f}")
    print(f"{'  (layout not chosen: one run-axis array)':46s} {t['field, run-axis array']:10.2f}")
    print(f"{f'open for writing, {runs} runs (sweeps *.partial)':46s} {t['open for writing']:10.2f}")


if __name__ == "__main__":
    main()
