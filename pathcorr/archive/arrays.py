"""One archive array as zarr (format v3) stores it: one chunk, raw or blosc-compressed.

Every array of a node is a zarr v3 array of one chunk: two documents, its ``zarr.json``
(:func:`metadata_doc`, zarr's own serialisation) and its chunk at :func:`chunk_key`. Those
below :data:`COMPRESS_MIN_BYTES` use the ``bytes`` codec alone (the chunk is the C-ordered
little-endian bytes, byte for byte what zarr's array API writes); larger ones add blosc
with byte shuffle (:func:`codec_name`: zstd, lz4 for float arrays of 64 KiB and more as
archives of format 1 wrote them). The store encodes and decodes both documents itself
(:func:`encode_chunk`, :func:`decode_raw`) in one thread hop per node; zarr reads them.
"""

from __future__ import annotations

import functools
import json
import zlib
from collections.abc import Mapping
from typing import Any

import numpy as np
from numcodecs import Blosc
from zarr.codecs import BloscCodec
from zarr.core.buffer import Buffer, default_buffer_prototype
from zarr.core.metadata.v3 import ArrayV3Metadata

from pathcorr.errors import ArchiveError

COMPRESS_MIN_BYTES = 2048
"""Arrays at least this large are blosc-compressed with byte shuffle; smaller ones raw."""
LZ4_MIN_BYTES = 64 * 1024
"""Float arrays at least this large use lz4 (format 1's only codec: fast on large float
profiles), all others zstd (the scaled-integer profiles: 3.3x; covariances ~1.7x)."""
CODECS = (None, "zstd", "lz4")
"""The codecs an array may be stored with (None: raw)."""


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


def codec_name(shape: tuple[int, ...] | list[int], dtype: np.dtype) -> str | None:
    """The blosc compressor an array of ``shape`` and ``dtype`` is written with (None: raw)."""
    size = int(np.prod(shape)) * dtype.itemsize
    if size < COMPRESS_MIN_BYTES:
        return None
    return "lz4" if dtype.kind == "f" and size >= LZ4_MIN_BYTES else "zstd"


@functools.lru_cache(maxsize=16)
def _blosc(cname: str, typesize: int) -> Blosc:
    return Blosc(cname=cname, clevel=5, shuffle=Blosc.SHUFFLE, blocksize=0, typesize=typesize)


def encode_chunk(a: np.ndarray) -> bytes:
    """The chunk of a prepared array: its bytes, blosc-compressed if :func:`codec_name` says."""
    cname = codec_name(a.shape, a.dtype)
    return a.tobytes() if cname is None else bytes(_blosc(cname, a.dtype.itemsize).encode(a.tobytes()))


@functools.lru_cache(maxsize=256)
def metadata(shape: tuple[int, ...], dtype_name: str, cname: str | None | bool = True) -> ArrayV3Metadata:
    """zarr v3 metadata of a one-chunk array of ``shape`` and ``dtype_name`` (cached), stored
    with ``cname`` (True: the codec this code writes it with, :func:`codec_name`)."""
    dtype = np.dtype(dtype_name)
    codecs: list[dict[str, Any]] = [{"name": "bytes", "configuration": {"endian": "little"}}]
    cname = codec_name(shape, dtype) if cname is True else cname
    if cname is not None:
        codecs.append(BloscCodec(cname=cname, clevel=5, shuffle="shuffle", typesize=dtype.itemsize).to_dict())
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
def metadata_doc(shape: tuple[int, ...], dtype_name: str, cname: str | None | bool = True) -> bytes:
    """The ``zarr.json`` bytes zarr writes for :func:`metadata` (zarr's own serialisation)."""
    meta = metadata(shape, dtype_name, cname)
    return meta.to_buffer_dict(default_buffer_prototype())["zarr.json"].to_bytes()


def _stored_codec(meta: bytes, shape: tuple[int, ...], dtype: np.dtype) -> str | None:
    """Which of :data:`CODECS` the array document ``meta`` describes; ValueError if none."""
    if meta == metadata_doc(shape, dtype.name):
        return codec_name(shape, dtype)
    doc = json.loads(meta)
    for cname in CODECS:
        if doc == json.loads(metadata_doc(shape, dtype.name, cname)):
            return cname
    raise ValueError(f"its zarr.json does not describe a one-chunk {dtype.name} array of shape "
                     f"{list(shape)}")


def chunk_key(path: str, ndim: int) -> str:
    """Key of the one chunk of an ``ndim``-dimensional array at ``path`` (default encoding, '/')."""
    return f"{path}/c" + "/0" * ndim


def decode_raw(meta: Buffer | None, chunk: Buffer | None, shape: tuple[int, ...],
                dtype: np.dtype) -> np.ndarray:
    """A one-chunk array from its ``zarr.json`` (checked to be one this store writes: raw or
    one of :data:`CODECS`) and its chunk (C-ordered little-endian bytes, blosc-compressed
    when the document says so)."""
    if meta is None:
        raise KeyError("its zarr.json is missing")
    cname = _stored_codec(meta.to_bytes(), shape, dtype)
    size = int(np.prod(shape))
    if size == 0:
        return np.zeros(shape, dtype)
    if chunk is None:
        raise KeyError("its chunk is missing")
    data = chunk.to_bytes()
    if cname is not None:
        data = bytes(_blosc(cname, dtype.itemsize).decode(data))
    if len(data) != size * dtype.itemsize:
        raise ValueError(f"its chunk holds {len(data)} bytes, expected {size * dtype.itemsize}")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def decode_recorded(meta: Buffer | None, chunk: Buffer | None, spec: Mapping[str, Any]) -> np.ndarray:
    """An array of its own from its metadata document and chunk, as its completion-record
    entry ``spec`` (shape, dtype) says."""
    return decode_raw(meta, chunk, tuple(spec["shape"]), np.dtype(spec["dtype"]).newbyteorder("<"))
