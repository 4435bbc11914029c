"""The generic zarr (format v3) layer of the archive: write-once nodes with a completion record.

A *node* is one zarr group: named arrays (one chunk each) and JSON attributes. A node is
written once and never changed afterwards (docs/archive.md):

1. *claim*: the group's ``zarr.json`` is created exclusively, carrying a random writer token
   that is read back, so two writers can never both own one node;
2. the arrays' metadata, then their chunks, are written (an array's ``zarr.json`` and its
   one chunk, raw or blosc-compressed, go straight to the store, byte for byte what zarr
   writes for an uncompressed one); the small arrays are packed into one array first
   (:mod:`pathcorr.archive.packing`);
3. child nodes, each complete on its own, are written;
4. *complete*: the group's ``zarr.json`` is replaced in one write by one that also holds the
   completion record ``pathcorr_complete``: per array its shape, dtype and CRC-32, the CRC-32
   of the attributes and the children written with it (:mod:`pathcorr.archive.integrity`).

Until step 4 the node is *incomplete*: listed as such, never read as data. Reading checks
every array against the completion record, so a missing or corrupt chunk is found; an
edited attribute or a missing listed child makes the node *damaged*. Every
failure of zarr, JSON or the storage surfaces as :class:`ArchiveError` naming the archive,
the node and the array.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import os
import time
import uuid
from collections.abc import Awaitable, Callable, Collection, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from zarr.abc.store import Store
from zarr.core.buffer import Buffer, default_buffer_prototype
from zarr.core.sync import sync
from zarr.storage import LocalStore

from pathcorr.errors import ArchiveError, unknown_choice

from .arrays import chunk_key, crc, decode_recorded, encode_chunk, metadata_doc, prepare
from .integrity import (
    COMPLETE_ATTR,
    FORMAT_ATTR,
    FORMAT_VERSION,
    WRITER_ATTR,
    completion_record,
    earlier_claim,
    record_problem,
    sweep_partials,
    upgrade_root,
    version_problem,
)
from .locations import make_store
from .nodes import (
    COMPLETE,
    DAMAGED,
    INCOMPLETE,
    PARTIAL,
    RESERVED_PREFIX,
    Head,
    Node,
    check_name,
    jsonable,
)
from .nodes import NodeExists as _NodeExists
from .nodes import doc_key as _key
from .nodes import group_doc as _group_doc
from .packing import PACK, PACK_ATTR, is_packed, pack, packed_names, unpack

_ERRORS = (OSError, ValueError, KeyError, TypeError, IndexError, RuntimeError)
"""What zarr, numcodecs, json and the stores raise on bad data (wrapped into ArchiveError)."""
_CONCURRENCY = 64


class ArchiveStore:
    """An open archive: a zarr v3 store whose root group carries :data:`FORMAT_ATTR`.

    Made by :func:`open_archive`. Paths are ``/``-separated node paths from the root, e.g.
    ``runs/r0001``; ``url`` is the archive's path or URL, ``label`` (``"archive <url>"``)
    starts every error message.
    """

    def __init__(self, store: Store, url: str, writable: bool) -> None:
        self._store = store
        self.url = url
        self.label = f"archive {url}"
        self.writable = writable

    # ------------------------------------------------------------------ reading
    def head(self, path: str) -> Head | None:
        """The node at ``path`` from its metadata alone; ``None`` if there is nothing there."""
        return sync(self._head(path))

    def heads(self, parent: str) -> tuple[Head, ...]:
        """Every child node of ``parent`` (sorted by name), each with its status."""
        return sync(self._heads(parent))

    def entries(self, path: str) -> list[str]:
        """Names directly under ``path`` (none if it does not exist), unsorted."""
        return sync(self._entries(path))

    def heads_of(self, parent: str, names: Iterable[str]) -> tuple[Head | None, ...]:
        """:meth:`head` of each ``parent/name`` of ``names``, read concurrently (in that order)."""
        async def gather() -> tuple[Head | None, ...]:
            return tuple(await asyncio.gather(*(self._head(f"{parent}/{n}") for n in names)))
        return sync(gather())

    def read_node(self, path: str, names: Iterable[str] | None = None,
                  skip: Collection[str] = ()) -> Node:
        """The complete node at ``path``: its arrays (all, or ``names``; minus ``skip``), attrs."""
        return sync(self._read(path, names, skip))

    def read_nodes(self, paths: Iterable[str], names: Iterable[str] | None = None,
                   skip: Collection[str] = ()) -> list[Node]:
        """:meth:`read_node` of many nodes, read concurrently; in the order of ``paths``."""
        names = None if names is None else tuple(names)

        async def gather() -> list[Node]:
            limit = asyncio.Semaphore(_CONCURRENCY)

            async def one(path: str) -> Node:
                async with limit:
                    return await self._read(path, names, skip)

            return list(await asyncio.gather(*(one(p) for p in paths)))

        return sync(gather())

    async def _read_doc(self, path: str) -> dict[str, Any] | None:
        buf = await self._store.get(_key(path), prototype=default_buffer_prototype())
        if buf is None:
            return None
        doc = json.loads(buf.to_bytes())
        if not (isinstance(doc, dict) and doc.get("zarr_format") == 3
                and doc.get("node_type") == "group" and isinstance(doc.get("attributes", {}), dict)):
            raise ValueError("not a zarr v3 group document")
        return doc

    async def _entries(self, path: str) -> list[str]:
        """Names directly under ``path`` (no metadata documents, no temporary files)."""
        try:
            return [n async for n in self._store.list_dir(path)
                    if n != "zarr.json" and not n.endswith(PARTIAL)]
        except FileNotFoundError:
            return []
        except _ERRORS as exc:
            raise ArchiveError(f"{self.label}: cannot list {path or 'the root'} ({exc})") from exc

    async def _head(self, path: str) -> Head | None:
        try:
            doc = await self._read_doc(path)
        except _ERRORS as exc:
            return Head(path, DAMAGED, {}, problem=f"its metadata zarr.json is unreadable ({exc})")
        if doc is None:
            if await self._entries(path):
                return Head(path, DAMAGED, {}, problem="its metadata zarr.json is missing")
            return None  # nothing there, or only a killed writer's temporary file
        attrs = doc.get("attributes", {})
        user = {k: v for k, v in attrs.items() if not k.startswith(RESERVED_PREFIX)}
        if COMPLETE_ATTR not in attrs:
            return Head(path, INCOMPLETE, user, problem="its writer did not finish")
        record = attrs[COMPLETE_ATTR]
        problem = record_problem(record, attrs)
        if problem is None:  # every child written with the node must still be there, complete
            children = record.get("children", [])
            for child, head in zip(children, await asyncio.gather(
                    *(self._head(f"{path}/{c}") for c in children)), strict=True):
                if head is None or head.status != COMPLETE:
                    problem = (f"its child node {child} (listed in its completion record) is "
                               + ("missing" if head is None else f"{head.status}: {head.problem}"))
                    break
        if problem is not None:
            return Head(path, DAMAGED, user, problem=problem)
        return Head(path, COMPLETE, user, record["arrays"], pruned=record.get("pruned"),
                    pack=record.get(PACK_ATTR))

    async def _heads(self, parent: str) -> tuple[Head, ...]:
        names = sorted(set(await self._entries(parent)))
        heads = await asyncio.gather(*(self._head(f"{parent}/{n}") for n in names))
        return tuple(h or Head(f"{parent}/{n}", INCOMPLETE, {}, problem="its writer did not finish")
                     for n, h in zip(names, heads, strict=True))

    def complete_head(self, head: Head | None, path: str) -> Head:
        """``head`` if it is complete; otherwise the :class:`ArchiveError` that says why not."""
        if head is None:
            raise ArchiveError(f"{self.label}: {path} does not exist")
        if head.status == INCOMPLETE:
            raise ArchiveError(f"{self.label}: {path} is incomplete ({head.problem}); it is not part "
                               "of the archive")
        if head.status == DAMAGED:
            raise ArchiveError(f"{self.label}: {path} is damaged: {head.problem}")
        return head

    async def _read(self, path: str, names: Iterable[str] | None, skip: Collection[str]) -> Node:
        head = self.complete_head(await self._head(path), path)
        selected = tuple(head.arrays) if names is None else tuple(names)
        for name in selected:
            if name not in head.arrays:
                raise ArchiveError(f"{self.label}: {path}: "
                                   + unknown_choice("array", name, tuple(head.arrays)))
        selected = tuple(n for n in selected if n not in skip)
        specs = head.arrays
        packed = [n for n in selected if is_packed(specs[n])]
        stored = [n for n in selected if n not in packed] + ([PACK] if packed else [])
        specs = {**specs, PACK: head.pack} if packed else specs  # a record with packed arrays has one
        keys = [k for n in stored
                for k in (_key(f"{path}/{n}"), chunk_key(f"{path}/{n}", len(specs[n]["shape"])))]
        got = iter(await self._get_many(keys))
        arrays = {}
        for n in stored:
            what = (f"array {n!r}" if n != PACK else f"the pack {PACK!r} holding array"
                    + ("s " if len(packed) > 1 else " ") + ", ".join(map(repr, packed)))
            arrays[n] = self._read_array(path, specs[n], functools.partial(
                decode_recorded, next(got), next(got), specs[n]), what)
        for n in packed:
            arrays[n] = self._read_array(path, specs[n], functools.partial(unpack, arrays[PACK], specs[n]),
                                         f"array {n!r} (packed in {PACK!r})")
        return Node({n: arrays[n] for n in selected}, head.attrs, (head.pruned or {}).get("time"))

    def _read_array(self, path: str, spec: Mapping[str, Any], decode: Callable[[], np.ndarray],
                    what: str) -> np.ndarray:
        """One array (``what``, for messages), by ``decode`` (from its metadata and chunk, or
        from the node's pack), checked against its completion-record ``spec``."""
        try:
            a = decode()
            good = (list(a.shape) == spec["shape"] and a.dtype.name == spec["dtype"]
                    and crc(a) == spec["crc32"])
        except _ERRORS as exc:
            raise ArchiveError(f"{self.label}: {path}: {what} is unreadable "
                               f"({type(exc).__name__}: {exc})") from exc
        if not good:
            raise ArchiveError(f"{self.label}: {path}: {what} is corrupt (its data do not "
                               "match the completion record)")
        return a

    async def _get_many(self, keys: list[str]) -> list[Buffer | None]:
        """The values of ``keys`` (None where absent): in one worker thread when the store has
        synchronous access (local and memory stores: one thread hop, not one per key)."""
        prototype = default_buffer_prototype()
        get_sync = getattr(self._store, "get_sync", None)
        if get_sync is None:
            return list(await asyncio.gather(*(self._store.get(k, prototype=prototype) for k in keys)))

        def read() -> list[Buffer | None]:
            out = []
            for k in keys:
                try:
                    out.append(get_sync(k, prototype=prototype))
                except FileNotFoundError:
                    out.append(None)
            return out
        return await asyncio.to_thread(read) if keys else []

    async def _set_many(self, items: list[tuple[str, bytes]]) -> None:
        """Write ``(key, bytes)`` pairs: in one worker thread when the store has synchronous access."""
        prototype = default_buffer_prototype()
        set_sync = getattr(self._store, "set_sync", None)
        if set_sync is None:
            await asyncio.gather(*(self._store.set(k, prototype.buffer.from_bytes(v)) for k, v in items))
        elif items:
            await asyncio.to_thread(lambda: [set_sync(k, prototype.buffer.from_bytes(v)) for k, v in items])

    # ------------------------------------------------------------------ writing
    def sweep(self) -> tuple[Path, ...]:
        """Remove the old temporary files killed writers left (directory archives only: other
        stores write whole objects); the files removed. Done by :func:`open_archive` for writing."""
        store = self._store
        while not isinstance(store, LocalStore) and isinstance(getattr(store, "_store", None), Store):
            store = store._store  # a WrapperStore
        if not isinstance(store, LocalStore) or not self.writable:
            return ()
        return sweep_partials(Path(store.root), time.time())

    def write_node(self, path: str, node: Node, children: Mapping[str, Node] | None = None,
                   vet: Callable[[], Awaitable[str | None]] | None = None,
                   loose: Collection[str] = ()) -> str | None:
        """Write a new node at ``path`` and its ``children`` (paths relative to it), then complete it.

        Its small arrays are packed into one (:mod:`pathcorr.archive.packing`), except those
        named in ``loose`` (kept as arrays of their own, e.g. what retention may delete).

        Raises :class:`ArchiveError` if anything exists at ``path`` already: archived data is
        never overwritten. A failure midway leaves the node incomplete, never half-visible.
        ``vet``, awaited right after the claim, may name an equal node written by another
        writer instead: then this writer withdraws its claim and returns that name (else None).
        """
        if not self.writable:
            raise ArchiveError(f"{self.label}: the archive is open read-only; cannot write {path}")
        for part in path.split("/"):
            check_name(part, "node name")
        parts = {"": self._validated(path, node)}
        for rel, child in (children or {}).items():
            for part in rel.split("/"):
                check_name(part, f"{path}: child node name")
            parts[rel] = self._validated(f"{path}/{rel}", child)
        try:
            return sync(self._write(path, parts, vet, frozenset(loose)))
        except _ERRORS as exc:
            raise ArchiveError(f"{self.label}: {path}: writing failed, the node stays incomplete "
                               f"({type(exc).__name__}: {exc})") from exc

    def write_new_node(self, parent: str, prefix: str, node: Node, width: int = 4,
                       unique: str | None = None) -> str:
        """Write ``node`` under ``parent`` with the next free name ``<prefix><n>``; return it.

        ``unique``: an attribute of the node (e.g. ``"sha256"``); if a complete node under
        ``parent`` has the same value, its name is returned and nothing is written. Concurrent
        writers of the same value store it once: each claims a name, then the lowest claim of
        that value wins and the others withdraw theirs (:func:`integrity.earlier_claim`).
        """
        if unique is not None:
            value = node.attrs[unique]
            for head in self.heads(parent):
                if head.status == COMPLETE and head.attrs.get(unique) == value:
                    return head.name
        for _ in range(100):
            taken = sync(self._entries(parent))
            numbers = [int(n[len(prefix):]) for n in taken
                       if n.startswith(prefix) and n[len(prefix):].isdigit()]
            name = f"{prefix}{max(numbers, default=0) + 1:0{width}d}"
            vet = None if unique is None else (
                lambda name=name: earlier_claim(lambda: self._heads(parent), name, unique, value))
            try:
                return self.write_node(f"{parent}/{name}", node, vet=vet) or name
            except _NodeExists:
                continue  # another writer took this name meanwhile
        raise ArchiveError(f"{self.label}: no free name {prefix}<n> under {parent} after 100 tries")

    def _validated(self, path: str, node: Node) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        arrays = {check_name(n, f"{path}: array name"): prepare(path, n, a) for n, a in node.arrays.items()}
        reserved = [f"attribute {k!r}" for k in node.attrs if str(k).startswith(RESERVED_PREFIX)]
        reserved += [f"array {n!r}" for n in arrays if n.startswith(RESERVED_PREFIX)]
        if reserved:
            raise ArchiveError(f"{path}: {reserved[0]} uses the reserved prefix {RESERVED_PREFIX!r}")
        return arrays, jsonable(dict(node.attrs), f"{path}: attributes")

    async def _write(self, path: str, parts: dict[str, tuple[dict[str, np.ndarray], dict]],
                     vet: Callable[[], Awaitable[str | None]] | None = None,
                     loose: frozenset[str] = frozenset()) -> str | None:
        arrays, attrs = parts[""]
        packed = packed_names(arrays, loose)
        data, offsets = pack(arrays, packed) if packed else (None, {})
        stored = {**{n: a for n, a in arrays.items() if n not in offsets},
                  **({PACK: data} if packed else {})}
        attrs = {**attrs, WRITER_ATTR: uuid.uuid4().hex}
        await self._ensure_parents(path)
        await self._claim(path, attrs)
        other = None if vet is None else await vet()
        if other is not None:  # withdraw our claim (only its document exists): the other is the node
            await self._store.delete(_key(path))
            if isinstance(self._store, LocalStore):
                with contextlib.suppress(OSError):
                    os.rmdir(self._store.root / path)
            return other
        # zarr's metadata documents, then the chunks as the codecs make them (the C-ordered
        # little-endian bytes, blosc-compressed if large), written directly.
        await self._set_many([(_key(f"{path}/{n}"), metadata_doc(a.shape, a.dtype.name))
                              for n, a in stored.items()]
                             + [(chunk_key(f"{path}/{n}", a.ndim), encode_chunk(a))
                                for n, a in stored.items() if a.size])
        await asyncio.gather(*(self._write(f"{path}/{rel}", {"": part}, loose=loose)
                               for rel, part in parts.items() if rel))
        specs = {n: {"shape": list(a.shape), "dtype": a.dtype.name, "crc32": crc(a),
                     **({"at": offsets[n]} if n in offsets else {})} for n, a in {**arrays, **stored}.items()}
        record = completion_record({n: specs[n] for n in arrays}, attrs, [rel for rel in parts if rel],
                                   specs.get(PACK))
        await self._store.set(_key(path), _group_doc({**attrs, COMPLETE_ATTR: record}))
        return None

    async def _ensure_parents(self, path: str) -> None:
        segments = path.split("/")[:-1]
        parents = ["/".join(segments[: i + 1]) for i in range(len(segments))]
        missing = [p for p, doc in zip(parents, await asyncio.gather(*(
            self._store.get(_key(p), prototype=default_buffer_prototype()) for p in parents)),
            strict=True) if doc is None]
        for p in missing:
            try:
                await self._store.set_if_not_exists(_key(p), _group_doc({}))
            except FileExistsError:
                pass  # another writer created it meanwhile: the same empty group

    async def _claim(self, path: str, attrs: Mapping[str, Any]) -> None:
        doc = _group_doc(attrs)
        try:
            await self._store.set_if_not_exists(_key(path), doc)
        except FileExistsError:
            pass  # checked below
        got = await self._store.get(_key(path), prototype=default_buffer_prototype())
        if got is None or got.to_bytes() != doc.to_bytes():
            raise _NodeExists(f"{self.label}: {path} exists already; archived data is never "
                              "overwritten")

    async def _check_root(self, create: bool) -> None:
        try:
            doc = await self._read_doc("")
        except FileNotFoundError as exc:  # a read-only LocalStore whose directory is missing
            raise ArchiveError(f"{self.label}: no archive there ({exc})") from exc
        except _ERRORS as exc:
            raise ArchiveError(f"{self.label}: its root metadata zarr.json is unreadable "
                               f"({exc})") from exc
        if doc is None:
            if await self._entries(""):
                raise ArchiveError(f"{self.label}: no zarr.json at its root but not empty: damaged, or "
                                   "not an archive" + ("; refusing to create one there" if create else ""))
            if not create:
                raise ArchiveError(f"{self.label}: no archive there (no zarr.json at its root)")
            try:
                await self._store.set_if_not_exists(_key(""), _group_doc({FORMAT_ATTR: FORMAT_VERSION}))
            except FileExistsError:
                pass  # created meanwhile by another writer: checked like any archive below
            return await self._check_root(create=False)
        version = doc.get("attributes", {}).get(FORMAT_ATTR)
        if version is None:
            raise ArchiveError(f"{self.label}: a zarr group but not a pathcorr archive (no "
                               f"attribute {FORMAT_ATTR})")
        problem = version_problem(version)
        if problem is not None:
            raise ArchiveError(f"{self.label}: {problem}")


ARCHIVE_MODES = ("r", "a")


def open_archive(url: str | Path | Store, mode: str = "r") -> ArchiveStore:
    """Open the archive at ``url``: a directory, a zarr store URL, or a zarr ``Store``.

    ``mode`` ``"r"`` reads only; ``"a"`` also writes, creating the archive if there is none
    (in a missing or empty location). The format version is checked either way.
    """
    if mode not in ARCHIVE_MODES:
        raise ArchiveError(unknown_choice("archive mode", mode, ARCHIVE_MODES))
    store, label = make_store(url, read_only=mode == "r")
    archive = ArchiveStore(store, label, writable=mode == "a")
    try:
        sync(archive._check_root(create=mode == "a"))
    except _ERRORS as exc:
        raise ArchiveError(f"{archive.label}: cannot open ({type(exc).__name__}: {exc})") from exc
    if mode == "a":
        sync(upgrade_root(store))
        archive.sweep()
    return archive
