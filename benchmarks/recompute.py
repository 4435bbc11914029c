"""Benchmark: batch recomputation of archived 200-point runs, 1 and 2 dask workers, against
reading the same data with plain zarr and no computation (the I/O floor).

Run from the repository root:

    .venv/bin/python -m benchmarks.recompute [--runs 1000] [--cache DIR]

Data, made once and cached in DIR (default ``$TMPDIR/pathcorr-bench-recompute``, never the
repository): a 200-point cell (the default cell with its measurement series at 95, 76 and
29 points; its application programs as they are), one training through the station, then
RUNS measurement runs of new work objects through the same station (simulated profiles,
real feature extraction, eq. 8, the joint estimate and the planner's tables with the
station's ``last_good`` chain), archived without profiles, each with its outcome and
its previous run. Making 1000 runs takes a few minutes. Delete the cache after changing
the pipeline (noise model, estimation, planner): the archive then no longer reproduces.

Measured in one invocation, after a warm-up of the workers on 16 runs:

* ``plain zarr``: for every run, ``zarr.open_group`` and ``[...]`` of the arrays a
  recomputation reads (``features``, ``ok``, ``rms``, ``robot_offset``, ``eq8`` and the
  outcome's ``estimate.corrections``, ``tables.correction``), sequentially, nothing checked;
* ``archive read``: the same through :mod:`pathcorr.archive` (concurrent per batch, CRCs);
* ``compute only``: :func:`pathcorr.recompute.core.recompute_run` of every run in this process
  with the data read beforehand (no archive I/O, no dask): the ceiling of one worker, with
  the time of the joint estimate and of the planner per run, and (cProfile, 100 runs) the
  time inside GTSAM's and Clarabel's compiled calls: the floor no Python-side work removes;
* ``recompute, N workers``: :func:`pathcorr.recompute.batch.recompute` of every run with its
  own training and the default settings on a local cluster of N processes (one thread each),
  writing the results into a hard-linked copy of the archive (write-once: the originals
  are never touched). Its worker seconds split into read, compute and write (wall), with
  the worker processes' CPU seconds and those of this process (the dask client and the
  local scheduler) beside. Checked: runs that reproduce the archive exactly, and the
  results of 1 and 2 workers bit for bit.

The machine's load average is printed with every figure: the cores are shared.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import zarr

from benchmarks.native import native_seconds
from pathcorr.archive import (
    CellRecord,
    RunRecord,
    TrainingRecord,
    list_runs,
    open_archive,
    write_cell,
    write_run,
    write_training,
)
from pathcorr.archive.batch_results import locate, read_results
from pathcorr.archive.packing import PACK
from pathcorr.archive.results import PIPELINE, outcome_result
from pathcorr.cell.loader import default_cell_path, load_cell
from pathcorr.correction.pipeline import Features
from pathcorr.recompute.batch import dask_client, recompute
from pathcorr.recompute.core import RecomputeSettings, recompute_run
from pathcorr.recompute.worker import OLD_ARRAYS, RUN_ARRAYS, read_each, worker_context
from pathcorr.simulation.controller import measure, train_station
from pathcorr.simulation.sensor_source import SimulatedSensor
from pathcorr.simulation.truth import draw_truth
from pathcorr.texttables import table

SERIES = (("count = 20\n", "count = 95\n"), ("count = 16\n", "count = 76\n"),
          ('count = 6\nprefix = "B"', 'count = 29\nprefix = "B"'))
"""The default cell's measurement series stretched to 95 + 76 + 29 = 200 correction points."""
START = datetime(2026, 5, 1, 6, 0, tzinfo=UTC)
REPRODUCED = 1e-9
"""m and rad: a recomputation with unchanged training and settings reproduces the archive to this."""
WARM_UP = 16


def cell_text() -> str:
    """The 200-point cell's TOML."""
    text = default_cell_path().read_text(encoding="utf-8")
    for old, new in SERIES:
        if text.count(old) != 1:
            raise SystemExit(f"the default cell changed: cannot find {old!r} once")
        text = text.replace(old, new)
    return text


