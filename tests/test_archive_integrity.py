"""Archive integrity (issue 16, item 7): what an edit, a deletion, a race or a killed writer
leaves behind is reported as damage naming the node, or cleaned, never read silently.

Truths: the records the writers were given (every intact node still reads bit for bit), the
files planted on disk, and the number of cell nodes actually on disk.
"""

from __future__ import annotations

import json
import os
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from pathcorr.archive import (
    COMPLETE,
    DAMAGED,
    CellRecord,
    integrity,
    list_runs,
    open_archive,
    read_cell,
    read_run,
    write_cell,
)
from pathcorr.archive.results import PIPELINE
from pathcorr.archive.store import ArchiveStore, Node
from pathcorr.cli import main
from pathcorr.errors import ArchiveError
from pathcorr.simulation.job_archive import archive_job


@pytest.fixture(scope="module")
def job(default_cell):
    from pathcorr.simulation.job import run_job

    return run_job(default_cell, seed=1)


@pytest.fixture(scope="module")
def base(job, tmp_path_factory) -> Path:
    """Runs r1, r2 (each with its pipeline result, one cell, two trainings)."""
    root = tmp_path_factory.mktemp("base") / "a.zarr"
    archive = open_archive(root, mode="a")
    text = Path(job.cell.source).read_text(encoding="utf-8")
    for i in (1, 2):
        archive_job(archive, job, text, f"2026-05-0{i}T10:00:00Z", f"r{i}", f"body-{i}")
    return root


@pytest.fixture
def root(base, tmp_path) -> Path:
    shutil.copytree(base, tmp_path / "a.zarr")
    return tmp_path / "a.zarr"


def _edit(path: Path, edit) -> None:
    doc = json.loads(path.read_text())
    edit(doc["attributes"])
    path.write_text(json.dumps(doc))


def _one_line_error(capsys, argv: list[str], *parts: str) -> str:
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert captured.err.startswith("pathcorr: error: archive ") and captured.err.count("\n") == 1
    assert "Traceback" not in captured.err + captured.out
    for part in parts:
        assert part in captured.err, captured.err
    return captured.err


@pytest.mark.parametrize("field, value", [("workobject_id", "body-9999"), ("point_names", ["P1", "P2"])])
def test_an_edited_run_attribute_is_damage_naming_the_run(root, job, capsys, field, value):
    _edit(root / "runs/r1/zarr.json", lambda a: a.__setitem__(field, value))
    infos = {i.run_id: i for i in list_runs(open_archive(root))}
    assert infos["r1"].status == DAMAGED and "attributes were changed" in infos["r1"].problem
    assert infos["r2"].status == COMPLETE
    _one_line_error(capsys, ["runs", "show", str(root), "r1"],
                    "runs/r1 is damaged: its attributes were changed after it was completed")
    assert main(["runs", "list", str(root)]) == 0
    assert "damaged" in capsys.readouterr().out
    run = read_run(open_archive(root), "r2")  # the other run is untouched
    assert run.workobject_id == "body-2"
    assert np.array_equal(run.corrections.eq8, job.corrections.eq8, equal_nan=True)


def test_an_edited_result_attribute_damages_the_result_and_its_run(root, capsys):
    _edit(root / f"runs/r1/results/{PIPELINE}/zarr.json", lambda a: a.__setitem__("previous_run", "r0"))
    archive = open_archive(root)
    assert archive.head(f"runs/r1/results/{PIPELINE}").status == DAMAGED
    with pytest.raises(ArchiveError, match=f"runs/r1/results/{PIPELINE} is damaged: its attributes"):
        archive.read_node(f"runs/r1/results/{PIPELINE}")
    _one_line_error(capsys, ["runs", "show", str(root), "r1"],
                    f"runs/r1 is damaged: its child node results/{PIPELINE}")


def test_a_deleted_result_node_that_the_run_lists_is_damage(root, capsys):
    shutil.rmtree(root / f"runs/r1/results/{PIPELINE}")
    info = {i.run_id: i for i in list_runs(open_archive(root))}["r1"]
    assert info.status == DAMAGED
    assert info.problem == f"its child node results/{PIPELINE} (listed in its completion record) is missing"
    _one_line_error(capsys, ["runs", "show", str(root), "r1"], "runs/r1 is damaged", f"results/{PIPELINE}",
                    "is missing")
    assert read_run(open_archive(root), "r2").results[PIPELINE].arrays  # r2 still reads, with its result


def test_a_result_added_later_is_not_listed_and_can_be_deleted(root):
    archive = open_archive(root, mode="a")
    from pathcorr.archive import add_result

    add_result(archive, "r1", "notes", Node({"x": np.arange(3.0)}, {"k": 1}))
    assert set(read_run(archive, "r1").results) == {PIPELINE, "notes"}
    shutil.rmtree(root / "runs/r1/results/notes")
    assert set(read_run(archive, "r1").results) == {PIPELINE}


def test_records_written_before_the_attribute_check_still_read(root, job):
    """Old archives: a completion record of arrays alone (no attrs_crc32, no children) reads as
    before; their attributes are not checked (nothing to check them against)."""
    for path in (root / "runs/r1/zarr.json", root / f"runs/r1/results/{PIPELINE}/zarr.json"):
        _edit(path, lambda a: a.update(pathcorr_complete={  # the pack (format 3) is not a check
            k: v for k, v in a["pathcorr_complete"].items() if k in ("arrays", "pack")}))
    _edit(root / "runs/r1/zarr.json", lambda a: a.__setitem__("workobject_id", "body-old"))
    run = read_run(open_archive(root), "r1")
    assert run.workobject_id == "body-old" and set(run.results) == {PIPELINE}
    assert np.array_equal(run.corrections.eq8, job.corrections.eq8, equal_nan=True)


