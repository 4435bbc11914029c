"""Retention: dropping old runs' profiles, crash-safe, and the archive's size by kind.

A run keeps its features, poses, corrections and results for ever (recomputation needs no
profiles, docs/recompute.md); its profiles, nearly all of its bytes, may go after some days.
Pruning a run (:func:`prune_run`) is two steps, each safe to be killed in:

1. its group document is replaced, in one atomic write, by one whose completion record no
   longer lists the profile arrays and notes the pruning (``"pruned": {"time", "arrays",
   "bytes"}``); the attributes, and so their CRC, are unchanged;
2. the arrays' files, now listed nowhere (never read), are deleted.

Killed before 1, nothing changed; killed after 1, the run reads without profiles and the
next prune deletes the leftover files. Nothing outside the run's profile arrays is touched.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

from zarr.core.sync import sync
from zarr.storage import LocalStore

from pathcorr.archive.listing import list_runs
from pathcorr.archive.profiles import PROFILE_ARRAYS
from pathcorr.archive.records import utc_time
from pathcorr.archive.store import COMPLETE, ArchiveStore
from pathcorr.errors import ArchiveError

from .integrity import COMPLETE_ATTR
from .nodes import doc_key, group_doc
from .packing import is_packed


@dataclass(frozen=True)
class PruneReport:
    """What one prune did: run ids pruned now, runs already without profiles, runs kept (newer
    than the cut), runs passed over (not complete: id, reason), bytes deleted."""

    pruned: tuple[str, ...]
    without: int
    kept: int
    passed_over: tuple[tuple[str, str], ...]
    bytes_freed: int


async def _size(archive: ArchiveStore, prefix: str) -> int:
    store = archive._store
    total = 0
    async for key in store.list_prefix(prefix + "/"):
        size = await store.getsize(key)
        total += int(size)
    return total


async def _prune(archive: ArchiveStore, path: str, names: tuple[str, ...], now: str) -> tuple[bool, int]:
    store = archive._store
    doc = await archive._read_doc(path)
    if doc is None:
        raise ArchiveError(f"{archive.label}: {path} does not exist")
    attrs: dict[str, Any] = dict(doc["attributes"])
    record = dict(attrs.pop(COMPLETE_ATTR))
    drop = sorted(n for n in names if n in record["arrays"] and not is_packed(record["arrays"][n]))
    freed = 0
    if drop:
        freed = sum([await _size(archive, f"{path}/{n}") for n in drop])
        before = record.get("pruned") or {}
        record["arrays"] = {k: v for k, v in record["arrays"].items() if k not in drop}
        record["pruned"] = {"time": now, "arrays": sorted({*before.get("arrays", []), *drop}),
                            "bytes": int(before.get("bytes", 0)) + freed}
        await store.set(doc_key(path), group_doc({**attrs, COMPLETE_ATTR: record}))  # step 1
    for n in names:  # step 2 (also what a killed prune left behind)
        if n not in record["arrays"]:
            await store.delete_dir(f"{path}/{n}")
    return bool(drop), freed


def prune_run(archive: ArchiveStore, run_id: str, now: str | datetime) -> tuple[bool, int]:
    """Drop the profiles of the complete run ``run_id``; (whether any were dropped now, bytes
    deleted). Features, poses, corrections and results stay; the run records the pruning."""
    if not archive.writable:
        raise ArchiveError(f"{archive.label}: the archive is open read-only; cannot prune")
    path = f"runs/{run_id}"
    archive.complete_head(archive.head(path), path)
    return sync(_prune(archive, path, PROFILE_ARRAYS, utc_time(now)))


def prune_profiles(archive: ArchiveStore, older_than: timedelta, now: str | datetime) -> PruneReport:
    """Prune the profiles of every complete run older than ``older_than`` at ``now``.

    Incomplete and damaged runs are passed over (named); runs pruned before but with files
    left by a killed prune are finished.
    """
    cut = datetime.fromisoformat(utc_time(now)) - older_than
    pruned, passed, without, kept, freed = [], [], 0, 0, 0
    for info in list_runs(archive):
        if info.status != COMPLETE:
            passed.append((info.run_id, f"{info.status}: {info.problem}"))
            continue
        if datetime.fromisoformat(utc_time(info.time)) >= cut:
            kept += 1
            continue
        if not info.profiles and info.pruned is None:
            without += 1
            continue
        done, n = prune_run(archive, info.run_id, now)
        freed += n
        if done:
            pruned.append(info.run_id)
        else:
            without += 1
    return PruneReport(tuple(pruned), without, kept, tuple(passed), freed)


KINDS = ("run profiles", "run data", "run results", "trainings", "cells", "other")
"""What :func:`disk_usage` sorts the archive's bytes into."""


def kind_of(key: str) -> str:
    """The kind (:data:`KINDS`) of a store key."""
    parts = key.split("/")
    if parts[0] == "runs" and len(parts) > 2:
        if parts[2] == "results":
            return "run results"
        return "run profiles" if parts[2] in PROFILE_ARRAYS else "run data"
    if parts[0] == "recomputations" and len(parts) > 2:  # batch results (pathcorr.archive.batch_results)
        return "run results"
    if parts[0] in ("trainings", "cells") and len(parts) > 2:
        return parts[0]
    return "other"


@dataclass(frozen=True)
class DiskUsage:
    """Bytes of an archive per kind (:data:`KINDS`): ``bytes`` as stored (file sizes),
    ``disk`` as allocated by the file system (None for stores other than a directory);
    ``runs`` the number of run nodes."""

    bytes: dict[str, int]
    disk: dict[str, int] | None
    files: dict[str, int]
    runs: int


def disk_usage(archive: ArchiveStore) -> DiskUsage:
    """The archive's size by kind; a directory is walked, other stores listed key by key."""
    size = dict.fromkeys(KINDS, 0)
    files = dict.fromkeys(KINDS, 0)
    store = archive._store
    if isinstance(store, LocalStore):
        disk = dict.fromkeys(KINDS, 0)
        root = Path(store.root)
        for directory, _, names in os.walk(root):
            rel = Path(directory).relative_to(root).as_posix()
            for name in names:
                kind = kind_of(name if rel == "." else f"{rel}/{name}")
                st = os.stat(os.path.join(directory, name))
                size[kind] += st.st_size
                disk[kind] += st.st_blocks * 512
                files[kind] += 1
    else:
        disk = None

        async def walk() -> None:
            async for key in store.list():
                kind = kind_of(key)
                size[kind] += int(await store.getsize(key))
                files[kind] += 1
        sync(walk())
    runs = len(archive.heads("runs"))
    return DiskUsage(size, disk, files, runs)
