"""Text reports of an archive for people (mm and degrees): the run listing, one run, a
recomputation. Pure functions from records to strings; the CLI reads the archive and prints.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from pathcorr.archive.listing import RunInfo
from pathcorr.archive.records import Result, RunRecord
from pathcorr.archive.store import COMPLETE
from pathcorr.geometry import DOF_NAMES, correction_to_mm_deg
from pathcorr.texttables import table

if TYPE_CHECKING:
    from pathcorr.recompute.batch import RecomputeReport


def mm_deg(values: np.ndarray, dofs: Sequence[str] | None = None) -> str:
    """A correction or offset (6,) in mm / deg, only ``dofs`` if given, as one compact string."""
    v = correction_to_mm_deg(values)
    v = [x for x, d in zip(v, DOF_NAMES, strict=True) if dofs is None or d in dofs]
    return " ".join(f"{x:+.3f}" if np.isfinite(x) else "nan" for x in v)


def summary_cells(summary: dict | None, points: int | None) -> list[str]:
    """The eq. 8 summary of a run listing in mm / deg; dashes where there is none."""
    s = summary or {}

    def fmt(key: str, scale) -> str:
        return "-" if s.get(key) is None else f"{scale(s[key]):.3f}"

    mm, deg = (lambda v: v * 1e3), np.degrees
    return [f"{s['corrected']}/{points}" if s else "-", fmt("rms_translation", mm),
            fmt("max_translation", mm), fmt("rms_rotation", deg), fmt("max_rotation", deg)]


def profiles_cell(info: RunInfo) -> str:
    """Whether a listed run still holds its profiles: ``yes``, ``pruned <date>``, ``no``, ``-``."""
    if info.profiles is None:
        return "-"
    if info.profiles:
        return "yes"
    return f"pruned {info.pruned[:10]}" if info.pruned else "no"


def usage_text(where: str, usage) -> str:
    """``runs du``: bytes per kind (:class:`pathcorr.archive.retention.DiskUsage`), per run."""
    kinds = [k for k in usage.bytes if usage.files[k]]
    disk, runs = usage.disk, max(usage.runs, 1)

    def row(kind: str, files: int, size: int, on_disk: int | None) -> list[object]:
        return [kind, files, f"{size / 1e6:.3f}", "-" if on_disk is None else f"{on_disk / 1e6:.3f}",
                f"{size / runs / 1e3:.1f}", "-" if on_disk is None else f"{on_disk / runs / 1e3:.1f}"]

    rows = [row(k, usage.files[k], usage.bytes[k], None if disk is None else disk[k]) for k in kinds]
    rows.append(row("total", sum(usage.files.values()), sum(usage.bytes.values()),
                    None if disk is None else sum(disk.values())))
    return (f"{where}: {usage.runs} runs\n"
            + table(["kind", "files", "bytes [MB]", "on disk [MB]", "bytes per run [kB]",
                     "on disk per run [kB]"], rows))


def runs_listing(where: str, infos: Sequence[RunInfo]) -> str:
    """``runs list``: one line per run (time, work object, status, eq. 8 summary), then why
    each run that is not complete is not."""
    if not infos:
        return f"{where}: no runs"
    rows = [[i.run_id, i.time or "-", i.workobject_id or "-", "-" if i.points is None else i.points,
             i.status, *summary_cells(i.summary, i.points), profiles_cell(i)] for i in infos]
    lines = [table(["run", "time (UTC)", "work object", "points", "status", "eq. 8 corrected",
                    "RMS [mm]", "max [mm]", "RMS [deg]", "max [deg]", "profiles"], rows)]
    lines += [f"{i.run_id}: {i.status}: {i.problem}" for i in infos if i.status != COMPLETE]
    return "\n".join(lines)


def result_lines(name: str, result: Result) -> list[str]:
    """One line per result of a run (its arrays and attribute keys); a result holding
    correction tables adds a line per table with its row statuses."""
    shapes = [f"{k} {v.shape}" for k, v in result.arrays.items()]
    arrays = ", ".join(shapes[:4]) + (f", ... ({len(shapes)} arrays)" if len(shapes) > 4 else "")
    out = [f"result {name}: {arrays or 'no arrays'}; attrs: {', '.join(sorted(result.attrs)) or '-'}"]
    tables = result.attrs.get("tables")
    if isinstance(tables, list):
        for t in tables:
            counts = Counter(t.get("status", ()))
            out.append(f"  table {t.get('program')} (robot {t.get('robot')}, {t.get('frame')} frame): "
                       + ", ".join(f"{n} {s}" for s, n in counts.items()))
    return out


def run_detail(run: RunRecord, dofs: Sequence[Sequence[str] | None], note: str = "") -> str:
    """``runs show``: the run's context, one line per correction point (feature, eq. 7/8 in
    the point's ``dofs``; None: all), and its results; ``note`` printed before the points."""
    lines = [f"run {run.run_id}: {run.time}, work object {run.workobject_id}, {len(run.point_names)} points, "
             f"motion {run.motion_time:.2f} s, training {run.training_id or '-'}, cell {run.cell_id or '-'}",
             f"software: {json.dumps(run.software)}; settings: {json.dumps(run.settings)}"]
    if note:
        lines.append(note)
    c = run.corrections
    rows = []
    for i, name in enumerate(run.point_names):
        row = [name, run.trigger_time[i], " ".join(f"{x * 1e3:.1f}" for x in run.T_wobj_tcp[i, :3, 3])]
        if c is not None:
            f = c.features
            s = np.concatenate([f.values[i, :2] * 1e3, np.degrees(f.values[i, 2:])])
            row += ["yes" if f.ok[i] else "no", f.rms[i] * 1e6,
                    " ".join(f"{x:.3f}" if np.isfinite(x) else "nan" for x in s),
                    ",".join(dofs[i] or ["all"]), mm_deg(c.eq7[i], dofs[i]), mm_deg(c.eq8[i], dofs[i]),
                    mm_deg(c.robot_offset[i], dofs[i]), f.reason[i] or "-"]
        rows.append(row)
    headers = ["point", "trigger [s]", "TCP xyz [mm]"]
    if c is not None:
        headers += ["feature", "rms [um]", "s: y z [mm] angle [deg]", "DOFs", "eq. 7 [mm|deg]",
                    "eq. 8 [mm|deg]", "x - x0 [mm|deg]", "reason"]
    lines.append(table(headers, rows))
    for name, result in run.results.items():
        lines += result_lines(name, result)
    return "\n".join(lines)


