"""Wire field types and the one generic payload encoder/decoder.

A message is a frozen dataclass whose fields each carry a wire type in their metadata
(:func:`wire`); :func:`pack` and :func:`unpack` walk those fields in declaration order. All
multi-byte values are big-endian. Types (see ``docs/protocol.md``, "Field types"):

* :data:`U8`, :data:`U16`, :data:`U32`: unsigned integers; :class:`UInt` with a smaller
  maximum for bit masks; :class:`Enum` a u8 holding an ``IntEnum``.
* :data:`F32`: IEEE 754 binary32, finite only; :data:`VEC6`: six of them (a pose or a
  correction in mm and deg).
* :data:`NAME` (<= 32 chars), :data:`TEXT` (<= 80 chars): u8 length + printable ASCII.
* :class:`Rows`: u16 count + that many records of a row dataclass, packed the same way.

Every failure raises :class:`~pathcorr.errors.ProtocolError` with ``BAD_LENGTH`` (payload
too short or too long) or ``BAD_FIELD`` (value invalid), naming the message and field;
``struct`` errors never escape.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import struct
from enum import IntEnum
from typing import Any

from pathcorr.errors import ProtocolError
from pathcorr.interface.errors import ErrorCode


def _field_error(where: str, what: str) -> ProtocolError:
    return ProtocolError(f"{where}: {what}", ErrorCode.BAD_FIELD)


def _need(buf: bytes, pos: int, n: int, where: str) -> None:
    if pos + n > len(buf):
        raise ProtocolError(
            f"{where}: needs {n} byte(s) at offset {pos}; the payload has {len(buf)}",
            ErrorCode.BAD_LENGTH,
        )


class UInt:
    """Unsigned big-endian integer of ``size`` 1, 2 or 4 bytes, at most ``maximum``."""

    def __init__(self, size: int, maximum: int | None = None) -> None:
        self.size = size
        self.fmt = {1: ">B", 2: ">H", 4: ">I"}[size]
        self.maximum = (1 << (8 * size)) - 1 if maximum is None else maximum

    def pack(self, value: Any, out: bytearray, where: str) -> None:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _field_error(where, f"expected an integer, got {value!r}")
        if not 0 <= value <= self.maximum:
            raise _field_error(where, f"{value} outside 0..{self.maximum}")
        out += struct.pack(self.fmt, value)

    def unpack(self, buf: bytes, pos: int, where: str) -> tuple[Any, int]:
        _need(buf, pos, self.size, where)
        (value,) = struct.unpack_from(self.fmt, buf, pos)
        if value > self.maximum:
            raise _field_error(where, f"{value} outside 0..{self.maximum}")
        return value, pos + self.size


class Enum:
    """A u8 holding a member of an ``IntEnum``; other values are ``BAD_FIELD``."""

    size = 1

    def __init__(self, cls: type[IntEnum]) -> None:
        self.cls = cls

    def _valid(self) -> str:
        return ", ".join(f"{m.value}={m.name}" for m in self.cls)

    def pack(self, value: Any, out: bytearray, where: str) -> None:
        if value not in set(self.cls) or isinstance(value, bool):
            raise _field_error(where, f"{value!r} is not a {self.cls.__name__}: {self._valid()}")
        out.append(int(value))

    def unpack(self, buf: bytes, pos: int, where: str) -> tuple[Any, int]:
        _need(buf, pos, 1, where)
        try:
            return self.cls(buf[pos]), pos + 1
        except ValueError:
            raise _field_error(
                where, f"{buf[pos]} is not a {self.cls.__name__}: {self._valid()}") from None


class Floats:
    """``count`` IEEE 754 binary32 values, big-endian, finite; one float or a tuple of them."""

    def __init__(self, count: int) -> None:
        self.count = count
        self.size = 4 * count
        self.fmt = f">{count}f"

    def pack(self, value: Any, out: bytearray, where: str) -> None:
        values = (value,) if self.count == 1 else value
        try:
            if isinstance(values, str) or any(isinstance(v, str | bytes) for v in values):
                raise TypeError("strings are not numbers")
            values = tuple(float(v) for v in values)
        except (TypeError, ValueError) as exc:
            raise _field_error(where, f"not {self.count} number(s): {value!r} ({exc})") from None
        if len(values) != self.count:
            raise _field_error(where, f"expected {self.count} values, got {len(values)}")
        if not all(math.isfinite(v) for v in values):
            raise _field_error(where, f"values must be finite, got {values}")
        try:
            out += struct.pack(self.fmt, *values)
        except (OverflowError, struct.error) as exc:
            raise _field_error(where, f"{values} do not fit float32: {exc}") from None

    def unpack(self, buf: bytes, pos: int, where: str) -> tuple[Any, int]:
        _need(buf, pos, self.size, where)
        values = struct.unpack_from(self.fmt, buf, pos)
        if not all(math.isfinite(v) for v in values):
            raise _field_error(where, f"non-finite float32 in {values}")
        return (values[0] if self.count == 1 else values), pos + self.size


class Text:
    """u8 length + that many printable ASCII bytes (0x20..0x7E), at most ``max_len``."""

    def __init__(self, max_len: int) -> None:
        self.max_len = max_len

    def _check(self, text: str, where: str) -> None:
        if len(text) > self.max_len:
            raise _field_error(where, f"{len(text)} characters; at most {self.max_len} allowed")
        if not all(" " <= c <= "~" for c in text):
            raise _field_error(where, f"{text!r} is not printable ASCII (0x20..0x7E)")

    def pack(self, value: Any, out: bytearray, where: str) -> None:
        if not isinstance(value, str):
            raise _field_error(where, f"expected a string, got {value!r}")
        self._check(value, where)
        out.append(len(value))
        out += value.encode("ascii")

    def unpack(self, buf: bytes, pos: int, where: str) -> tuple[Any, int]:
        _need(buf, pos, 1, where)
        n = buf[pos]
        if n > self.max_len:
            raise _field_error(where, f"length {n}; at most {self.max_len} allowed")
        _need(buf, pos + 1, n, where)
        text = bytes(buf[pos + 1:pos + 1 + n]).decode("latin-1")
        self._check(text, where)
        return text, pos + 1 + n


class Rows:
    """u16 row count + that many records of the dataclass ``cls`` (at most ``max_rows``)."""

    def __init__(self, cls: type, max_rows: int = 0xFFFF) -> None:
        self.cls = cls
        self.count = UInt(2, max_rows)

    def pack(self, value: Any, out: bytearray, where: str) -> None:
        if not isinstance(value, tuple | list):
            raise _field_error(where, f"expected a tuple of {self.cls.__name__}, got {value!r}")
        rows = tuple(value)
        self.count.pack(len(rows), out, f"{where} (row count)")
        for i, row in enumerate(rows):
            if not isinstance(row, self.cls):
                raise _field_error(f"{where}[{i}]", f"expected {self.cls.__name__}, got {row!r}")
            pack_into(row, out, f"{where}[{i}]")

    def unpack(self, buf: bytes, pos: int, where: str) -> tuple[Any, int]:
        n, pos = self.count.unpack(buf, pos, f"{where} (row count)")
        rows = []
        for i in range(n):
            row, pos = unpack_from(self.cls, buf, pos, f"{where}[{i}]")
            rows.append(row)
        return tuple(rows), pos


U8 = UInt(1)
U16 = UInt(2)
U32 = UInt(4)
F32 = Floats(1)
VEC6 = Floats(6)
NAME = Text(32)
TEXT = Text(80)


_REQUIRED = object()


def wire(kind: UInt | Enum | Floats | Text | Rows, absent: Any = _REQUIRED) -> Any:
    """Declare a dataclass field's wire type: ``x: int = wire(U16)`` (no default value).

    ``absent`` makes a *trailing optional* field (added after version 1 of a message): a
    payload that ends before it decodes with ``absent`` (an older peer did not send it), and
    the encoder leaves it out while it and every field after it equal their ``absent``
    values, so such a message is byte for byte what an older peer sends.
    """
    if absent is _REQUIRED:
        return dataclasses.field(metadata={"wire": kind})
    return dataclasses.field(default=absent, metadata={"wire": kind, "absent": absent})


@functools.cache
def _absent(cls: type) -> tuple[Any, ...]:
    """Per field of ``cls`` in wire order its ``absent`` value, or the required marker."""
    return tuple(f.metadata.get("absent", _REQUIRED) for f in dataclasses.fields(cls))


@functools.cache
def layout(cls: type) -> tuple[tuple[str, Any], ...]:
    """The ``(field name, wire type)`` pairs of a message or row class, in wire order."""
    return tuple((f.name, f.metadata["wire"]) for f in dataclasses.fields(cls))


def pack_into(obj: Any, out: bytearray, where: str) -> None:
    """Append the fields of ``obj`` to ``out`` in wire order (trailing absent ones left out)."""
    fields, absent = layout(type(obj)), _absent(type(obj))
    end = len(fields)
    while end and absent[end - 1] is not _REQUIRED and getattr(obj, fields[end - 1][0]) == absent[end - 1]:
        end -= 1
    for name, kind in fields[:end]:
        kind.pack(getattr(obj, name), out, f"{where}.{name}")


def unpack_from(cls: type, buf: bytes, pos: int, where: str) -> tuple[Any, int]:
    """Read one ``cls`` starting at ``pos``; returns it and the position after it.

    Trailing optional fields (:func:`wire` ``absent``) missing at the end of ``buf`` take
    their ``absent`` values (only for the last object of a payload: rows carry none)."""
    values = {}
    for (name, kind), absent in zip(layout(cls), _absent(cls), strict=True):
        if pos == len(buf) and absent is not _REQUIRED:
            values[name] = absent
            continue
        values[name], pos = kind.unpack(buf, pos, f"{where}.{name}")
    return cls(**values), pos


def pack(obj: Any) -> bytes:
    """The payload bytes of a message dataclass."""
    out = bytearray()
    pack_into(obj, out, type(obj).__name__)
    return bytes(out)


def unpack(cls: type, payload: bytes) -> Any:
    """The message ``cls`` from exactly ``payload``; extra bytes are ``BAD_LENGTH``."""
    obj, pos = unpack_from(cls, payload, 0, cls.__name__)
    if pos != len(payload):
        raise ProtocolError(
            f"{cls.__name__}: payload has {len(payload)} bytes; the fields end at {pos}",
            ErrorCode.BAD_LENGTH,
        )
    return obj
