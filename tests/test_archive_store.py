"""The generic archive layer: bit-exact round trips, the format version, damage and overwrites.

The truth is the data written: every array must come back with the same dtype, shape and
bytes (NaN payloads included); every kind of damage must surface as ArchiveError naming the
archive, the node and the array, while the other nodes still read.
"""

from __future__ import annotations

import itertools
import json
import uuid
from pathlib import Path

import numpy as np
import pytest
import zarr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from zarr.codecs import BytesCodec

from pathcorr.archive.store import (
    COMPLETE,
    DAMAGED,
    FORMAT_ATTR,
    FORMAT_VERSION,
    Node,
    open_archive,
)
from pathcorr.errors import ArchiveError


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _chunk_file(root: Path, node: str, array: str) -> Path:
    files = [p for p in (root / node / array / "c").rglob("*") if p.is_file()]
    assert len(files) == 1, files
    return files[0]


@pytest.fixture
def archive(tmp_path):
    return open_archive(tmp_path / "a", mode="a")


@pytest.fixture(scope="module")
def shared(tmp_path_factory):
    """One archive for the property test (a new node name per example)."""
    return open_archive(tmp_path_factory.mktemp("prop") / "a", mode="a"), itertools.count()


_DTYPES = st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.uint16, np.bool_])
_ARRAYS = _DTYPES.flatmap(lambda dt: hnp.arrays(
    dt, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5),
    elements=st.floats(allow_nan=True, allow_infinity=True, width=32) if np.dtype(dt).kind == "f" else None,
))
_ATTRS = st.dictionaries(st.text(min_size=1, max_size=8).filter(lambda k: not k.startswith("pathcorr_")),
                         st.none() | st.booleans() | st.integers(-10**9, 10**9) | st.text(max_size=20)
                         | st.lists(st.floats(allow_nan=False, allow_infinity=False), max_size=3),
                         max_size=4)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(arrays=st.dictionaries(st.from_regex(r"[a-z][a-z0-9_]{0,6}", fullmatch=True), _ARRAYS, max_size=4),
       attrs=_ATTRS)
def test_any_node_round_trips_bit_for_bit(shared, arrays, attrs):
    archive, counter = shared
    path = f"nodes/n{next(counter)}"
    archive.write_node(path, Node(arrays, attrs))
    back = archive.read_node(path)
    assert set(back.arrays) == set(arrays)
    assert all(_same_bits(back.arrays[k], np.asarray(v)) for k, v in arrays.items())
    assert back.attrs == attrs
    assert archive.head(path).status == COMPLETE


@settings(max_examples=20, deadline=None)
@given(a=_ARRAYS)
def test_uncompressed_arrays_are_stored_as_zarr_itself_stores_them(tmp_path_factory, a):
    """The store writes small arrays' metadata and chunk itself: the files must be those
    zarr's own array API writes for the same array (and zarr must read them back)."""
    root = tmp_path_factory.mktemp("z")
    open_archive(root / "a", mode="a").write_node("n", Node({"x": a}))
    fill = np.nan if a.dtype.kind == "f" else (False if a.dtype.kind == "b" else 0)
    ref = zarr.create_array(root / "ref", shape=a.shape, dtype=a.dtype,
                            chunks=tuple(max(1, n) for n in a.shape),
                            fill_value=fill, compressors=None, filters=None,
                            serializer=BytesCodec(endian="little"), zarr_format=3,
                            chunk_key_encoding={"name": "default", "separator": "/"},
                            config={"write_empty_chunks": True})
    ref[...] = a
    ours = sorted(p.relative_to(root / "a/n/x") for p in (root / "a/n/x").rglob("*") if p.is_file())
    theirs = sorted(p.relative_to(root / "ref") for p in (root / "ref").rglob("*") if p.is_file())
    assert ours == theirs
    for rel in ours:
        mine, zarrs = (root / "a/n/x" / rel).read_bytes(), (root / "ref" / rel).read_bytes()
        assert mine == zarrs if rel.name != "zarr.json" else json.loads(mine) == json.loads(zarrs)
    assert _same_bits(zarr.open_array(root / "a/n/x", mode="r")[...], a)


