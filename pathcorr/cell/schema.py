"""A small reader for nested TOML tables that names the file and field path in every error.

Each :class:`Table` remembers which keys were read; :meth:`Table.done` turns any key left
over into an error (unknown keys are errors, never silently ignored). Values come out
converted to SI where the key says its unit: ``_mm`` -> m, ``_deg`` -> rad, ``_ms`` -> s,
``_mm_s`` -> m/s.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from pathcorr.errors import CellError

_REQUIRED = object()
UNIT_SCALE = {"_mm_s": 1e-3, "_mm": 1e-3, "_deg": math.pi / 180.0, "_ms": 1e-3}


def show(value: Any) -> str:
    """A value as a message shows it: floats rounded to 9 significant digits, lists item-wise."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, float):
        return repr(float(f"{value:.9g}"))  # 235.00000000000003 -> 235.0
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(show(v) for v in value) + "]"
    return repr(value)


def likely_key(key: str, valid: Iterable[str]) -> str | None:
    """The valid key that ``key`` most likely misspells, or names without its unit suffix."""
    valid = sorted(set(valid))
    for v in valid:
        if v != key and any(v == key + suffix for suffix in UNIT_SCALE):
            return v
    match = difflib.get_close_matches(key, valid, n=1, cutoff=0.75)
    return match[0] if match and match[0] != key else None


def unit_scale(key: str) -> float:
    """SI scale factor implied by a key's unit suffix (1.0 when it names none)."""
    for suffix, scale in UNIT_SCALE.items():
        if key.endswith(suffix):
            return scale
    return 1.0