def make_archive(root: Path, runs: int, seed: int) -> None:
    """The cached archive: one training, then ``runs`` runs through the station (no profiles)."""
    text = cell_text()
    cell_path = root / "cell200.toml"
    cell_path.write_text(text, encoding="utf-8")
    cell = load_cell(cell_path)
    sensor = SimulatedSensor(cell, seed)
    station = train_station(cell, sensor)
    archive = open_archive(root / "runs.zarr", mode="a")
    cell_id = write_cell(archive, CellRecord(cell.name, str(cell_path), text))
    training_id = write_training(archive, TrainingRecord.from_cell(
        cell, tuple(station.trainings), START, cell_id, settings={"source": "simulator", "seed": seed}))
    names, previous, start = tuple(p.name for p in cell.measurement.points), None, time.perf_counter()
    for r in range(runs):
        if r:
            sensor.truth = draw_truth(cell, sensor.rng, robots=sensor.truth.robots)
        result = measure(station, sensor, f"wo-{r:04d}")
        run_id = f"run-{r:04d}"
        write_run(archive, RunRecord(
            run_id, START + timedelta(minutes=r), f"wo-{r:04d}", names, result.T_wobj_tcp_reported,
            sensor.plan.trigger_time, sensor.plan.motion_time, None, result.corrections,
            training_id=training_id, cell_id=cell_id, settings={"source": "simulator", "seed": seed},
            results={PIPELINE: outcome_result(result.estimate, result.tables, previous_run=previous)}))
        previous = run_id
        if (r + 1) % 100 == 0:
            print(f"  made {r + 1} runs ({time.perf_counter() - start:.0f} s)", flush=True)
    (root / "complete").write_text(f"{runs} runs\n")


def _plain(group: zarr.Group, names: tuple[str, ...]) -> None:
    """The arrays ``names`` of one group with zarr alone: loose ones as arrays, packed ones
    cut from the group's pack (format 3) by the offsets in its completion record."""
    specs = group.attrs["pathcorr_complete"]["arrays"]
    packed = [n for n in names if "at" in specs[n]]
    data = group[PACK][...] if packed else None
    for name in names:
        if name in packed:
            s = specs[name]
            dtype = np.dtype(s["dtype"])
            np.frombuffer(data, dtype, int(np.prod(s["shape"])), s["at"]).reshape(s["shape"])
        else:
            group[name][...]


def plain_zarr(root: Path, run_ids: list[str]) -> None:
    """Read what a recomputation reads, run by run, with zarr alone."""
    for r in run_ids:
        _plain(zarr.open_group(root / "runs" / r, mode="r"), RUN_ARRAYS)
        _plain(zarr.open_group(root / "runs" / r / "results" / PIPELINE, mode="r"), OLD_ARRAYS)


def archive_read(root: Path, run_ids: list[str], batch: int = 8) -> None:
    """The same through pathcorr.archive, as the workers read it (checked, one batch at a time)."""
    archive = open_archive(root)
    for i in range(0, len(run_ids), batch):
        ids = run_ids[i:i + batch]
        read_each(archive, [f"runs/{r}" for r in ids], names=RUN_ARRAYS)
        read_each(archive, [f"runs/{r}/results/{PIPELINE}" for r in ids], names=OLD_ARRAYS)


def compute_only(root: Path, run_ids: list[str], shared: bool = True) -> tuple[float, float, float, float]:
    """:func:`pathcorr.recompute.core.recompute_run` of every run in this process, the data read
    beforehand: the compute ceiling of one worker. Returns the wall seconds, the seconds
    spent in the joint estimate (GTSAM) and in the planner, summed over the runs, and the
    seconds per run inside the compiled solvers (:func:`benchmarks.native.native_seconds`)."""
    archive = open_archive(root)
    nodes = read_each(archive, [f"runs/{r}" for r in run_ids], names=RUN_ARRAYS)
    settings = RecomputeSettings()
    ctx = worker_context(str(root), nodes[0].attrs["cell_id"], nodes[0].attrs["training_id"],
                         settings.backend)

    def one(node: object) -> object:
        a = node.arrays
        return recompute_run(ctx, settings.estimation,
                             Features(a["features"], a["ok"], tuple(node.attrs["reason"]), a["rms"]),
                             a["robot_offset"], shared=shared)

    estimating = planning = 0.0
    start = time.perf_counter()
    for node in nodes:
        new = one(node)
        estimating += new.estimate.solve_time
        planning += sum(t.solve_time for t in new.tables.values())
    wall = time.perf_counter() - start
    native = native_seconds(lambda: [one(node) for node in nodes[:NATIVE_RUNS]]) / NATIVE_RUNS
    return wall, estimating, planning, native


NATIVE_RUNS = 100
"""Runs profiled for the time inside the compiled solvers (:mod:`benchmarks.native`)."""


