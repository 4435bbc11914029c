"""What the archive checks beyond the arrays: attributes, listed children, the format version,
and the sweep of the temporary files killed writers leave (docs/archive.md, "Durability").

* :func:`completion_record` is what a node's writer stores last (``pathcorr_complete``):
  per array its shape, dtype and CRC-32, the CRC-32 of the node's attributes
  (:func:`attrs_crc`) and the child nodes written with it;
* :func:`record_problem` says what is wrong with a node's record and attributes (``None``:
  nothing); records of archives written before the attribute check (no ``attrs_crc32`` /
  ``children``) are read as before, without those two checks;
* :func:`version_problem`: only the integer :data:`FORMAT_VERSION` is accepted (not ``true``,
  not ``1.0``);
* :func:`earlier_claim` lets concurrent first writers of the same content store it once;
* :func:`sweep_partials` removes a directory archive's old ``*.partial`` files.
"""

from __future__ import annotations

import asyncio
import json
import os
import time
import zlib
from collections.abc import Awaitable, Callable, Collection, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from .nodes import COMPLETE, DAMAGED, PARTIAL, Head
from .packing import PACK, PACK_ATTR

COMPLETE_ATTR = "pathcorr_complete"
"""Group attribute written last: the completion record ``{"arrays": {name: spec}, ...}``."""
WRITER_ATTR = "pathcorr_writer"
"""Group attribute: the random token of the writer that claimed the node."""
FORMAT_ATTR = "pathcorr_archive_format"
"""Root attribute holding the version of pathcorr's archive layout."""
FORMAT_VERSION = 3
"""The layout version this code writes (2: profiles as scaled integers, prune records; 3: a
node's small arrays packed into one, :mod:`pathcorr.archive.packing`)."""
READ_VERSIONS = (1, 2, 3)
"""The layout versions this code reads; an older archive opened for writing is upgraded."""
WAIT_FOR_WRITER = 10.0
"""Seconds a writer waits for another writer's earlier claim of the same content to complete
before taking it for a killed writer's (:func:`earlier_claim`)."""
PARTIAL_MAX_AGE = 60.0
"""Seconds after which a temporary file can no longer belong to a live write (one file takes
milliseconds) and the next writer removes it."""


def attrs_crc(attrs: Mapping[str, Any]) -> int:
    """CRC-32 of a node's attributes (all but the completion record) as canonical JSON."""
    body = {k: v for k, v in attrs.items() if k != COMPLETE_ATTR}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return zlib.crc32(text.encode())


