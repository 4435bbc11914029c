"""Batch recomputation of a small archive (three simulated jobs of the default cell) on dask.

Truths: the archive's own corrections (unchanged training and settings reproduce them, to
1e-9 m with the joint estimate on one factorisation for all runs; eq. 7/8 bit for bit), one worker
against two (identical results), the source archive left untouched, and a run whose chunk was
corrupted on disk.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from distributed import Client, LocalCluster

from estimation import EstimationSettings
from estimation.marginals import JointBlocks
from pathcorr.archive import list_runs, open_archive, read_run, read_training
from pathcorr.archive.batch_results import locate, read_results, write_results
from pathcorr.archive.results import OUTCOME_ARRAYS, PIPELINE, read_tables
from pathcorr.cli import RUNS_FAILED, main
from pathcorr.errors import ArchiveError, PathcorrError
from pathcorr.recompute.batch import batch_holds, recompute
from pathcorr.recompute.core import RecomputeSettings, hold, result_name
from pathcorr.recompute.worker import IDENTICAL
from pathcorr.simulation.job_archive import archive_job
from planner.distribute import distribute, plan_cell

OWN = result_name(None, RecomputeSettings())
CAUCHY = RecomputeSettings(EstimationSettings(robust="cauchy", outlier_threshold=3.0))


@pytest.fixture(scope="module")
def jobs(default_cell, default_job):
    """Three set-ups of the default cell: the default job and two other seeds."""
    from pathcorr.simulation.job import run_job

    return [default_job, *(run_job(default_cell, seed=s) for s in (2, 3))]


@pytest.fixture(scope="module")
def base(jobs, tmp_path_factory) -> Path:
    """An archive of runs r1, r2, r3 (days 1-3), each with its own training t0001..t0003."""
    root = tmp_path_factory.mktemp("base") / "a.zarr"
    archive = open_archive(root, mode="a")
    text = Path(jobs[0].cell.source).read_text(encoding="utf-8")
    for i, job in enumerate(jobs, start=1):
        archive_job(archive, job, text, f"2026-05-0{i}T10:00:00Z", f"r{i}", f"body-{i}")
    return root


@pytest.fixture
def archive(base, tmp_path) -> Path:
    shutil.copytree(base, tmp_path / "a.zarr")
    return tmp_path / "a.zarr"


@pytest.fixture(scope="module")
def clusters():
    """In-process clusters of one and of two workers (one thread each)."""
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as one, \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as two, \
            Client(one, set_as_default=False) as c1, Client(two, set_as_default=False) as c2:
        yield {1: c1, 2: c2}


def _results(root: Path, name: str) -> dict:
    """Each run's result ``name`` (in the batch nodes of a recomputation), None if it has none."""
    archive = open_archive(root)
    ids = [i.run_id for i in list_runs(archive)]
    where = locate(archive, name, ids)
    found = read_results(archive, name, [w for w in where.values() if isinstance(w, str)])
    return {r: found.get(r) for r in ids}


def _timeless(attrs: dict) -> dict:
    """Result attributes without the solve times (wall clock) and the archive's own path."""
    a = json.loads(json.dumps(attrs))
    a["estimate"].pop("solve_time")
    a.get("recompute", {}).pop("archive", None)
    for t in a["tables"]:
        t.pop("solve_time")
    return a


def test_unchanged_training_and_settings_reproduce_the_archive(archive, clusters):
    report = recompute(str(archive), clusters[2], batch=1)
    assert [line.run_id for line in report.lines] == ["r1", "r2", "r3"] and not report.failed
    for line in report.lines:  # one factorisation for all runs: equal to the run's own solve to 1e-9 m;
        # a table row where a limit binds is a segment QP's answer, equal to its tolerance (1e-8 m)
        assert {p.part for p in line.parts} == {"eq8", "joint", "weld", "clean", "inspect"}
        for p in line.parts:
            bound = 1e-9 if p.part in ("eq8", "joint") else 1e-8
            assert p.max_translation < bound and p.max_rotation < bound and p.changed == 0, p
        assert next(p for p in line.parts if p.part == "eq8").max_translation == 0.0
    source = open_archive(archive)
    for run_id, new in _results(archive, OWN).items():
        run = read_run(source, run_id, profiles=False)
        old = run.results[PIPELINE]
        assert set(new.arrays) == set(OUTCOME_ARRAYS) | {"eq7", "eq8"}
        for name in OUTCOME_ARRAYS:
            a, b = new.arrays[name], old.arrays[name]
            if a.dtype.kind == "f":  # the estimate to 1e-9 of its largest value, the tables to 1e-8 m
                bound = 1e-8 if name.startswith("tables.") else 1e-9 * np.nanmax(np.abs(b), initial=0.0)
                assert np.array_equal(np.isnan(a), np.isnan(b)), (run_id, name)
                assert np.nanmax(np.abs(a - b), initial=0.0) <= bound, (run_id, name)
            else:
                assert np.array_equal(a, b), (run_id, name)
        assert np.array_equal(new.arrays["eq8"], run.corrections.eq8, equal_nan=True)
        assert np.array_equal(new.arrays["eq7"], run.corrections.eq7, equal_nan=True)
        assert _timeless(new.attrs)["tables"] == _timeless(old.attrs)["tables"]
        assert new.attrs["recompute"]["training_id"] == run.training_id and new.attrs["previous_run"] is None
    assert all(s.runs.tolist() == [3] * len(s.names) for s in report.stats)


