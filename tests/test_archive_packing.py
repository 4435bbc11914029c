"""A node's small arrays packed into one array (archive format 3).

Truths: the arrays written (bit for bit, NaN payloads included); zarr's own reading of the
pack, whose bytes at each recorded offset must be the array's bytes; damage to the pack must
name the node, the pack and the arrays it holds, while the node's other arrays and the other
nodes still read; nodes written without packing (format 2's layout) read as before.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

from pathcorr.archive import packing
from pathcorr.archive.packing import PACK
from pathcorr.archive.store import Node, open_archive
from pathcorr.errors import ArchiveError


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    eq8 = rng.normal(size=(42, 6))
    eq8[3] = np.nan
    return {
        "eq8": eq8,
        "ok": rng.random(42) > 0.2,
        "count": np.int64(-5) * np.ones((), np.int64),
        "empty": np.zeros((0, 6)),
        "small_int": np.arange(7, dtype=np.int16),
        "signed": np.array([np.nan, -np.nan, -0.0, np.inf], np.float32),
        "cov": rng.normal(size=(42, 6, 6)),
        "big": np.linspace(0.0, 1.0, 20_000),          # 160 kB: an array of its own
        "profile_z": np.arange(300, dtype=np.uint32),  # small, but kept loose by the writer
    }


@pytest.fixture
def written(tmp_path):
    archive = open_archive(tmp_path / "a", mode="a")
    arrays = _arrays()
    for name in ("r1", "r2"):
        archive.write_node(f"runs/{name}", Node(arrays, {"k": name}), loose=("profile_z",))
    return archive, tmp_path / "a", arrays


def test_small_arrays_share_one_pack_and_read_back_bit_for_bit(written):
    archive, root, arrays = written
    stored = sorted(p.name for p in (root / "runs/r1").iterdir())
    assert stored == sorted(["zarr.json", PACK, "big", "profile_z"])
    back = archive.read_node("runs/r1")
    assert list(back.arrays) == list(arrays)
    assert all(_same_bits(back.arrays[k], v) for k, v in arrays.items())
    only = archive.read_node("runs/r1", names=["ok", "big"]).arrays
    assert set(only) == {"ok", "big"} and _same_bits(only["ok"], arrays["ok"])
    assert set(archive.read_node("runs/r1", skip=("big", "cov")).arrays) == set(arrays) - {"big", "cov"}
    # zarr reads the pack as a plain uint8 array; each array's bytes sit at its recorded offset
    record = json.loads((root / "runs/r1/zarr.json").read_text())["attributes"]["pathcorr_complete"]
    data = zarr.open_array(root / "runs/r1" / PACK, mode="r")[...]
    assert data.dtype == np.uint8 and data.size == record["pack"]["shape"][0]
    for name, spec in record["arrays"].items():
        if name in ("big", "profile_z"):
            assert "at" not in spec
            assert _same_bits(zarr.open_array(root / "runs/r1" / name, mode="r")[...], arrays[name])
        else:
            raw = arrays[name].tobytes()
            assert data[spec["at"]:spec["at"] + len(raw)].tobytes() == raw


def test_one_small_array_alone_stays_a_zarr_array(tmp_path):
    archive = open_archive(tmp_path / "a", mode="a")
    archive.write_node("n", Node({"x": np.arange(5.0), "big": np.zeros(10_000)}))
    assert not (tmp_path / "a/n" / PACK).exists()
    assert zarr.open_array(tmp_path / "a/n/x", mode="r")[...].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]


@pytest.mark.parametrize("damage", ["flip", "truncate", "delete", "metadata"])
def test_a_damaged_pack_names_its_arrays_and_fails_them_only(written, damage):
    archive, root, arrays = written
    chunk = root / "runs/r1" / PACK / "c/0"
    raw = bytearray(chunk.read_bytes())
    if damage == "flip":
        raw[len(raw) // 2] ^= 0x10
        chunk.write_bytes(bytes(raw))
    elif damage == "truncate":
        chunk.write_bytes(bytes(raw[: len(raw) // 2]))
    elif damage == "delete":
        chunk.unlink()
    else:
        (root / "runs/r1" / PACK / "zarr.json").write_text("{}")
    with pytest.raises(ArchiveError, match=rf"archive {root}: runs/r1: the pack '{PACK}' holding arrays "
                                           r"'eq8', 'ok', .*'cov' is (corrupt|unreadable)"):
        archive.read_node("runs/r1")
    with pytest.raises(ArchiveError, match=rf"runs/r1: the pack '{PACK}' holding array 'ok' is"):
        archive.read_node("runs/r1", names=["ok"])
    loose = archive.read_node("runs/r1", names=["big", "profile_z"]).arrays
    assert _same_bits(loose["big"], arrays["big"]) and _same_bits(loose["profile_z"], arrays["profile_z"])
    other = archive.read_node("runs/r2").arrays
    assert all(_same_bits(other[k], v) for k, v in arrays.items())


def test_a_wrong_offset_in_the_record_is_found_by_the_arrays_crc(written):
    archive, root, _ = written
    doc_path = root / "runs/r1/zarr.json"
    doc = json.loads(doc_path.read_text())
    doc["attributes"]["pathcorr_complete"]["arrays"]["eq8"]["at"] += 8
    doc_path.write_text(json.dumps(doc))
    with pytest.raises(ArchiveError, match=rf"runs/r1: array 'eq8' \(packed in '{PACK}'\) is corrupt"):
        archive.read_node("runs/r1", names=["eq8"])
    assert archive.read_node("runs/r1", names=["ok"]).arrays["ok"].shape == (42,)
    doc["attributes"]["pathcorr_complete"]["arrays"]["eq8"]["at"] = 10**9
    doc_path.write_text(json.dumps(doc))
    with pytest.raises(ArchiveError, match=r"array 'eq8' \(packed in .*\) is unreadable .*outside the pack"):
        archive.read_node("runs/r1", names=["eq8"])
    del doc["attributes"]["pathcorr_complete"]["pack"]
    doc_path.write_text(json.dumps(doc))
    with pytest.raises(ArchiveError, match="runs/r1 is damaged: .*packed arrays without their pack"):
        archive.read_node("runs/r1", names=["big"])


def test_array_names_with_the_reserved_prefix_are_refused(tmp_path):
    archive = open_archive(tmp_path / "a", mode="a")
    with pytest.raises(ArchiveError, match="n: array 'pathcorr_pack' uses the reserved prefix 'pathcorr_'"):
        archive.write_node("n", Node({PACK: np.zeros(3), "x": np.zeros(2)}))
    assert archive.head("n") is None


def test_unpacked_nodes_of_format_2_read_beside_packed_ones(tmp_path, monkeypatch):
    archive = open_archive(tmp_path / "a", mode="a")
    arrays = _arrays()
    monkeypatch.setattr(packing, "PACK_MAX_BYTES", 0)  # format 2's layout: every array its own
    archive.write_node("runs/old", Node(arrays))
    monkeypatch.undo()
    archive.write_node("runs/new", Node(arrays))
    old = json.loads((tmp_path / "a/runs/old/zarr.json").read_text())["attributes"]["pathcorr_complete"]
    assert "pack" not in old and not (tmp_path / "a/runs/old" / PACK).exists()
    assert (tmp_path / "a/runs/new" / PACK).exists()
    for name in ("old", "new"):
        back = archive.read_node(f"runs/{name}").arrays
        assert all(_same_bits(back[k], v) for k, v in arrays.items())


def _plant(path: Path, age: float) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"x")
    then = time.time() - age
    os.utime(path, (then, then))
    return path


def test_the_sweep_leaves_a_complete_nodes_pack_alone(written):
    """A complete node's pack was renamed into place before it completed: not walked (a file
    there is not a killed writer's); an incomplete node's pack is swept like any of its files."""
    _, root, _ = written
    inside = _plant(root / "runs/r1" / PACK / "c/0.abc.partial", 600.0)
    (root / "runs/r2/zarr.json").write_text(json.dumps({"zarr_format": 3, "node_type": "group",
                                                        "attributes": {"pathcorr_writer": "x"}}))
    killed = _plant(root / "runs/r2" / PACK / "c/0.def.partial", 600.0)
    open_archive(root, mode="a")
    assert inside.exists() and not killed.exists()