def completion_record(arrays: Mapping[str, Mapping[str, Any]], attrs: Mapping[str, Any],
                      children: list[str], pack: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The record completing a node: array specs, the attributes' CRC, the children's paths
    (relative to the node) written with it, and the spec of its pack if it has packed arrays."""
    record = {"arrays": dict(arrays), "attrs_crc32": attrs_crc(attrs), "children": sorted(children)}
    return record if pack is None else {**record, PACK_ATTR: dict(pack)}


def record_problem(record: object, attrs: Mapping[str, Any]) -> str | None:
    """What is wrong with a node's completion ``record`` and its ``attrs``; None: nothing."""
    arrays = record.get("arrays") if isinstance(record, dict) else None
    if not (isinstance(arrays, dict) and all(
            isinstance(s, dict) and {"shape", "dtype", "crc32"} <= s.keys() for s in arrays.values())):
        return "its completion record is malformed"
    pack = record.get(PACK_ATTR)
    if any("at" in s for s in arrays.values()) and not (
            isinstance(pack, dict) and {"shape", "dtype", "crc32"} <= pack.keys()):
        return "its completion record is malformed (packed arrays without their pack)"
    children = record.get("children", [])
    if not (isinstance(children, list) and all(isinstance(c, str) for c in children)):
        return "its completion record is malformed (children)"
    if "attrs_crc32" in record and record["attrs_crc32"] != attrs_crc(attrs):
        return ("its attributes were changed after it was completed (they do not match its "
                "completion record)")
    return None


def version_problem(version: object) -> str | None:
    """Why a root's ``pathcorr_archive_format`` value is not readable here; None if it is."""
    if type(version) is int and version in READ_VERSIONS:
        return None
    return (f"unknown archive format version {json.dumps(version)}; this pathcorr reads version "
            f"{FORMAT_VERSION} (and 1, 2, upgraded when written to)")


async def upgrade_root(store: Any) -> bool:
    """Set an older readable archive's root version to :data:`FORMAT_VERSION` before writing
    (a version-1 reader would take a run's integer profiles for no profiles, a version-2 reader
    a node's packed arrays for missing ones, i.e. damage); whether
    it was upgraded. One atomic replace of the root document; its other attributes are kept."""
    from zarr.core.buffer import default_buffer_prototype

    from .nodes import doc_key, group_doc

    buf = await store.get(doc_key(""), prototype=default_buffer_prototype())
    attrs = json.loads(buf.to_bytes()).get("attributes", {})
    if attrs.get(FORMAT_ATTR) == FORMAT_VERSION:
        return False
    await store.set(doc_key(""), group_doc({**attrs, FORMAT_ATTR: FORMAT_VERSION}))
    return True


def _number(name: str) -> int:
    digits = name.lstrip("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ")
    return int(digits) if digits.isdigit() else -1


async def earlier_claim(heads: Callable[[], Awaitable[Sequence[Head]]], mine: str, key: str, value: Any,
                        wait: float | None = None) -> str | None:
    """After claiming the node ``mine`` (``<prefix><n>``) whose attribute ``key`` is ``value``:
    the name of an earlier-numbered node of the same value that is complete, or completes
    within ``wait`` s (default :data:`WAIT_FOR_WRITER`) if in progress; None if ours is the
    first one alive. ``heads()`` lists the siblings (incomplete ones carry the attributes of
    their claim)."""
    number, dead = _number(mine), set()
    deadline = time.monotonic() + (WAIT_FOR_WRITER if wait is None else wait)
    while True:
        earlier = [h for h in await heads() if h.name not in dead and h.status != DAMAGED
                   and _number(h.name) < number and h.attrs.get(key) == value]
        done = [h.name for h in earlier if h.status == COMPLETE]
        if done or not earlier:
            return done[0] if done else None
        if time.monotonic() > deadline:  # killed writers: their claims never complete
            dead |= {h.name for h in earlier}
        await asyncio.sleep(0.01)


_RECORD_KEY = f'"{COMPLETE_ATTR}": '.encode()
_OPEN, _GROUP = "open", "group"


def _state(path: str) -> tuple[str, Collection[str]]:
    """A group document's state for the sweep: (``complete``, its array names), (``group``,
    ()) for a group holding nodes, or (``open``, ()) for a node not complete, a missing or
    unreadable document. The completion record is the document's last attribute, so it is
    parsed from there on alone (a run's other attributes are most of the document)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
        at = data.rfind(_RECORD_KEY)
        if at >= 0:
            text = data[at + len(_RECORD_KEY):].decode()
            record, end = json.JSONDecoder().raw_decode(text)
            if text[end:].strip() == "}}" and isinstance(record.get("arrays"), dict):
                return COMPLETE, {*record["arrays"], PACK}
        attrs = json.loads(data)["attributes"]
        return (_OPEN if WRITER_ATTR in attrs or COMPLETE_ATTR in attrs else _GROUP), ()
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return _OPEN, ()


def sweep_partials(root: Path, now: float, max_age: float = PARTIAL_MAX_AGE) -> tuple[Path, ...]:
    """Remove the ``*.partial`` files older than ``max_age`` s (by their modification time,
    against ``now``, s since the epoch) under a directory archive at ``root``; the removed.

    Only where a killed writer can have left them is looked at: the groups holding nodes, and
    the whole tree of every node that is not complete. A complete node's arrays were all
    renamed into place before it was completed, so they are not walked.
    """
    removed: list[Path] = []

    def clean(directory: str, names: Iterable[str]) -> None:
        for name in names:
            if name.endswith(PARTIAL):
                path = os.path.join(directory, name)
                try:
                    if now - os.stat(path).st_mtime > max_age:
                        os.unlink(path)
                        removed.append(Path(path))
                except OSError:
                    pass  # gone meanwhile, or not ours to remove: left for the next writer

    def node(d: str) -> None:
        try:
            entries = list(os.scandir(d))
        except OSError:
            return
        state, arrays = _state(os.path.join(d, "zarr.json"))
        if state == _OPEN:
            for directory, _, files in os.walk(d):  # not (or not yet) complete: anything goes
                clean(directory, files)
            return
        clean(d, (e.name for e in entries if not e.is_dir()))
        for e in entries:
            if e.is_dir() and e.name not in arrays:
                node(e.path)

    node(str(root))
    return tuple(removed)
