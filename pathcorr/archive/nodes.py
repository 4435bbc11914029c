"""The vocabulary of the archive's generic layer: nodes, their heads and states, names.

A *node* (:class:`Node`) is one zarr group of named arrays and JSON attributes, written once
(:mod:`pathcorr.archive.store`); a :class:`Head` is what its group document alone says of it.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from zarr.core.buffer import Buffer, default_buffer_prototype

from pathcorr.errors import ArchiveError

PARTIAL = ".partial"
"""Suffix of a directory store's temporary files (left behind by a killed writer)."""
RESERVED_PREFIX = "pathcorr_"
"""Attribute keys with this prefix belong to the store, not to records."""

COMPLETE, INCOMPLETE, DAMAGED = "complete", "incomplete", "damaged"
"""The states of a node."""

NAME_RULE = "1-128 letters, digits, '_', '.' or '-', starting with a letter or digit"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")


@dataclass(frozen=True, eq=False)
class Node:
    """What one archive group holds: named arrays and JSON attributes.

    ``arrays``: numbers or booleans of any shape (strings belong in ``attrs``). ``attrs``:
    plain JSON; they are read back as JSON types (tuples come back as lists). Keys starting
    with :data:`RESERVED_PREFIX` are the store's. ``pruned``, on reading: when arrays of the
    node were dropped by retention (:mod:`pathcorr.archive.retention`), else None.
    """

    arrays: Mapping[str, np.ndarray] = field(default_factory=dict)
    attrs: Mapping[str, Any] = field(default_factory=dict)
    pruned: str | None = None


@dataclass(frozen=True)
class Head:
    """A node as its group metadata alone describes it.

    ``status`` is :data:`COMPLETE`, :data:`INCOMPLETE` (its writer has not finished or was
    killed) or :data:`DAMAGED` (``problem`` says why). ``arrays`` maps each array name of a
    complete node to its completion record ``{"shape", "dtype", "crc32"}``; ``pruned`` is the
    record's note of arrays dropped since (``{"time", "arrays", "bytes"}``), else None;
    ``pack`` the record of the array holding its packed arrays (:mod:`pathcorr.archive.packing`),
    else None.
    """

    path: str
    status: str
    attrs: Mapping[str, Any]
    arrays: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    problem: str = ""
    pruned: Mapping[str, Any] | None = None
    pack: Mapping[str, Any] | None = None

    @property
    def name(self) -> str:
        """The last segment of the node's path."""
        return self.path.rsplit("/", 1)[-1]


class NodeExists(ArchiveError):
    """A node to be written exists already (nothing archived is ever overwritten)."""


def check_name(name: object, what: str) -> str:
    """``name`` if it is a valid node or array name; otherwise :class:`ArchiveError`."""
    if not isinstance(name, str) or not _NAME.fullmatch(name) or name.endswith(PARTIAL):
        raise ArchiveError(f"{what} {name!r} is not a valid archive name: {NAME_RULE}")
    return name


def jsonable(value: Any, what: str) -> Any:
    """``value`` as plain JSON (what reading it back gives); :class:`ArchiveError` if it is not."""
    try:
        return json.loads(json.dumps(value, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise ArchiveError(
            f"{what} is not plain JSON ({exc}); use str, int, finite float, bool, None, lists and "
            "dicts with str keys"
        ) from exc


def doc_key(path: str) -> str:
    return f"{path}/zarr.json" if path else "zarr.json"


def group_doc(attrs: Mapping[str, Any]) -> Buffer:
    doc = {"zarr_format": 3, "node_type": "group", "attributes": dict(attrs)}
    return default_buffer_prototype().buffer.from_bytes(json.dumps(doc, allow_nan=False).encode())