def _mm(v: float) -> str:
    return "-" if not np.isfinite(v) else f"{v * 1e3:.3f}"


def _deg(v: float) -> str:
    return "-" if not np.isfinite(v) else f"{np.degrees(v):.4f}"


def recompute_text(report: RecomputeReport) -> str:
    """A recomputation: where it wrote, per run a line (per part the largest and the RMS
    translation change; rotation; points that changed availability or status), per part
    and point old vs new over the runs, failures, and the time taken."""
    done = [line for line in report.lines if not line.error]
    where = (f"into archive {report.out} (runs with their result 'pipeline')" if report.out
             else f"as results {report.name!r} of the runs in {report.archive}")
    out = [f"recomputed {len(done)} of {len(report.lines)} runs {where}"]
    out += [f"skipped {s}" for s in report.skipped]
    parts = list(dict.fromkeys(p.part for line in done for p in line.parts))
    if done:
        rows = []
        for line in report.lines:
            by_part = {p.part: p for p in line.parts}
            cells = [f"{_mm(by_part[k].max_translation)} | {_mm(by_part[k].rms_translation)}"
                     if k in by_part else "-" for k in parts]
            rot = max((p.max_rotation for p in line.parts if np.isfinite(p.max_rotation)), default=np.nan)
            rows.append([line.run_id, "failed" if line.error else "ok", *cells, _deg(rot),
                         sum(p.changed for p in line.parts)])
        out += ["", "per run: new - old correction, translation max | RMS [mm] per part ('-': nothing "
                    "archived to compare with)",
                table(["run", "status", *parts, "max rot [deg]", "changed"], rows)]
    rows = []
    for s in report.stats:
        if not np.any(s.runs):
            out.append(f"{s.part} ({s.robot}): nothing archived to compare with")
            continue
        old, new, rms = s.rms(s.sum_old), s.rms(s.sum_new), s.rms(s.sum_change)
        rows += [[s.part, s.robot, name, int(s.runs[i]), _mm(old[i]), _mm(new[i]), _mm(s.max_change[i]),
                  _mm(rms[i]), _deg(s.max_rotation[i])] for i, name in enumerate(s.names)]
    if rows:
        out += ["", "per robot and point, over the runs: |translation| old and new (RMS) and the change",
                table(["part", "robot", "point", "runs", "old RMS [mm]", "new RMS [mm]", "max change [mm]",
                       "RMS change [mm]", "max rot change [deg]"], rows)]
    out += [""] + [f"run {line.run_id}: failed: {line.error}" for line in report.lines if line.error]
    out += [f"run {line.run_id}: {line.note}" for line in report.lines if line.note]
    t = report.timings
    rate = len(done) / max(report.wall, 1e-9)
    out.append(f"worker time: read {t.read:.2f} s, compute {t.compute:.2f} s, write {t.write:.2f} s "
               f"(CPU {t.cpu:.2f} s); wall {report.wall:.2f} s ({rate:.1f} runs/s)")
    same = len(report.identical)
    out.append(f"{len(done)} runs recomputed, {len(report.failed)} failed"
               + (f"; {same} of those recomputed already (identical results there)" if same else ""))
    return "\n".join(out)
