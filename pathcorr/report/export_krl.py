"""A correction table as a KUKA KRL data list (``.dat``).

Per program ``PC_<PROGRAM>`` (an identifier of at most 24 characters) it declares the row
count and three arrays, one element per path point in path order::

    DEFDAT PC_WELD PUBLIC
    DECL GLOBAL INT PC_WELD_N=12
    DECL GLOBAL FRAME PC_WELD_OFS[12]
    DECL GLOBAL INT PC_WELD_ST[12]
    DECL GLOBAL REAL PC_WELD_SIG[12]
    PC_WELD_OFS[1]={X 0.1234,Y -0.4560,Z 0.7890,A 0.0100,B 0.0000,C 0.0000} ; W01 ok
    PC_WELD_ST[1]=0
    PC_WELD_SIG[1]=0.0460
    ENDDAT

``OFS`` is the correction as a frame in the table's axes (X, Y, Z mm; A, B, C deg: KUKA's
rotation ``Rz(A) Ry(B) Rx(C)``, :func:`pathcorr.geometry.pose_to_kuka`), ``ST`` the status
code (:func:`pathcorr.report.exports.status_code`), ``SIG`` the predicted 1-sigma in mm. A
robot program applies ``OFS[i]`` to its point ``i`` as a tool-side offset in the table's
frame (docs/exports.md). Values are printed with 4 decimals.
"""

from __future__ import annotations

import re

import numpy as np

from pathcorr.geometry import pose_from_kuka, pose_to_kuka
from pathcorr.report.export_rows import (
    ExportError,
    ExportHeader,
    ParsedRow,
    identifier,
    row_poses,
    status_code,
    status_of,
)
from planner.table import STATUSES, CorrectionTable

DECIMALS = 4


def write(table: CorrectionTable, header: ExportHeader) -> str:
    """The ``.dat`` text of ``table``."""
    name = identifier("PC_", header.program.upper(), 16)
    n = len(table.rows)
    codes = ", ".join(f"{i} {s}" for i, s in enumerate(STATUSES))
    lines = [
        f"DEFDAT {name} PUBLIC",
        f"; pathcorr corrections: run {header.run_id}, cell {header.cell}, program {header.program}, "
        f"robot {header.robot}",
        f"; OFS: correction frames in {header.frame} axes, X Y Z [mm], A B C [deg] (Rz(A) Ry(B) Rx(C)); "
        f"SIG: 1-sigma [mm]",
        f"; ST: status code ({codes})",
        f"DECL GLOBAL INT {name}_N={n}",
        f"DECL GLOBAL FRAME {name}_OFS[{max(n, 1)}]",
        f"DECL GLOBAL INT {name}_ST[{max(n, 1)}]",
        f"DECL GLOBAL REAL {name}_SIG[{max(n, 1)}]",
    ]
    f = f".{DECIMALS}f"
    for i, (row, T) in enumerate(zip(table.rows, row_poses(table), strict=True), start=1):
        x, y, z, a, b, c = pose_to_kuka(T)
        lines += [f"{name}_OFS[{i}]={{X {x:{f}},Y {y:{f}},Z {z:{f}},A {a:{f}},B {b:{f}},C {c:{f}}}} "
                  f"; {row.name} {row.status}",
                  f"{name}_ST[{i}]={status_code(row.status)}",
                  f"{name}_SIG[{i}]={row.sigma * 1e3:{f}}"]
    return "\n".join([*lines, "ENDDAT", ""])


_NUM = r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?"
_OFS = re.compile(rf"^(\w+)_OFS\[(\d+)\]=\{{X ({_NUM}),Y ({_NUM}),Z ({_NUM}),A ({_NUM}),B ({_NUM}),"
                  rf"C ({_NUM})\}}\s*;\s*(\S+)\s+(\w+)$")
_INT = re.compile(rf"^(\w+)_(ST|SIG)\[(\d+)\]=({_NUM})$")
_N = re.compile(r"^DECL GLOBAL INT (\w+)_N=(\d+)$")


def parse(text: str) -> list[ParsedRow]:
    """The rows of a ``.dat`` written by :func:`write` (:class:`ExportError` if malformed)."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if not lines or not re.match(r"^DEFDAT \w+ PUBLIC$", lines[0]) or lines[-1] != "ENDDAT":
        raise ExportError("KRL data list: expected 'DEFDAT <name> PUBLIC' ... 'ENDDAT'")
    count, ofs, st, sig, names = None, {}, {}, {}, {}
    for k, ln in enumerate(lines[1:-1], start=2):
        if ln.startswith(";") or re.match(r"^DECL GLOBAL (FRAME|INT|REAL) \w+\[", ln):
            continue
        if m := _N.match(ln):
            count = int(m.group(2))
        elif m := _OFS.match(ln):
            i = int(m.group(2))
            ofs[i] = np.array([float(v) for v in m.group(3, 4, 5, 6, 7, 8)])
            names[i] = (m.group(9), m.group(10))
        elif m := _INT.match(ln):
            (st if m.group(2) == "ST" else sig)[int(m.group(3))] = float(m.group(4))
        else:
            raise ExportError(f"KRL data list line {k}: not a declaration of this format: {ln!r}")
    if count is None or sorted(ofs) != list(range(1, count + 1)) or sorted(st) != sorted(ofs) \
            or sorted(sig) != sorted(ofs):
        raise ExportError(f"KRL data list: expected OFS, ST and SIG for rows 1..{count}")
    rows = []
    for i in range(1, count + 1):
        status = status_of(int(st[i]), f"KRL data list row {i}")
        if status != names[i][1]:
            raise ExportError(f"KRL data list row {i}: status code {int(st[i])} but comment {names[i][1]!r}")
        rows.append(ParsedRow(names[i][0], status, pose_from_kuka(ofs[i]), sig[i]))
    return rows
