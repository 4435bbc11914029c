"""A correction table as an ABB RAPID module (``.mod``).

Per program a module ``PC_<program>`` with the row count and four arrays, one element per
path point in path order::

    MODULE PC_weld
      CONST num pc_weld_n := 2;
      CONST string pc_weld_name{2} := ["W01", "W02"];
      CONST pose pc_weld_ofs{2} := [
        [[0.1234,-0.4560,0.7890],[1.00000000,0.00000000,0.00000000,0.00000000]],
        [[0.2000,0.0000,0.0000],[0.99999999,0.00010000,0.00000000,0.00000000]]];
      CONST num pc_weld_st{2} := [0, 1];
      CONST num pc_weld_sig{2} := [0.0460, 0.0470];
    ENDMODULE

``ofs`` is the correction as a ``pose`` in the table's axes: ``trans`` in mm, ``rot`` a unit
quaternion ``[q1, q2, q3, q4]``, w first (:func:`pathcorr.geometry.pose_to_abb`); ``st`` the
status code (:func:`pathcorr.report.exports.status_code`), ``sig`` the predicted 1-sigma in
mm. A RAPID program applies ``ofs{i}`` with ``PoseMult(ofs{i}, ...)`` (docs/exports.md).
Translations are printed with 4 decimals, quaternion components with 8.
"""

from __future__ import annotations

import re

import numpy as np

from pathcorr.geometry import pose_from_abb, pose_to_abb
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
QUATERNION_DECIMALS = 8


def write(table: CorrectionTable, header: ExportHeader) -> str:
    """The ``.mod`` text of ``table`` (at least one element per array: RAPID has no empty ones)."""
    module = identifier("PC_", header.program, 32)
    v = module.lower()
    rows = table.rows
    n = max(len(rows), 1)
    poses = [pose_to_abb(T) for T in row_poses(table)] or [np.array([0, 0, 0, 1.0, 0, 0, 0])]
    names = [r.name[:80].replace('"', "'") for r in rows] or [""]
    st = [status_code(r.status) for r in rows] or [status_code("unavailable")]
    sig = [r.sigma * 1e3 for r in rows] or [0.0]
    d, q = DECIMALS, QUATERNION_DECIMALS
    pose_text = ",\n".join(
        "    [[" + ",".join(f"{v:.{d}f}" for v in p[:3]) + "],["
        + ",".join(f"{v:.{q}f}" for v in p[3:]) + "]]" for p in poses)
    codes = ", ".join(f"{i} {s}" for i, s in enumerate(STATUSES))
    return "\n".join([
        f"MODULE {module}",
        f"  ! pathcorr corrections: run {header.run_id}, cell {header.cell}, program {header.program}, "
        f"robot {header.robot}",
        f"  ! ofs: correction poses in {header.frame} axes, trans [mm], rot quaternion w first; "
        "sig: 1-sigma [mm]",
        f"  ! st: status code ({codes})",
        f"  CONST num {v}_n := {len(rows)};",
        f"  CONST string {v}_name{{{n}}} := [" + ", ".join(f'"{s}"' for s in names) + "];",
        f"  CONST pose {v}_ofs{{{n}}} := [\n{pose_text}];",
        f"  CONST num {v}_st{{{n}}} := [" + ", ".join(str(c) for c in st) + "];",
        f"  CONST num {v}_sig{{{n}}} := [" + ", ".join(f"{s:.{d}f}" for s in sig) + "];",
        "ENDMODULE", ""])


_NUM = r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?"


def _array(text: str, kind: str, suffix: str) -> str:
    m = re.search(rf"CONST {kind} \w+_{suffix}\{{(\d+)\}} := \[(.*?)\];", text, re.S)
    if m is None:
        raise ExportError(f"RAPID module: no 'CONST {kind} <name>_{suffix}{{n}} := [...];'")
    return m.group(2)


def parse(text: str) -> list[ParsedRow]:
    """The rows of a ``.mod`` written by :func:`write` (:class:`ExportError` if malformed)."""
    body = "\n".join(ln for ln in text.splitlines() if not ln.strip().startswith("!"))
    if not re.match(r"^\s*MODULE \w+\s*\n", body) or not body.rstrip().endswith("ENDMODULE"):
        raise ExportError("RAPID module: expected 'MODULE <name>' ... 'ENDMODULE'")
    m = re.search(r"CONST num \w+_n := (\d+);", body)
    if m is None:
        raise ExportError("RAPID module: no 'CONST num <name>_n := <count>;'")
    n = int(m.group(1))
    names = re.findall(r'"([^"]*)"', _array(body, "string", "name"))
    poses = re.findall(rf"\[\[({_NUM}),({_NUM}),({_NUM})\],\[({_NUM}),({_NUM}),({_NUM}),({_NUM})\]\]",
                       _array(body, "pose", "ofs"))
    st = re.findall(_NUM, _array(body, "num", "st"))
    sig = re.findall(_NUM, _array(body, "num", "sig"))
    if n == 0:
        return []
    if not len(names) == len(poses) == len(st) == len(sig) == n:
        raise ExportError(f"RAPID module: {n} rows declared, arrays of {len(names)}, {len(poses)}, "
                          f"{len(st)} and {len(sig)} elements")
    return [ParsedRow(name, status_of(int(c), f"RAPID module row {i + 1}"),
                      pose_from_abb(np.array([float(v) for v in p])), float(s))
            for i, (name, p, c, s) in enumerate(zip(names, poses, st, sig, strict=True))]
