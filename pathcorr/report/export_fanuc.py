"""A correction table as a FANUC position-register listing (the layout of ``POSREG.VA``).

Path point ``i`` (1-based, path order) is position register ``PR[i]``, its comment the point
name (at most 16 characters, FANUC's limit), its values the correction as a frame in the
table's axes: X, Y, Z in mm and W, P, R in degrees, FANUC's fixed-axis angles
``R = Rz(R) Ry(P) Rx(W)`` (the KUKA ``A, B, C`` of :func:`pathcorr.geometry.pose_to_kuka`
in reverse order: W = C, P = B, R = A). Status code and 1-sigma (mm) follow in numeric
registers ``R[2 i - 1]`` and ``R[2 i]``::

    [*POSREG*]$POSREG  Storage: CMOS  Access: RW  : ARRAY[1,2] OF Position Reg
     [1,1] = 'W01'
      Group: 1   Config: N U T, 0, 0, 0
      X:     0.123   Y:    -0.456   Z:     0.789
      W:     0.010   P:     0.000   R:     0.000
    [*NUMREG*]$NUMREG  Storage: CMOS  Access: RW  : ARRAY[4] OF Numeric Reg
     [1] = 0  'W01 status'
     [2] = 0.046  'W01 sigma mm'

An offset PR has no arm configuration of its own; ``Config`` is printed as FANUC's default.
Values are printed with 3 decimals, as the controller shows them.
"""

from __future__ import annotations

import re

import numpy as np

from pathcorr.geometry import pose_from_kuka, pose_to_kuka
from pathcorr.report.export_rows import (
    ExportError,
    ExportHeader,
    ParsedRow,
    row_poses,
    status_code,
    status_of,
)
from planner.table import STATUSES, CorrectionTable

DECIMALS = 3
COMMENT = 16
"""FANUC's longest register comment."""


def write(table: CorrectionTable, header: ExportHeader) -> str:
    """The listing of ``table``."""
    n, d = len(table.rows), DECIMALS
    codes = ", ".join(f"{i} {s}" for i, s in enumerate(STATUSES))
    out = [f"! pathcorr corrections: run {header.run_id}, cell {header.cell}, program {header.program}, "
           f"robot {header.robot}; PR: correction frames in {header.frame} axes, X Y Z [mm], W P R [deg]; "
           f"R[2i-1]: status code ({codes}), R[2i]: 1-sigma [mm]",
           f"[*POSREG*]$POSREG  Storage: CMOS  Access: RW  : ARRAY[1,{n}] OF Position Reg"]
    for i, (row, T) in enumerate(zip(table.rows, row_poses(table), strict=True), start=1):
        x, y, z, a, b, c = pose_to_kuka(T)
        out += [f" [1,{i}] = '{row.name[:COMMENT]}'", "  Group: 1   Config: N U T, 0, 0, 0",
                f"  X: {x:9.{d}f}   Y: {y:9.{d}f}   Z: {z:9.{d}f}",
                f"  W: {c:9.{d}f}   P: {b:9.{d}f}   R: {a:9.{d}f}"]
    out.append(f"[*NUMREG*]$NUMREG  Storage: CMOS  Access: RW  : ARRAY[{2 * n}] OF Numeric Reg")
    for i, row in enumerate(table.rows, start=1):
        out += [f" [{2 * i - 1}] = {status_code(row.status)}  '{row.name[:COMMENT - 7]} status'",
                f" [{2 * i}] = {row.sigma * 1e3:.{d}f}  '{row.name[:COMMENT - 9]} sigma mm'"]
    return "\n".join([*out, ""])


_NUM = r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?"
_PR = re.compile(rf"\[1,(\d+)\] = '([^']*)'\s*\n\s*Group: 1\s+Config: [^\n]*\n"
                 rf"\s*X:\s*({_NUM})\s+Y:\s*({_NUM})\s+Z:\s*({_NUM})\s*\n"
                 rf"\s*W:\s*({_NUM})\s+P:\s*({_NUM})\s+R:\s*({_NUM})")
_REG = re.compile(rf"^\s*\[(\d+)\] = ({_NUM})\s+'[^']*'\s*$", re.M)


def parse(text: str) -> list[ParsedRow]:
    """The rows of a listing written by :func:`write` (:class:`ExportError` if malformed)."""
    m = re.search(r"\[\*POSREG\*\]\$POSREG .*ARRAY\[1,(\d+)\] OF Position Reg", text)
    k = text.find("[*NUMREG*]")
    if m is None or k < 0:
        raise ExportError("FANUC listing: expected a [*POSREG*] and a [*NUMREG*] section")
    n = int(m.group(1))
    prs = {int(p.group(1)): p for p in _PR.finditer(text[:k])}
    regs = {int(r.group(1)): float(r.group(2)) for r in _REG.finditer(text[k:])}
    if sorted(prs) != list(range(1, n + 1)) or sorted(regs) != list(range(1, 2 * n + 1)):
        raise ExportError(f"FANUC listing: expected PR[1..{n}] and R[1..{2 * n}], got PR {sorted(prs)} "
                          f"and R {sorted(regs)}")
    rows = []
    for i in range(1, n + 1):
        p = prs[i]
        x, y, z, w, pitch, r = (float(v) for v in p.group(3, 4, 5, 6, 7, 8))
        rows.append(ParsedRow(p.group(2), status_of(int(regs[2 * i - 1]), f"FANUC listing PR[{i}]"),
                              pose_from_kuka(np.array([x, y, z, r, pitch, w])), regs[2 * i]))
    return rows
