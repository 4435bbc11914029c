"""A node's small arrays packed into one zarr array (archive format 3, docs/archive.md).

Each array of its own costs two files, its ``zarr.json`` (~500 bytes) and its one chunk,
compressed alone (or not at all below 2 KiB). A 42-point run with its pipeline result has
~32 such arrays of 40 bytes to 13 kB: their metadata documents alone were ~18 kB of a run's
~165 kB, and compressing them one by one gained little. Packed, a node's small arrays are
the C-ordered little-endian bytes of each, one after the other, in **one** uint8 array
:data:`PACK` (one chunk, blosc zstd, compressed as one stream): two files per node.

The completion record keeps every packed array's ``shape``, ``dtype`` and ``crc32`` as for
any array, plus ``at``, its byte offset in the pack; the pack itself has its own record
entry ``pack`` (``shape``, ``dtype``, ``crc32``), checked before its arrays are cut out.

Which arrays are packed (:func:`packed_names`): all below :data:`PACK_MAX_BYTES`, except
those the writer keeps *loose* (a run's profiles, which retention deletes on their own),
and only when at least two are left (one array alone stays a plain zarr array).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

import numpy as np

PACK = "pathcorr_pack"
"""Name of the array holding a node's packed arrays (the reserved prefix: no record's array)."""
PACK_ATTR = "pack"
"""Key of the pack's own entry in the completion record."""
PACK_MAX_BYTES = 64 * 1024
"""Arrays below this many bytes are packed; larger ones are stored as arrays of their own."""


def packed_names(arrays: Mapping[str, np.ndarray], loose: Collection[str] = ()) -> tuple[str, ...]:
    """The names of ``arrays`` that go into the pack (in their order), () if fewer than two."""
    names = tuple(n for n, a in arrays.items() if n not in loose and a.nbytes < PACK_MAX_BYTES)
    return names if len(names) >= 2 else ()


def pack(arrays: Mapping[str, np.ndarray], names: tuple[str, ...]) -> tuple[np.ndarray, dict[str, int]]:
    """The pack (uint8, the arrays' bytes one after the other) and each array's byte offset."""
    offsets, at = {}, 0
    for n in names:
        offsets[n] = at
        at += arrays[n].nbytes
    data = b"".join(arrays[n].tobytes() for n in names)
    return np.frombuffer(data, dtype=np.uint8), offsets


def unpack(data: np.ndarray, spec: Mapping[str, Any]) -> np.ndarray:
    """One packed array (a copy of its bytes) cut from the pack ``data`` by its record ``spec``."""
    dtype = np.dtype(spec["dtype"]).newbyteorder("<")
    shape = tuple(spec["shape"])
    size = int(np.prod(shape)) * dtype.itemsize
    at = int(spec["at"])
    if not 0 <= at <= at + size <= data.size:
        raise ValueError(f"its bytes {at}..{at + size} lie outside the pack of {data.size} bytes")
    return np.frombuffer(data[at:at + size].tobytes(), dtype=dtype).reshape(shape)


def is_packed(spec: Mapping[str, Any]) -> bool:
    """Whether a completion-record array ``spec`` describes a packed array."""
    return "at" in spec