def test_nan_payloads_and_large_compressed_arrays_round_trip(archive, tmp_path):
    rng = np.random.default_rng(3)
    signed = np.array([np.nan, -np.nan, np.inf, -0.0, 1.5])
    profiles = np.round(rng.normal(size=(40, 1280, 2)), 3)  # compressible, like real profiles
    profiles[3, 100:200] = np.nan
    archive.write_node("runs/r1", Node({"signed": signed, "profiles": profiles}))
    back = archive.read_node("runs/r1").arrays
    assert _same_bits(back["signed"], signed)
    assert np.signbit(back["signed"][1]) and not np.signbit(back["signed"][0])
    assert _same_bits(back["profiles"], profiles)
    meta = json.loads((tmp_path / "a/runs/r1/profiles/zarr.json").read_text())
    assert [c["name"] for c in meta["codecs"]] == ["bytes", "blosc"]
    assert _chunk_file(tmp_path / "a", "runs/r1", "profiles").stat().st_size < profiles.nbytes


def test_children_are_complete_nodes_and_parents_are_zarr_groups(archive, tmp_path):
    archive.write_node("runs/r1", Node({"x": np.ones(3)}, {"a": 1}),
                       {"results/est": Node({"cov": np.eye(6)}, {"b": 2})})
    assert [h.name for h in archive.heads("runs/r1/results")] == ["est"]
    assert archive.read_node("runs/r1/results/est").attrs == {"b": 2}
    for group in ("runs", "runs/r1/results"):
        doc = json.loads((tmp_path / "a" / group / "zarr.json").read_text())
        assert doc["node_type"] == "group" and doc["zarr_format"] == 3


def test_new_nodes_get_the_next_free_name(archive):
    names = [archive.write_new_node("trainings", "t", Node({"x": np.arange(i + 1.0)})) for i in range(3)]
    assert names == ["t0001", "t0002", "t0003"]
    assert archive.read_node("trainings/t0002").arrays["x"].tolist() == [0.0, 1.0]


def test_an_existing_node_is_never_overwritten(archive, tmp_path):
    archive.write_node("runs/r1", Node({"x": np.arange(3.0)}, {"v": 1}))
    before = {p: p.read_bytes() for p in (tmp_path / "a/runs/r1").rglob("*") if p.is_file()}
    with pytest.raises(ArchiveError, match=r"runs/r1 exists already.*never overwritten"):
        archive.write_node("runs/r1", Node({"x": np.zeros(3)}, {"v": 2}))
    after = {p: p.read_bytes() for p in (tmp_path / "a/runs/r1").rglob("*") if p.is_file()}
    assert after == before


@pytest.mark.parametrize("node, match", [
    (Node({"s": np.array(["a", "b"])}), "dtype <U1.*strings belong in the attributes"),
    (Node({"bad name": np.ones(2)}), "not a valid archive name"),
    (Node({}, {"x": float("nan")}), "not plain JSON"),
    (Node({}, {"x": object()}), "not plain JSON"),
    (Node({}, {"pathcorr_complete": 1}), "reserved prefix"),
])
def test_invalid_nodes_are_refused_before_anything_is_written(archive, node, match):
    with pytest.raises(ArchiveError, match=match):
        archive.write_node("runs/r1", node)
    assert archive.head("runs/r1") is None


def test_read_only_archives_refuse_writes(archive, tmp_path):
    reader = open_archive(tmp_path / "a")
    with pytest.raises(ArchiveError, match="read-only"):
        reader.write_node("runs/r1", Node())


def _set_root_attrs(root: Path, attrs: dict) -> None:
    doc = json.loads((root / "zarr.json").read_text())
    doc["attributes"] = attrs
    (root / "zarr.json").write_text(json.dumps(doc))


def test_unknown_format_version_is_refused(archive, tmp_path):
    _set_root_attrs(tmp_path / "a", {FORMAT_ATTR: FORMAT_VERSION + 1})
    for mode in ("r", "a"):
        with pytest.raises(ArchiveError, match=rf"archive {tmp_path / 'a'}: unknown archive format "
                                               rf"version {FORMAT_VERSION + 1}; this pathcorr reads "
                                               rf"version {FORMAT_VERSION}"):
            open_archive(tmp_path / "a", mode=mode)


def test_a_zarr_group_without_format_attribute_is_not_an_archive(archive, tmp_path):
    _set_root_attrs(tmp_path / "a", {})
    with pytest.raises(ArchiveError, match="not a pathcorr archive"):
        open_archive(tmp_path / "a")


