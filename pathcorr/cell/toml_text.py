"""TOML text of a cell file's data (the nested dict :func:`pathcorr.cell.loader.parse_cell` takes).

Only what cell files use: tables, arrays of tables, strings, booleans, integers, floats,
arrays of those (nested), and inline tables for small dicts of scalars (``section``).
``tomllib.loads(cell_toml(data)) == data`` for such data (floats as ``repr``, exact).
"""

from __future__ import annotations

import math

INLINE_KEYS = ("section",)
"""Keys whose dict value is written as an inline table."""


def _value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cell files hold finite numbers only, got {v!r}")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML form for {type(v).__name__}: {v!r}")


def _is_table_array(v: object) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def _emit(table: dict, path: str, out: list[str]) -> None:
    scalars = [
        (k, v)
        for k, v in table.items()
        if not (isinstance(v, dict) and k not in INLINE_KEYS) and not _is_table_array(v)
    ]
    for k, v in scalars:
        out.append(f"{k} = {_value(v)}")
    for k, v in table.items():
        sub = f"{path}.{k}" if path else k
        if isinstance(v, dict) and k not in INLINE_KEYS:
            out.append("")
            out.append(f"[{sub}]")
            _emit(v, sub, out)
        elif _is_table_array(v):
            for item in v:
                out.append("")
                out.append(f"[[{sub}]]")
                _emit(item, sub, out)


def cell_toml(data: dict, header: str = "") -> str:
    """TOML text of ``data``; ``header`` lines are written first as comments."""
    out = [f"# {line}".rstrip() for line in header.splitlines()]
    _emit(data, "", out)
    return "\n".join(out).lstrip("\n") + "\n"
