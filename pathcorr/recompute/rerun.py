"""A recomputation's result that exists already: the same one (a retried task, a rerun) or not.

Results are write-once (docs/archive.md). When a run's recomputation finds its result name
(or, with ``--out``, its run id) taken, :func:`archived_difference` reads what is there and
compares it with what would have been written. Identical arrays (bit for bit, NaN payloads
included) and identical attributes, but for the wall-clock solve times, the writer's software
versions and the archive path the recomputation was given (``recompute.archive``), mean the run
was recomputed already -- by a task dask retried after losing its worker, or by an earlier
run of the same recomputation -- and it counts as done. Anything else is a different result
under the same name: an error naming the node and what differs.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pathcorr.archive.arrays import prepare
from pathcorr.archive.store import COMPLETE, ArchiveStore, Node, jsonable
from pathcorr.errors import ArchiveError

IGNORED_KEYS = ("solve_time", "software")
"""Attribute keys (at any depth) that may differ between two writes of the same result."""


def comparable(value: Any, parent: str = "") -> Any:
    """``value`` (plain JSON) without :data:`IGNORED_KEYS` and ``recompute.archive``."""
    if isinstance(value, dict):
        return {k: comparable(v, k) for k, v in value.items()
                if k not in IGNORED_KEYS and not (parent == "recompute" and k == "archive")}
    if isinstance(value, list):
        return [comparable(v) for v in value]
    return value


def node_difference(path: str, old: Node, new: Node) -> str | None:
    """What differs between the archived node ``old`` and ``new`` at ``path``; None: nothing."""
    if set(old.arrays) != set(new.arrays):
        only_old, only_new = sorted(old.arrays.keys() - new.arrays), sorted(new.arrays.keys() - old.arrays)
        return f"{path}: other arrays (only archived: {only_old}, only new: {only_new})"
    for name in sorted(new.arrays):
        a, b = old.arrays[name], prepare(path, name, new.arrays[name])
        if a.dtype != b.dtype or a.shape != b.shape or a.tobytes() != b.tobytes():
            return f"{path}: array {name!r} differs"
    was, now = comparable(dict(old.attrs)), comparable(jsonable(dict(new.attrs), f"{path}: attributes"))
    keys = sorted(k for k in set(was) | set(now) if was.get(k, ...) != now.get(k, ...))
    return f"{path}: attribute {keys[0]!r} differs" if keys else None


def find_same(archive: ArchiveStore, parent: str, node: Node) -> str | None:
    """The name of a complete node under ``parent`` holding the same as ``node`` (attributes
    first, from the group documents alone; then the arrays), or None."""
    attrs = comparable(jsonable(dict(node.attrs), f"{parent}: attributes"))
    for head in archive.heads(parent):
        if head.status == COMPLETE and comparable(dict(head.attrs)) == attrs and node_difference(
                head.path, archive.read_node(head.path), node) is None:
            return head.name
    return None


def archived_difference(archive: ArchiveStore, path: str, node: Node,
                        children: Mapping[str, Node] | None = None) -> str | None:
    """What differs between the node (and children) archived at ``path`` and the ones given;
    None if they are the same result. Raises :class:`ArchiveError` if what is archived
    cannot be read (incomplete: its writer was killed; damaged)."""
    try:
        for rel, new in {"": node, **(children or {})}.items():
            full = f"{path}/{rel}" if rel else path
            diff = node_difference(full, archive.read_node(full), new)
            if diff is not None:
                return diff
    except ArchiveError as exc:
        raise ArchiveError(f"{path} exists already but cannot be compared with the new result: "
                           f"{exc}") from exc
    return None