@pytest.mark.parametrize("damage, match", [
    (lambda root: (root / "zarr.json").write_text("{not json"), "its root metadata zarr.json is unreadable"),
    (lambda root: (root / "zarr.json").unlink(), "no zarr.json at its root but not empty: damaged"),
])
def test_damaged_root_metadata_is_an_archive_error(archive, tmp_path, damage, match):
    archive.write_node("runs/r1", Node({"x": np.ones(2)}))
    damage(tmp_path / "a")
    with pytest.raises(ArchiveError, match=rf"archive {tmp_path / 'a'}: {match}"):
        open_archive(tmp_path / "a")


def test_opening_needs_an_archive_or_an_empty_place(tmp_path):
    with pytest.raises(ArchiveError, match="no archive there"):
        open_archive(tmp_path / "missing")
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("x")
    with pytest.raises(ArchiveError, match="not empty: damaged, or not an archive; refusing"):
        open_archive(tmp_path / "busy", mode="a")
    with pytest.raises(ArchiveError, match="unknown archive mode 'w'; valid choices: a, r"):
        open_archive(tmp_path / "missing", mode="w")


@pytest.mark.parametrize("damage", ["flip", "truncate", "delete"])
def test_a_damaged_chunk_fails_its_node_only(archive, tmp_path, damage):
    data = {"small": np.arange(12.0).reshape(4, 3), "big": np.linspace(0.0, 1.0, 20000)}
    for name in ("r1", "r2"):
        archive.write_node(f"runs/{name}", Node(data))
    for array in ("small", "big"):
        chunk = _chunk_file(tmp_path / "a", "runs/r1", array)
        raw = bytearray(chunk.read_bytes())
        if damage == "flip":
            raw[len(raw) // 2] ^= 0x5A
            chunk.write_bytes(bytes(raw))
        elif damage == "truncate":
            chunk.write_bytes(bytes(raw[: len(raw) // 3]))
        else:
            chunk.unlink()
        with pytest.raises(ArchiveError, match=rf"archive {tmp_path / 'a'}: runs/r1: array '{array}' is "
                                               r"(corrupt|unreadable)"):
            archive.read_node("runs/r1", names=[array])
    other = archive.read_node("runs/r2").arrays
    assert all(_same_bits(other[k], v) for k, v in data.items())


def test_damaged_node_metadata_is_listed_and_named(archive, tmp_path):
    for name in ("r1", "r2", "r3"):
        archive.write_node(f"runs/{name}", Node({"x": np.ones(2)}))
    (tmp_path / "a/runs/r1/zarr.json").write_text("garbage")
    (tmp_path / "a/runs/r2/x/zarr.json").unlink()
    heads = {h.name: h for h in archive.heads("runs")}
    assert heads["r1"].status == DAMAGED and "unreadable" in heads["r1"].problem
    assert heads["r3"].status == COMPLETE
    with pytest.raises(ArchiveError, match="runs/r1 is damaged"):
        archive.read_node("runs/r1")
    with pytest.raises(ArchiveError, match="runs/r2: array 'x' is unreadable"):
        archive.read_node("runs/r2")
    (tmp_path / "a/runs/r3/zarr.json").unlink()
    assert archive.head("runs/r3").status == DAMAGED
    with pytest.raises(ArchiveError, match="runs/r3 is damaged: its metadata zarr.json is missing"):
        archive.read_node("runs/r3")


def test_unknown_array_names_list_the_valid_ones(archive):
    archive.write_node("runs/r1", Node({"eq8": np.zeros((2, 6)), "ok": np.ones(2, bool)}))
    with pytest.raises(ArchiveError, match=r"runs/r1: unknown array 'eq9'; valid choices: eq8, ok"):
        archive.read_node("runs/r1", names=["eq9"])


def test_store_urls_work_like_directories():
    url = f"memory://pathcorr-test-{uuid.uuid4().hex}/a"
    archive = open_archive(url, mode="a")
    archive.write_node("runs/r1", Node({"x": np.arange(4.0)}, {"k": "v"}))
    again = open_archive(url)
    assert again.read_node("runs/r1").arrays["x"].tolist() == [0.0, 1.0, 2.0, 3.0]
    with pytest.raises(ArchiveError, match="exists already"):
        archive.write_node("runs/r1", Node())