class Table:
    """One TOML table at ``path`` inside ``file``; read values with the typed getters."""

    def __init__(self, data: Any, file: str, path: str) -> None:
        if not isinstance(data, dict):
            raise CellError(f"{file}: {path}: expected a table, got {type(data).__name__}")
        self.data = data
        self.file = file
        self.path = path
        self._read: set[str] = set()

    def where(self, key: str) -> str:
        """``file: path.key`` for messages."""
        return f"{self.file}: {self.path + '.' if self.path else ''}{key}"

    def error(self, key: str, expected: str, got: Any = _REQUIRED) -> CellError:
        """A :class:`CellError` naming the file, the field path and what was expected."""
        tail = "" if got is _REQUIRED else f", got {show(got)}"
        return CellError(f"{self.where(key)}: expected {expected}{tail}")

    def has(self, key: str) -> bool:
        """Whether ``key`` is present."""
        return key in self.data

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        """The value at ``key`` as TOML gave it; missing and required -> error."""
        self._read.add(key)
        if key not in self.data:
            if default is _REQUIRED:
                # a key the file has, no getter has read and that looks like this one is a slip
                unread = [k for k in self.data if k not in self._read]
                slip = next((k for k in unread if likely_key(k, [key]) == key), None)
                if slip is not None:
                    raise CellError(f"{self.where(slip)}: unknown key; did you mean {key!r}?"
                                    f"{_unit_hint(slip, key)}")
                raise CellError(f"{self.where(key)}: missing required field")
            return default
        return self.data[key]

    def number(
        self,
        key: str,
        default: Any = _REQUIRED,
        minimum: float | None = None,
        positive: bool = False,
        maximum: float | None = None,
    ) -> float:
        """A number converted to SI by the key's unit suffix, with range checks."""
        value = self.raw(key, default)
        if value is None:
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.error(key, "a finite number", value)
        if positive and value <= 0:
            raise self.error(key, "a positive number", value)
        if minimum is not None and value < minimum:
            raise self.error(key, f"a number >= {minimum:g}", value)
        if maximum is not None and value > maximum:
            raise self.error(key, f"a number <= {maximum:g}", value)
        return float(value) * unit_scale(key)

    def integer(
        self, key: str, default: Any = _REQUIRED, minimum: int | None = None, maximum: int | None = None
    ) -> int:
        """An integer, optionally bounded."""
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, "an integer", value)
        if minimum is not None and value < minimum:
            raise self.error(key, f"an integer >= {minimum}", value)
        if maximum is not None and value > maximum:
            raise self.error(key, f"an integer <= {maximum}", value)
        return value

    def text(self, key: str, default: Any = _REQUIRED, choices: Sequence[str] | None = None) -> str:
        """A string, optionally one of ``choices`` (listed in the error)."""
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.error(key, "a string", value)
        if choices is not None and value not in choices:
            raise self.error(key, f"one of {', '.join(choices)}", value)
        return value

    def flag(self, key: str, default: Any = _REQUIRED) -> bool:
        """A boolean."""
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, "true or false", value)
        return value

    def vector(
        self, key: str, n: int | None = None, default: Any = _REQUIRED, minimum: float | None = None
    ) -> np.ndarray:
        """A list of ``n`` numbers (any length if ``n`` is None), converted to SI."""
        value = self.raw(key, default)
        if isinstance(value, np.ndarray):
            return value
        want = f"{n} numbers" if n is not None else "a list of numbers"
        if not isinstance(value, list):
            raise self.error(key, want, value)
        if n is not None and len(value) != n:
            raise CellError(f"{self.where(key)}: expected {n} numbers, got {len(value)}")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise self.error(key, want, value)
        arr = np.array(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise self.error(key, "finite numbers", value)
        if minimum is not None and np.any(arr < minimum):
            raise self.error(key, f"numbers >= {minimum:g}", value)
        return arr * unit_scale(key)

    def matrix(self, key: str, columns: int, min_rows: int = 1) -> np.ndarray:
        """A list of rows of ``columns`` numbers each, converted to SI: (rows, columns)."""
        value = self.raw(key)
        if not isinstance(value, list) or len(value) < min_rows:
            raise self.error(key, f"a list of at least {min_rows} rows of {columns} numbers", value)
        rows = []
        for i, row in enumerate(value):
            ok = isinstance(row, list) and len(row) == columns
            if not ok or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in row):
                raise CellError(
                    f"{self.where(key)}[{i}]: expected {columns} numbers, got {row!r}"
                )
            rows.append(row)
        return np.array(rows, dtype=float) * unit_scale(key)

    def strings(self, key: str, default: Any = _REQUIRED) -> tuple[str, ...]:
        """A list of strings."""
        value = self.raw(key, default)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.error(key, "a list of strings", value)
        return tuple(value)

    def table(self, key: str, default: Any = _REQUIRED) -> Table:
        """The sub-table at ``key`` (an empty one when optional and missing)."""
        value = self.raw(key, {} if default is not _REQUIRED else _REQUIRED)
        return Table(value, self.file, f"{self.path + '.' if self.path else ''}{key}")

    def tables(self, key: str, default: Any = _REQUIRED) -> list[Table]:
        """An array of tables at ``key``."""
        value = self.raw(key, [] if default is not _REQUIRED else _REQUIRED)
        if not isinstance(value, list):
            raise self.error(key, "an array of tables ([[...]])", value)
        base = f"{self.path + '.' if self.path else ''}{key}"
        return [Table(v, self.file, f"{base}[{i}]") for i, v in enumerate(value)]

    def children(self) -> list[tuple[str, Table]]:
        """Every key of this table as a named sub-table (for ``[robots.<name>]`` style)."""
        return [(k, self.table(k)) for k in list(self.data)]

    def done(self) -> None:
        """Raise for the first key that no getter read (an unknown key)."""
        for key in self.data:
            if key not in self._read:
                valid = ", ".join(sorted(self._read)) or "none"
                guess = likely_key(key, self._read)
                hint = f" did you mean {guess!r}?{_unit_hint(key, guess)}" if guess else ""
                raise CellError(f"{self.where(key)}: unknown key;{hint} valid keys here: {valid}")


def _unit_hint(written: str, meant: str | None) -> str:
    """`` (the unit is part of the key)`` when ``meant`` is ``written`` with a unit suffix."""
    with_unit = {written + suffix for suffix in UNIT_SCALE}
    return " (the unit is part of the key)" if meant in with_unit else ""
