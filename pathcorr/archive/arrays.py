"""One archive array as zarr (format v3) stores it: one chunk, raw or blosc-compressed.

Every array of a node is a zarr v3 array of one chunk. Those below
:data:`COMPRESS_MIN_BYTES` (all but the profiles) use the ``bytes`` codec alone, so the
array is two documents: its ``zarr.json`` (:func:`metadata_doc`, zarr's own serialisation)
and its chunk at :func:`chunk_key`, the C-ordered little-endian bytes. The store writes
and reads those two directly (:func:`decode_raw`), byte for byte what zarr's array API
writes; compressed arrays go through zarr (:func:`array_metadata`).
"""

from __future__ import annotations

import functools
import json
import zlib
from typing import Any

import numpy as np
from zarr.codecs import BloscCodec
from zarr.core.buffer import Buffer, default_buffer_prototype
from zarr.core.metadata.v3 import ArrayV3Metadata

from pathcorr.errors import ArchiveError

COMPRESS_MIN_BYTES = 64 * 1024
"""Arrays at least this large are compressed (blosc lz4 + byte shuffle); smaller ones raw."""


def crc(a: np.ndarray) -> int:
    """CRC-32 of an array's bytes (the completion record's check)."""
    return zlib.crc32(a.tobytes())


def prepare(path: str, name: str, a: object) -> np.ndarray:
    """A C-ordered little-endian copy-free view of a storable array (numbers or booleans)."""
    a = np.asarray(a)
    if a.dtype.kind not in "biuf":
        raise ArchiveError(
            f"{path}: array {name!r} has dtype {a.dtype}; archive arrays hold numbers or booleans "
            "(strings belong in the attributes)"
        )
    return a.astype(a.dtype.newbyteorder("<"), order="C", copy=False)


def compressed(shape: tuple[int, ...] | list[int], dtype: np.dtype) -> bool:
    """Whether an array of ``shape`` and ``dtype`` is stored blosc-compressed."""
    return int(np.prod(shape)) * dtype.itemsize >= COMPRESS_MIN_BYTES


def array_metadata(a: np.ndarray) -> ArrayV3Metadata:
    """zarr v3 metadata of a one-chunk array; large arrays blosc-compressed."""
    return metadata(a.shape, a.dtype.name)


@functools.lru_cache(maxsize=256)
def metadata(shape: tuple[int, ...], dtype_name: str) -> ArrayV3Metadata:
    """zarr v3 metadata of a one-chunk array of ``shape`` and ``dtype_name`` (cached)."""
    dtype = np.dtype(dtype_name)
    codecs: list[dict[str, Any]] = [{"name": "bytes", "configuration": {"endian": "little"}}]
    if compressed(shape, dtype):
        codecs.append(BloscCodec(cname="lz4", clevel=5, shuffle="shuffle",
                                 typesize=dtype.itemsize).to_dict())
    fill = "NaN" if dtype.kind == "f" else (False if dtype.kind == "b" else 0)
    return ArrayV3Metadata.from_dict({
        "zarr_format": 3,
        "node_type": "array",
        "shape": list(shape),
        "data_type": dtype_name,
        "chunk_grid": {"name": "regular",
                       "configuration": {"chunk_shape": [max(1, s) for s in shape]}},
        "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
        "fill_value": fill,
        "codecs": codecs,
        "attributes": {},
    })


@functools.lru_cache(maxsize=256)
def metadata_doc(shape: tuple[int, ...], dtype_name: str) -> bytes:
    """The ``zarr.json`` bytes zarr writes for :func:`metadata` (zarr's own serialisation)."""
    return metadata(shape, dtype_name).to_buffer_dict(default_buffer_prototype())["zarr.json"].to_bytes()


def chunk_key(path: str, ndim: int) -> str:
    """Key of the one chunk of an ``ndim``-dimensional array at ``path`` (default encoding, '/')."""
    return f"{path}/c" + "/0" * ndim


def decode_raw(meta: Buffer | None, chunk: Buffer | None, shape: tuple[int, ...],
                dtype: np.dtype) -> np.ndarray:
    """An uncompressed one-chunk array from its ``zarr.json`` (checked to be the one this store
    writes for it) and its chunk (the ``bytes`` codec alone: C-ordered little-endian bytes)."""
    if meta is None:
        raise KeyError("its zarr.json is missing")
    expected = metadata_doc(shape, dtype.name)
    if meta.to_bytes() != expected and json.loads(meta.to_bytes()) != json.loads(expected):
        raise ValueError(f"its zarr.json does not describe a one-chunk {dtype.name} array of shape "
                         f"{list(shape)}")
    size = int(np.prod(shape))
    if size == 0:
        return np.zeros(shape, dtype)
    if chunk is None:
        raise KeyError("its chunk is missing")
    data = chunk.to_bytes()
    if len(data) != size * dtype.itemsize:
        raise ValueError(f"its chunk holds {len(data)} bytes, expected {size * dtype.itemsize}")
    return np.frombuffer(data, dtype=dtype).reshape(shape)
