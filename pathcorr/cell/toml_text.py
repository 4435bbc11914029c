"""TOML text of a cell file's data (the nested dict :func:`pathcorr.cell.loader.parse_cell` takes).

No TOML writer is installed; this writes what cell files use: tables, arrays of tables, basic
strings (every control character escaped), integers, floats (``repr``: exact), booleans and
arrays. ``tomllib.loads(cell_toml(data)) == data``. Used by the planned cell files
(:mod:`planner.points.cellfile`) and the random cells (:mod:`pathcorr.simulation.random_cell`).
"""

from __future__ import annotations

import json
import math
import re

from pathcorr.errors import CellError

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _string(v: str) -> str:
    """A TOML basic string: JSON escapes every control character but DEL, which TOML forbids too."""
    return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")


def _key(k: str) -> str:
    return k if _BARE_KEY.fullmatch(k) else _string(k)


def _value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise CellError(f"cannot write the non-finite number {v!r} to a cell file")
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise CellError(f"cannot write a {type(v).__name__} to a cell file")


def _is_table_array(v: object) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def _emit(table: dict, path: list[str], lines: list[str]) -> None:
    for k, v in table.items():
        if not isinstance(v, dict) and not _is_table_array(v):
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in table.items():
        if isinstance(v, dict):
            lines += ["", "[" + ".".join(_key(p) for p in [*path, k]) + "]"]
            _emit(v, [*path, k], lines)
        elif _is_table_array(v):
            for entry in v:
                lines += ["", "[[" + ".".join(_key(p) for p in [*path, k]) + "]]"]
                _emit(entry, [*path, k], lines)


def cell_toml(data: dict, header: str = "") -> str:
    """TOML text of a parsed cell file ``data`` (tables, arrays of tables, strings, numbers,
    booleans, arrays); ``tomllib.loads`` gives ``data`` back. ``header`` lines become comments."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    _emit(data, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"