@pytest.mark.parametrize("version, shown",
                         [(True, "true"), (1.0, "1.0"), ("1", '"1"'), (3.0, "3.0"), (4, "4")])
def test_only_the_integer_format_versions_1_2_and_3_are_accepted(root, capsys, version, shown):
    _edit(root / "zarr.json", lambda a: a.__setitem__("pathcorr_archive_format", version))
    for mode in ("r", "a"):
        with pytest.raises(ArchiveError, match=f"unknown archive format version {shown}; this pathcorr "
                                               "reads version 3 .and 1, 2"):
            open_archive(root, mode=mode)
    _one_line_error(capsys, ["runs", "list", str(root)], f"unknown archive format version {shown}")


@pytest.mark.parametrize("version", [1, 2])
def test_an_older_archive_reads_as_is_and_is_upgraded_when_written_to(root, job, version):
    _edit(root / "zarr.json", lambda a: a.__setitem__("pathcorr_archive_format", version))
    run = read_run(open_archive(root), "r1")
    assert np.array_equal(run.corrections.eq8, job.corrections.eq8, equal_nan=True)
    assert json.loads((root / "zarr.json").read_text())["attributes"]["pathcorr_archive_format"] == version
    open_archive(root, mode="a")
    assert json.loads((root / "zarr.json").read_text())["attributes"]["pathcorr_archive_format"] == 3


def _cell_nodes(root: Path) -> list[str]:
    return sorted(p.parent.name for p in (root / "cells").glob("*/zarr.json"))


def test_concurrent_first_writers_store_the_cell_once(tmp_path, monkeypatch):
    """Three writers that all looked before any of them claimed a name (forced by a barrier
    after each one's first look) get the same id, and one cell is on disk."""
    root = tmp_path / "a.zarr"
    open_archive(root, mode="a")
    cell = CellRecord("cell", "cell.toml", "[cell]\nname = 'cell'\n")
    barrier, local, original = threading.Barrier(3), threading.local(), ArchiveStore.heads

    def heads(self, parent):
        got = original(self, parent)
        if parent == "cells" and not getattr(local, "looked", False):
            local.looked = True
            barrier.wait(timeout=30)
        return got

    monkeypatch.setattr(ArchiveStore, "heads", heads)
    ids, errors = [], []

    def writer() -> None:
        try:
            ids.append(write_cell(open_archive(root, mode="a"), cell))
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=writer) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors and len(ids) == 3 and len(set(ids)) == 1, (ids, errors)
    assert _cell_nodes(root) == [ids[0]]
    assert [p.name for p in (root / "cells").iterdir() if p.is_dir()] == [ids[0]]  # withdrawn: gone
    assert read_cell(open_archive(root), ids[0]) == cell
    monkeypatch.setattr(ArchiveStore, "heads", original)
    assert write_cell(open_archive(root, mode="a"), cell) == ids[0]


def test_a_killed_first_writer_of_the_cell_blocks_nobody(tmp_path, monkeypatch):
    """A claim whose writer died never completes: the next writer waits WAIT_FOR_WRITER s, then
    writes the cell itself (once); the writer after that finds it at once."""
    monkeypatch.setattr(integrity, "WAIT_FOR_WRITER", 0.2)
    root = tmp_path / "a.zarr"
    open_archive(root, mode="a")
    cell = CellRecord("cell", "cell.toml", "text")
    (root / "cells/c0001").mkdir(parents=True)
    (root / "cells/c0001/zarr.json").write_text(json.dumps({"zarr_format": 3, "node_type": "group",
        "attributes": {"name": "cell", "source": "cell.toml", "sha256": cell.sha256,
                       "pathcorr_writer": "dead"}}))
    assert write_cell(open_archive(root, mode="a"), cell) == "c0002"
    assert write_cell(open_archive(root, mode="a"), cell) == "c0002"
    assert _cell_nodes(root) == ["c0001", "c0002"]


def _plant(path: Path, age: float) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"half a file")
    t = time.time() - age
    os.utime(path, (t, t))
    return path


def test_the_next_writer_removes_old_partial_files_only(root, job):
    old = 2 * integrity.PARTIAL_MAX_AGE
    # where a killed writer leaves them: in the groups, and anywhere in a node it did not complete
    killed = root / "runs/r3"
    killed.mkdir()
    (killed / "zarr.json").write_text(json.dumps({"zarr_format": 3, "node_type": "group",
                                                  "attributes": {"pathcorr_writer": "dead"}}))
    stale = [_plant(root / "zarr.abc.partial", old), _plant(root / "runs/zarr.abc.partial", old),
             _plant(root / "runs/r1/results/zarr.abc.partial", old),
             _plant(killed / "zarr.def.partial", old), _plant(killed / "eq8/c/0/0.abc.partial", old),
             _plant(root / "runs/r4/zarr.abc.partial", old)]  # killed before its claim was renamed
    fresh = [_plant(root / "runs/zarr.live.partial", 1.0), _plant(killed / "eq8/c/0/1.live.partial", 1.0)]
    assert sorted(open_archive(root).sweep()) == []  # read only: nothing removed
    open_archive(root, mode="a")
    assert not any(p.exists() for p in stale) and all(p.exists() for p in fresh)
    infos = {i.run_id: i.status for i in list_runs(open_archive(root))}
    assert infos == {"r1": COMPLETE, "r2": COMPLETE, "r3": "incomplete", "r4": "incomplete"}
    for run_id in ("r1", "r2"):
        assert np.array_equal(read_run(open_archive(root), run_id).corrections.eq8, job.corrections.eq8,
                              equal_nan=True)
