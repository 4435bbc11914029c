"""Where reports are written: the run pages, the trend page and CSV, the exports (the I/O edge).

Pure text comes from :mod:`~pathcorr.report.page`, :mod:`~pathcorr.report.trend_page` and
:mod:`~pathcorr.report.exports`; this module only names files and writes them.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

from pathcorr.archive import COMPLETE, list_runs, read_cell, read_run
from pathcorr.archive.results import PIPELINE, read_tables
from pathcorr.archive.store import ArchiveStore
from pathcorr.errors import ArchiveError, PathcorrError, unknown_choice
from pathcorr.report.exports import export_text, header_of
from pathcorr.report.page import run_page
from pathcorr.report.sources import view_of_archived
from pathcorr.report.trend import control_chart
from pathcorr.report.trend_data import read_trend
from pathcorr.report.trend_page import trend_csv, trend_page
from pathcorr.report.view import RunView


def file_stem(name: str) -> str:
    """A file name from a run id or a program name (anything but ``[A-Za-z0-9_.-]`` -> ``-``)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "-", name) or "run"


def _write(path: Path, text: str) -> Path:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise PathcorrError(f"{path}: cannot write the report ({exc.strerror})") from exc
    return path


def write_run_page(view: RunView, folder: str | Path, stem: str) -> Path:
    """Write ``<folder>/<stem>.html``, the page of ``view``; returns its path."""
    return _write(Path(folder) / f"{file_stem(stem)}.html", run_page(view))


def write_trend(archive: ArchiveStore, folder: str | Path, run_ids: Sequence[str] | None = None,
                baseline: int | None = None) -> tuple[Path, Path, int]:
    """Write ``trend.html`` and ``trend.csv`` over ``run_ids`` (default every complete run);
    returns their paths and the number of series out of control."""
    data = read_trend(archive, run_ids)
    chart = control_chart(data.values, data.names, data.unit, baseline=baseline)
    title = f"trend over {len(data.run_ids)} runs of {archive.label}"
    html = _write(Path(folder) / "trend.html", trend_page(title, data, chart))
    table = _write(Path(folder) / "trend.csv", trend_csv(data, chart))
    return html, table, int(chart.out.any(axis=0).sum())


def report_runs(archive: ArchiveStore, run_ids: Sequence[str], folder: str | Path,
                latest: bool) -> list[Path]:
    """Write the page of each of ``run_ids`` (none given and ``latest``: the latest complete run)."""
    runs = list(run_ids)
    if not runs and latest:
        done = [i.run_id for i in list_runs(archive) if i.status == COMPLETE]
        if not done:
            raise ArchiveError(f"{archive.label}: no complete run to report")
        runs = done[-1:]
    return [write_run_page(view_of_archived(archive, r), folder, r) for r in runs]


def export_run(archive: ArchiveStore, run_id: str, robot: str, program: str | None,
               fmt: str) -> dict[str, str]:
    """The export text (format ``fmt``) of each production table of ``robot`` in run ``run_id``
    (only ``program`` if given), keyed by program; :class:`ArchiveError` naming the valid robots."""
    run = read_run(archive, run_id, profiles=False)
    if PIPELINE not in run.results:
        raise ArchiveError(f"run {run_id!r}: no production result {PIPELINE!r} to export")
    every = read_tables(run.results[PIPELINE])
    tables = [t for t in every.values() if t.robot == robot and program in (None, t.program)]
    if not tables:
        robots = sorted({t.robot for t in every.values()})
        why = (unknown_choice("robot", robot, robots) if robot not in robots
               else f"robot {robot!r} has no program {program!r}")
        raise ArchiveError(f"run {run_id!r}: {why}")
    cell = read_cell(archive, run.cell_id).name if run.cell_id else "-"
    return {t.program: export_text(t, fmt, header_of(t, run.run_id, cell)) for t in tables}