def test_one_and_two_workers_write_identical_results(base, tmp_path, clusters):
    roots = {n: tmp_path / f"w{n}.zarr" for n in (1, 2)}
    for n, root in roots.items():
        shutil.copytree(base, root)
        report = recompute(str(root), clusters[n], training_id="t0001", settings=CAUCHY, batch=3 - n)
        assert not report.failed
    name = result_name("t0001", CAUCHY)
    one, two = _results(roots[1], name), _results(roots[2], name)
    for run_id in ("r1", "r2", "r3"):
        assert set(one[run_id].arrays) == set(two[run_id].arrays)
        for array in one[run_id].arrays:
            assert np.array_equal(one[run_id].arrays[array], two[run_id].arrays[array], equal_nan=True)
        assert _timeless(one[run_id].attrs) == _timeless(two[run_id].attrs)
    source = open_archive(roots[1])
    for run_id in ("r2", "r3"):  # a training of another set-up: other corrections
        assert not np.allclose(one[run_id].arrays["eq8"], read_run(source, run_id).corrections.eq8, atol=1e-7)
    assert np.array_equal(one["r1"].arrays["eq8"], read_run(source, "r1").corrections.eq8, equal_nan=True)


def test_a_corrupt_chunk_fails_its_run_only_and_the_exit_code_says_so(archive, clusters, capsys):
    chunk = next(p for p in (archive / "runs/r2/pathcorr_pack/c").rglob("*") if p.is_file())
    raw = bytearray(chunk.read_bytes())  # the pack holding features and the run's other small arrays
    raw[len(raw) // 2] ^= 0x10
    chunk.write_bytes(bytes(raw))
    address = clusters[2].scheduler.address
    assert main(["recompute", str(archive), "--scheduler", address]) == RUNS_FAILED
    out = capsys.readouterr().out
    assert f"run r2: failed: archive {archive}: runs/r2: the pack 'pathcorr_pack' holding arrays" in out
    assert "'features'" in out
    assert "2 runs recomputed, 1 failed" in out
    rows = {line.split()[2]: line.split() for line in out.splitlines() if line.strip().startswith("eq8 ")}
    assert rows["S01"][:4] == ["eq8", "meas", "S01", "2"]  # per point over the two runs recomputed
    results = _results(archive, OWN)
    assert results["r2"] is None and results["r1"] is not None and results["r3"] is not None


def test_out_archive_gets_the_runs_and_the_source_stays_untouched(archive, tmp_path, clusters, capsys):
    out = tmp_path / "out.zarr"
    before = sorted(p.relative_to(archive) for p in archive.rglob("*"))
    report = recompute(str(archive), clusters[2], training_id="t0002", out=str(out))
    assert not report.failed and sorted(p.relative_to(archive) for p in archive.rglob("*")) == before
    target, source = open_archive(out), open_archive(archive)
    assert [i.run_id for i in list_runs(target)] == ["r1", "r2", "r3"]
    for run_id in ("r1", "r2", "r3"):
        got, orig = read_run(target, run_id), read_run(source, run_id, profiles=False)
        assert got.profiles is None and got.training_id == "t0001" and got.cell_id == "c0001"
        assert np.array_equal(got.T_wobj_tcp, orig.T_wobj_tcp)
        assert np.array_equal(got.corrections.features.values, orig.corrections.features.values,
                              equal_nan=True)
        assert got.settings["recompute"]["training_id"] == "t0002"
        assert got.settings["seed"] == orig.settings["seed"]
        assert set(read_tables(got.results[PIPELINE])) == {"weld", "clean", "inspect"}
    copied, used = read_training(target, "t0001"), read_training(source, "t0002")
    assert all(np.array_equal(a.J, b.J) for a, b in zip(copied.trainings, used.trainings, strict=True))
    eq8 = {r: (read_run(target, r).corrections.eq8, read_run(source, r).corrections.eq8)
           for r in ("r1", "r2")}
    assert np.array_equal(*eq8["r2"], equal_nan=True)  # r2's own training is t0002
    assert not np.allclose(*eq8["r1"], atol=1e-7)  # r1's is not
    assert main(["runs", "list", str(out)]) == 0 and "r3" in capsys.readouterr().out
    assert main(["runs", "show", str(out), "r1"]) == 0
    shown = capsys.readouterr().out
    assert "result pipeline: estimate.T (4, 4)" in shown
    assert "table inspect (robot inspect1, wobj frame)" in shown


def test_selection_errors_and_results_never_overwritten(archive, clusters):
    report = recompute(str(archive), clusters[1], run_ids=["r3", "r1"])
    assert [line.run_id for line in report.lines] == ["r1", "r3"] and not report.failed
    again = recompute(str(archive), clusters[1], run_ids=["r1"])  # the same again: done, not failed
    assert not again.failed and again.lines[0].note == IDENTICAL and again.identical == again.lines
    with pytest.raises(ArchiveError, match="no run r9; 3 runs"):
        recompute(str(archive), clusters[1], run_ids=["r9"])
    with pytest.raises(ArchiveError, match="trainings/t0099 does not exist"):
        recompute(str(archive), clusters[1], training_id="t0099")
    doc = json.loads((archive / "runs/r2/zarr.json").read_text())
    del doc["attributes"]["pathcorr_complete"]  # a writer killed before completing r2
    (archive / "runs/r2/zarr.json").write_text(json.dumps(doc))
    skipping = recompute(str(archive), clusters[1], settings=CAUCHY)
    assert [line.run_id for line in skipping.lines] == ["r1", "r3"] and not skipping.failed
    assert skipping.skipped[0].startswith("r2: incomplete")
    named = recompute(str(archive), clusters[1], settings=CAUCHY, run_ids=["r2"])
    assert "runs/r2 is incomplete" in named.failed[0].error


def test_held_rows_follow_the_recorded_previous_runs(jobs, base):
    plan = plan_cell(jobs[0].cell)
    est = jobs[0].run.estimate
    good = distribute(plan, est)["inspect"]
    scale = 1e4  # every sigma x 100: every inspect row flagged
    doubtful = dataclasses.replace(est, cov=est.cov * scale, joint=JointBlocks(
        *(getattr(est.joint, b) * scale for b in ("T", "dd", "dT", "d_next"))))
    bad = distribute(plan, doubtful)["inspect"]
    # a loose tolerance: this test is about which run lends the rows, not whether they may be held
    check = dataclasses.replace(next(p for p in plan.programs if p.program.name == "inspect").hold_check(),
                                tolerance=1.0)
    c = {"inspect": check}
    finals: dict = {}
    store = open_archive(base)
    first = batch_holds(store, [("a", "", None, {"inspect": good}, c), ("b", "", "a", {"inspect": bad}, c),
                                ("x", "failed", None, {}, {})], finals)
    second = batch_holds(store, [("c", "", "b", {"inspect": bad}, c), ("d", "", "r1", {"inspect": bad}, c),
                                 ("e", "", "gone", {"inspect": bad}, c)], finals)
    assert first["a"] == (None, {"inspect": good}, "") and "x" not in first
    b, c = first["b"][1]["inspect"], second["c"][1]["inspect"]
    assert all(r.held for r in b.rows) and [r.correction.tolist() for r in b.rows] == [
        r.correction.tolist() for r in good.rows]
    assert c.rows == b.rows  # held again: still the last good rows of run a
    d = second["d"][1]["inspect"]  # r1 is not recomputed here: its archived tables lend the rows
    assert d.rows == hold(bad, jobs[0].run.tables["inspect"], check).rows
    assert second["e"][1]["inspect"] == bad and "previous run's tables are unavailable" in second["e"][2]


@pytest.mark.slow
def test_local_process_cluster_gives_the_in_process_results(archive, tmp_path, clusters):
    from pathcorr.recompute.batch import dask_client

    other = tmp_path / "p.zarr"
    shutil.copytree(archive, other)
    recompute(str(archive), clusters[2], settings=CAUCHY)
    with dask_client(workers=2) as client:
        report = recompute(str(other), client, settings=CAUCHY, batch=1)
    assert not report.failed
    name = result_name(None, CAUCHY)
    a, b = _results(archive, name), _results(other, name)
    for run_id in a:
        for k in a[run_id].arrays:
            assert np.array_equal(a[run_id].arrays[k], b[run_id].arrays[k], equal_nan=True), (run_id, k)


def _lines(out: str) -> dict[str, str]:
    return {line.split(":")[0]: line for line in out.splitlines() if line.startswith("run r")}


def test_rerunning_a_finished_recompute_is_done_and_only_a_different_result_fails(archive, clusters, capsys):
    address = clusters[2].scheduler.address
    assert main(["recompute", str(archive), "--scheduler", address]) == 0
    capsys.readouterr()
    written = _results(archive, OWN)
    assert main(["recompute", str(archive), "--scheduler", address]) == 0
    out = capsys.readouterr().out
    assert all(_lines(out)[f"run r{i}"] == f"run r{i}: {IDENTICAL}" for i in (1, 2, 3))
    assert "3 runs recomputed, 0 failed; 3 of those recomputed already (identical results there)" in out
    again = _results(archive, OWN)
    for run_id in written:  # nothing was written over
        assert written[run_id].attrs == again[run_id].attrs
    # A different result under the same name (here: r2's eq8 moved by 1 nm, in r2's own results/ as a
    # version before batch results wrote it) is an error, r2's only; r1 and r3, in a batch node, are done.
    from pathcorr.archive import add_result
    from pathcorr.archive.store import Node

    old = written["r2"]
    shutil.rmtree(archive / f"recomputations/{OWN}/r1")
    write_results(open_archive(archive, mode="a"), OWN, {"r1": written["r1"], "r3": written["r3"]})
    add_result(open_archive(archive, mode="a"), "r2", OWN,
               Node({**old.arrays, "eq8": old.arrays["eq8"] + 1e-9}, old.attrs))
    assert main(["recompute", str(archive), "--scheduler", address]) == RUNS_FAILED
    out = capsys.readouterr().out
    path = f"runs/r2/results/{OWN}"
    assert _lines(out)["run r2"] == (
        f"run r2: failed: archive {archive}: {path} (the result {OWN} of run r2) exists already with a "
        f"different result ({path} (run r2): array 'eq8' differs); results are never overwritten: "
        "recompute under other settings or --out")
    assert _lines(out)["run r3"] == f"run r3: {IDENTICAL}"
    assert _lines(out)["run r1"] == f"run r1: {IDENTICAL}" and "Traceback" not in out


def test_a_retried_write_that_finds_its_own_results_counts_them_as_done(archive):
    """What dask does after losing a worker mid-batch: the batch's tasks run again, and the
    write finds the runs the first attempt wrote (here r1) identical, and writes the others."""
    from pathcorr.recompute.batch import batch_holds
    from pathcorr.recompute.worker import Job, compute_batch, view_batch, write_batch

    job = Job(str(archive), None, RecomputeSettings(), OWN)
    first = compute_batch(job, ("r1",))
    write_batch(job, first, batch_holds(open_archive(archive), view_batch(first), {}))
    retry = compute_batch(job, ("r1", "r2"))
    lines, stats, _ = write_batch(job, retry, batch_holds(open_archive(archive), view_batch(retry), {}))
    assert [(line.run_id, line.error, line.note) for line in lines] == [("r1", "", IDENTICAL), ("r2", "", "")]
    assert all(s.runs.tolist() == [2] * len(s.names) for s in stats.values())
    assert set(r for r, v in _results(archive, OWN).items() if v is not None) == {"r1", "r2"}


def test_rerunning_into_an_out_archive_is_done_and_copies_nothing_twice(archive, tmp_path, clusters):
    out = tmp_path / "out.zarr"
    first = recompute(str(archive), clusters[1], training_id="t0002", out=str(out))
    again = recompute(str(archive), clusters[1], training_id="t0002", out=str(out))
    assert not first.failed and not first.identical
    assert not again.failed and [line.note for line in again.lines] == [IDENTICAL] * 3
    target = open_archive(out)
    assert [h.name for h in target.heads("trainings")] == ["t0001"]
    assert [h.name for h in target.heads("cells")] == ["c0001"]


def test_a_deleted_pipeline_result_fails_its_run_only(archive, clusters, capsys):
    shutil.rmtree(archive / f"runs/r1/results/{PIPELINE}")
    assert main(["recompute", str(archive), "--scheduler", clusters[1].scheduler.address]) == RUNS_FAILED
    out = capsys.readouterr().out
    assert _lines(out)["run r1"] == (f"run r1: failed: archive {archive}: runs/r1 is damaged: its child node "
                                     f"results/{PIPELINE} (listed in its completion record) is missing")
    assert "2 runs recomputed, 1 failed" in out
    assert _results(archive, OWN)["r1"] is None and _results(archive, OWN)["r2"] is not None


def test_a_scheduler_without_workers_is_said_and_times_out(archive, capsys):
    with LocalCluster(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as empty:  # a scheduler on this host, no worker
        code = main(["recompute", str(archive), "--scheduler", empty.scheduler_address, "--wait", "1"])
    captured = capsys.readouterr()
    assert code == 1 and "Traceback" not in captured.err
    said, error = captured.err.strip().splitlines()[-2:]
    address = empty.scheduler_address
    assert said == f"pathcorr: waiting up to 1 s for a dask worker to join the scheduler {address} (--wait)"
    assert error.startswith(f"pathcorr: error: no dask worker joined the scheduler {address} within 1 s "
                            "(--wait); nothing was recomputed")
    assert all(v is None for v in _results(archive, OWN).values())


class _LosingClient:
    """A client whose scheduler loses its only worker right after the first task is submitted
    (what a killed dask worker does to a scheduler that has no other)."""

    def __init__(self, client, cluster) -> None:
        self._client, self._cluster, self.lost = client, cluster, False

    def submit(self, *args, **kwargs):
        fut = self._client.submit(*args, **kwargs)
        if not self.lost:
            self.lost = True
            for worker in list(self._cluster.workers.values()):
                self._cluster.sync(worker.close)
        return fut

    def __getattr__(self, name):
        return getattr(self._client, name)


def test_losing_every_worker_mid_run_is_said_and_stops_with_the_count(archive, clusters):
    said = []
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster, set_as_default=False) as c:
        losing = _LosingClient(c, cluster)
        with pytest.raises(PathcorrError, match=r"every dask worker left the scheduler tcp://127\.0\.0\.1:"
                                                r"\d+ and none came back within 1 s \(--wait\); 0 of 3 runs "
                                                r"were done \(what was written is kept"):
            recompute(str(archive), losing, batch=1, wait=1, say=said.append)
    assert losing.lost and len(said) == 1 and said[0].startswith("no dask worker left on the scheduler")
    report = recompute(str(archive), clusters[1])  # with a worker again: everything is done
    assert not report.failed and len(report.lines) == 3


@pytest.mark.slow
def test_real_dask_scheduler_and_worker_processes_on_loopback(base, tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes started as a user would, on
    127.0.0.1; the recomputation through ``--scheduler`` writes what an in-process cluster
    writes, bit for bit."""
    import json as _json
    import os
    import subprocess
    import sys
    import time

    one, two = tmp_path / "one.zarr", tmp_path / "two.zarr"
    shutil.copytree(base, one)
    shutil.copytree(base, two)
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    worker = [sys.executable, "-m", "distributed.cli.dask_worker"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(Path(__file__).parents[1]),
                                                                     os.environ.get("PYTHONPATH")]))}
    file = tmp_path / "scheduler.json"
    started = [subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                 "--scheduler-file", str(file)], env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = _json.loads(file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for name in ("w1", "w2"):
            started.append(subprocess.Popen([*worker, address, "--host", "127.0.0.1", "--nthreads", "1",
                                             "--no-dashboard", "--name", name], env=env,
                                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        assert main(["recompute", str(one), "--scheduler", address, "--wait", "60"]) == 0
        with Client(address, timeout="10s") as client:
            assert len(client.scheduler_info()["workers"]) == 2
    finally:
        for process in started:
            process.terminate()
        for process in started:
            process.wait(timeout=30)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster, set_as_default=False) as client:
        recompute(str(two), client)
    a, b = _results(one, OWN), _results(two, OWN)
    assert set(a) == set(b) == {"r1", "r2", "r3"}
    for run_id in a:
        assert set(a[run_id].arrays) == set(b[run_id].arrays)
        for k in a[run_id].arrays:
            assert np.array_equal(a[run_id].arrays[k], b[run_id].arrays[k], equal_nan=True), (run_id, k)