def different_results(a: Path, b: Path, run_ids: list[str], name: str, batch: int = 50) -> list[str]:
    """Runs whose result ``name`` differs between archives ``a`` and ``b`` (any array, or an
    attribute other than the solve times and the archive's path; a run without it raises)."""
    def comparable(attrs: dict) -> dict:
        out = {k: v for k, v in attrs.items() if k not in ("estimate", "tables", "recompute")}
        out["estimate"] = {k: v for k, v in attrs["estimate"].items() if k != "solve_time"}
        out["tables"] = [{k: v for k, v in t.items() if k != "solve_time"} for t in attrs["tables"]]
        out["recompute"] = {k: v for k, v in attrs["recompute"].items() if k != "archive"}
        return out

    def results(archive: object) -> dict:
        where = locate(archive, name, run_ids)
        return read_results(archive, name, [w for w in where.values() if isinstance(w, str)])

    x, y, differ = results(open_archive(a)), results(open_archive(b)), []
    for i in range(0, len(run_ids), batch):
        ids = run_ids[i:i + batch]
        for r, u, v in zip(ids, (x[r] for r in ids), (y[r] for r in ids), strict=True):
            same = u.arrays.keys() == v.arrays.keys() and all(
                np.array_equal(u.arrays[k], v.arrays[k], equal_nan=True) for k in u.arrays)
            if not (same and comparable(dict(u.attrs)) == comparable(dict(v.attrs))):
                differ.append(r)
    return differ


def unreproduced(lines: tuple, tables: bool) -> set[str]:
    """Runs whose tables (else eq. 8 and estimate) changed by more than :data:`REPRODUCED` or
    changed a status."""
    return {line.run_id for line in lines for p in line.parts if (p.part not in ("eq8", "joint")) == tables
            and (p.changed or not (p.max_translation <= REPRODUCED and p.max_rotation <= REPRODUCED))}


_STEAL = [0, 0]
"""Steal and total CPU ticks at the last :func:`load`."""


