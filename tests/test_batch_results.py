"""Batch results (:mod:`pathcorr.archive.batch_results`): many runs' results in one node.

Truths: each run's result as a node of its own would hold it (arrays bit for bit, NaN
payloads included, the same attributes); the archive's durability rules (write-once, a
killed writer's node never read as data, a corrupt chunk named).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from pathcorr.archive import CellRecord, RunRecord, add_result, open_archive, read_run, write_cell, write_run
from pathcorr.archive.batch_results import (
    _INDEX,
    RECOMPUTATIONS,
    locate,
    read_results,
    results_of,
    split,
    write_results,
)
from pathcorr.archive.nodes import INCOMPLETE, Node, NodeExists
from pathcorr.archive.packing import PACK
from pathcorr.errors import ArchiveError

NAME = "recomputed.own.0123abcd"


def _result(k: int, rows: int = 5) -> Node:
    rng = np.random.default_rng(k)
    a = rng.normal(size=(rows, 6))
    a[k % rows, 2] = np.nan
    return Node({"eq8": a, "estimate.cov": rng.normal(size=(rows, 6, 6)), "tables.held": a[:, 0] > 0,
                 "estimate.T": np.eye(4) * k},
                {"estimate": {"iterations": k, "converged": True, "solve_time": 0.001 * k},
                 "tables": [{"program": "weld", "status": ["ok"] * rows}], "previous_run": f"r{k - 1}"})


def _archive(tmp_path: Path, runs: int = 4) -> Path:
    root = tmp_path / "a.zarr"
    archive = open_archive(root, mode="a")
    cell = write_cell(archive, CellRecord("c", "c.toml", "name = 'c'\n"))
    for k in range(1, runs + 1):
        write_run(archive, RunRecord(f"r{k}", f"2026-05-0{k}T10:00:00Z", f"wo-{k}", ("P1",), np.eye(4)[None],
                                     np.zeros(1), 1.0, None, None, cell_id=cell))
    return root


def _same(a: Node, b: Node) -> bool:
    return (a.arrays.keys() == b.arrays.keys()
            and all(a.arrays[n].dtype == b.arrays[n].dtype and a.arrays[n].shape == b.arrays[n].shape
                    and a.arrays[n].tobytes() == b.arrays[n].tobytes() for n in a.arrays)
            and json.loads(json.dumps(dict(a.attrs))) == json.loads(json.dumps(dict(b.attrs))))


def test_each_run_reads_back_what_a_node_of_its_own_would_hold(tmp_path):
    root = _archive(tmp_path)
    archive = open_archive(root, mode="a")
    results = {f"r{k}": _result(k) for k in (1, 2, 3)}
    assert write_results(archive, NAME, results) == (f"{RECOMPUTATIONS}/{NAME}/r1",)
    fresh = open_archive(root)
    where = locate(fresh, NAME, ["r1", "r2", "r3", "r4"])
    assert where == dict.fromkeys(("r1", "r2", "r3"), f"{RECOMPUTATIONS}/{NAME}/r1")
    got = read_results(fresh, NAME, set(where.values()))
    for r, want in results.items():  # bit for bit, as one node of its own stores it
        add_result(archive, r, "single", want)
        assert _same(got[r], fresh.read_node(f"runs/{r}/results/single")), r
        assert _same(read_run(fresh, r, profiles=False).results[NAME], got[r])  # what 'runs show' reads
    assert NAME not in read_run(fresh, "r4", profiles=False).results and results_of(fresh, "r4") == {}


def test_runs_of_other_shapes_go_to_nodes_of_their_own_and_nodes_are_write_once(tmp_path):
    archive = open_archive(_archive(tmp_path), mode="a")
    written = write_results(archive, NAME, {"r1": _result(1), "r2": _result(2, rows=7), "r3": _result(3)})
    assert written == (f"{RECOMPUTATIONS}/{NAME}/r1", f"{RECOMPUTATIONS}/{NAME}/r2")
    assert split(archive.read_node(written[0]))["r3"].arrays["eq8"].shape == (5, 6)
    with pytest.raises(NodeExists):
        write_results(archive, NAME, {"r1": _result(9)})
    assert _same(read_results(archive, NAME, written)["r1"], read_results(archive, NAME, written[:1])["r1"])
    assert np.array_equal(read_results(archive, NAME, written)["r1"].arrays["eq8"], _result(1).arrays["eq8"],
                          equal_nan=True)


def test_a_killed_writers_node_is_never_data_and_a_corrupt_chunk_is_named(tmp_path):
    root = _archive(tmp_path)
    archive = open_archive(root, mode="a")
    write_results(archive, NAME, {"r1": _result(1), "r2": _result(2)})
    write_results(archive, NAME, {"r3": _result(3, rows=7)})
    doc = root / RECOMPUTATIONS / NAME / "r3" / "zarr.json"  # r3's writer killed before completing
    meta = json.loads(doc.read_text())
    meta["attributes"].pop("pathcorr_complete")
    meta["attributes"]["pathcorr_writer"] = "x"
    doc.write_text(json.dumps(meta))
    _INDEX.clear()  # another process: this one's index knows r3's node as the complete one it wrote
    fresh = open_archive(root)
    where = locate(fresh, NAME, ["r1", "r2", "r3"])
    assert where["r3"].status == INCOMPLETE and NAME not in read_run(fresh, "r3", profiles=False).results
    # the batch node's small arrays are packed in one array (archive format 3, packing.py)
    chunk = next(p for p in (root / RECOMPUTATIONS / NAME / "r1" / PACK / "c").rglob("*") if p.is_file())
    chunk.write_bytes(chunk.read_bytes()[:-8] + b"\0" * 8)
    named = f"{RECOMPUTATIONS}/{NAME}/r1: the pack '{PACK}' holding arrays 'eq8', .* is (corrupt|unreadable)"
    with pytest.raises(ArchiveError, match=named):
        read_run(open_archive(root), "r2", profiles=False)
    shutil.rmtree(root / RECOMPUTATIONS / NAME / "r1")
    assert locate(open_archive(root), NAME, ["r1", "r2"]) == {}


def test_a_killed_writers_temporary_files_in_a_batch_node_are_swept(tmp_path):
    root = _archive(tmp_path)
    write_results(open_archive(root, mode="a"), NAME, {"r1": _result(1)})
    node = root / RECOMPUTATIONS / NAME / "r2"  # a writer killed mid-array: claim and a temporary file
    (node / "eq8" / "c").mkdir(parents=True)
    (node / "zarr.json").write_text(json.dumps({"zarr_format": 3, "node_type": "group",
                                                "attributes": {"runs": ["r2"], "pathcorr_writer": "x"}}))
    old = node / "eq8" / "c" / "0.partial"
    old.write_bytes(b"half")
    os.utime(old, (1.0, 1.0))
    open_archive(root, mode="a")  # a writer opens the archive: it sweeps
    assert not old.exists()
    _INDEX.clear()
    assert locate(open_archive(root), NAME, ["r1", "r2"])["r2"].status == INCOMPLETE