def load() -> str:
    """The load averages and the share of CPU time stolen by the hypervisor since the last call."""
    with open("/proc/stat", encoding="ascii") as f:
        ticks = [int(x) for x in f.readline().split()[1:]]
    steal, total = ticks[7] if len(ticks) > 7 else 0, sum(ticks)
    share = 100.0 * (steal - _STEAL[0]) / max(total - _STEAL[1], 1)
    _STEAL[:] = [steal, total]
    return "/".join(f"{x:.2f}" for x in os.getloadavg()) + f" steal {share:.0f}%"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=20261213)
    parser.add_argument("--cache", type=Path,
                        default=Path(tempfile.gettempdir()) / "pathcorr-bench-recompute")
    args = parser.parse_args()
    root = args.cache / f"{args.runs}x200-seed{args.seed}"
    if not (root / "complete").exists():
        shutil.rmtree(root, ignore_errors=True)
        root.mkdir(parents=True)
        print(f"making the archive of {args.runs} runs in {root} (once) ...", flush=True)
        make_archive(root, args.runs, args.seed)
    source = root / "runs.zarr"
    run_ids = [i.run_id for i in list_runs(open_archive(source))]
    n = len(run_ids)
    rows, rates, notes = [], {}, []
    for name, fn in (("plain zarr (I/O floor)", plain_zarr), ("archive read", archive_read)):
        before, start = load(), time.perf_counter()
        fn(source, run_ids)
        wall = time.perf_counter() - start
        rates[name] = n / wall
        rows.append([name, n, f"{wall:.2f}", f"{n / wall:.1f}", "-", "-", "-", "-", "-", "-",
                     f"{before} -> {load()}"])
    before = load()
    own_wall, own_estimating, _, _ = compute_only(source, run_ids, shared=False)
    rows.append(["compute only, each run's own factorisation", n, f"{own_wall:.2f}", f"{n / own_wall:.1f}",
                 f"{n / own_wall:.1f}", "-", f"{own_wall:.1f}", "-", "-", "-", f"{before} -> {load()}"])
    before = load()
    wall, estimating, planning, native = compute_only(source, run_ids)
    rates["compute"] = n / wall
    notes.append(f"joint estimate per run: {1e3 * own_estimating / n:.1f} ms with each run's own GTSAM "
                 f"factorisation, {1e3 * estimating / n:.1f} ms on the training's shared one "
                 f"({own_estimating / estimating:.2f}x; python -m benchmarks.shared_estimate for repeats)")
    rows.append(["compute only (no I/O, no dask)", n, f"{wall:.2f}", f"{n / wall:.1f}", f"{n / wall:.1f}",
                 "-", f"{wall:.1f}", "-", "-", "-", f"{before} -> {load()}"])
    notes.append(f"compute per run (one process, data in memory): {1e3 * wall / n:.1f} ms, of which the "
                 f"joint estimate (GTSAM, with covariances) {1e3 * estimating / n:.1f} ms and the planner "
                 f"{1e3 * planning / n:.1f} ms: at most {n / wall:.0f} runs/s per worker before any I/O; "
                 f"inside GTSAM's and Clarabel's compiled calls alone {1e3 * native:.1f} ms per run "
                 f"(cProfile, {NATIVE_RUNS} runs): at most {1 / native:.0f} runs/s if all else were free")
    scratch = Path(tempfile.mkdtemp(prefix="recompute-", dir=args.cache))
    try:
        for workers in (1, 2):
            copy = scratch / f"w{workers}.zarr"
            shutil.copytree(source, copy, copy_function=os.link)  # write-once: links are safe
            with dask_client(workers=workers) as client:
                warm = scratch / "warm.zarr"
                recompute(str(copy), client, run_ids=run_ids[:WARM_UP * workers], out=str(warm))
                shutil.rmtree(warm)
                before, cpu = load(), time.process_time()
                report = recompute(str(copy), client)
                cpu = time.process_time() - cpu
            if report.failed:
                raise SystemExit(f"{len(report.failed)} runs failed, e.g. {report.failed[0]}")
            moved = [(p.max_translation, p.max_rotation, p.part, line.run_id) for line in report.lines
                     for p in line.parts if not p.max_translation == p.max_rotation == p.changed == 0]
            estimate_parts = unreproduced(report.lines, tables=False)
            table_parts = unreproduced(report.lines, tables=True)
            tables = [m for m in moved if m[2] not in ("eq8", "joint")]
            label = f"{workers} worker{'s' * (workers > 1)}"
            notes.append(f"{label}: {n - len(estimate_parts)} of {n} runs reproduced the archived eq. 8 and "
                         f"estimate to {REPRODUCED:.0e} m / rad (the estimate on the shared factorisation; "
                         f"unchanged training and settings), {n - len(table_parts)} the tables too, with no "
                         f"status changed; {n - len({m[3] for m in moved})} bit for bit"
                         + (f"; largest change in a table {max(tables)[0]:.1e} m ({max(tables)[2]} of "
                            f"{max(tables)[3]}: rows where a limit binds are segment QPs' answers, equal "
                            "to their tolerance)" if tables else ""))
            t = report.timings
            rates[workers] = n / report.wall
            rows.append([f"recompute, {workers} worker{'s' * (workers > 1)}", n, f"{report.wall:.2f}",
                         f"{n / report.wall:.1f}", f"{n / report.wall / workers:.1f}", f"{t.read:.1f}",
                         f"{t.compute:.1f}", f"{t.write:.1f}", f"{t.cpu:.1f}", f"{cpu:.1f}",
                         f"{before} -> {load()}"])
        differ = different_results(scratch / "w1.zarr", scratch / "w2.zarr", run_ids, report.name)
        notes.append(f"1 vs 2 workers: {n - len(differ)} of {n} runs with bit-identical results"
                     + (f"; differing: {', '.join(differ[:10])}" if differ else ""))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print(table(["candidate", "runs", "wall [s]", "runs/s", "runs/s per worker", "read [worker s]",
                 "compute [worker s]", "write [worker s]", "worker CPU [s]", "client + scheduler CPU [s]",
                 "load avg 1/5/15 min"], rows))
    print("\n" + "\n".join(notes))
    floor = rates["plain zarr (I/O floor)"]
    print(f"\n2 workers / 1 worker: {rates[2] / rates[1]:.2f}x (target >= 1.6x)")
    print(f"1 worker / plain-zarr I/O floor: {rates[1] / floor:.2f}; "
          f"2 workers / floor: {rates[2] / floor:.2f}")
    print(f"per worker: {rates[1]:.1f} runs/s with 1 worker, {rates[2] / 2:.1f} with 2 (target >= 200; "
          f"the computation alone allows {rates['compute']:.1f})")


if __name__ == "__main__":
    main()
