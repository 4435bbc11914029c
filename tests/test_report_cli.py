"""``pathcorr report``, ``pathcorr export`` and ``pathcorr run --format`` on an archived default run.

Truths: the archived run's own tables (the export parses back to them), its points (one page
marker each), and the job's per-point table (the CSV form holds its rows).
"""

from __future__ import annotations

import csv
import io
from datetime import UTC, datetime

import numpy as np
import pytest

from pathcorr.archive import open_archive
from pathcorr.cell.loader import default_cell_path
from pathcorr.cli import main
from pathcorr.cli.commands import _print_run
from pathcorr.report.exports import parse_export
from pathcorr.simulation.job_archive import archive_job

RUN = "run-20261217T000000Z"


@pytest.fixture(scope="module")
def archived(default_job, tmp_path_factory):
    path = tmp_path_factory.mktemp("report") / "a.zarr"
    text = default_cell_path().read_text(encoding="utf-8")
    archive_job(open_archive(str(path), mode="a"), default_job, text, datetime(2026, 12, 17, tzinfo=UTC), RUN,
                "WO-1")
    return str(path)


def test_report_writes_the_latest_runs_page_and_refuses_a_trend_of_one_run(archived, tmp_path, capsys,
                                                                           default_job):
    assert main(["report", archived, "--out", str(tmp_path / "out")]) == 0
    page = (tmp_path / "out" / f"{RUN}.html").read_text(encoding="utf-8")
    assert page.count('class="pt"') == 2 * len(default_job.cell.measurement.points)  # two views
    assert main(["report", archived, "--out", str(tmp_path / "out"), "--trend"]) == 1
    assert "a trend needs at least 5 runs, got 1" in capsys.readouterr().err


@pytest.mark.parametrize("fmt", ["krl", "rapid", "fanuc", "csv"])
def test_export_writes_the_robots_table_that_parses_back(archived, tmp_path, capsys, default_job, fmt):
    out = tmp_path / f"weld.{fmt}"
    assert main(["export", archived, RUN, "--robot", "weld1", "--format", fmt, "--out", str(out)]) == 0
    rows = parse_export(out.read_text(encoding="utf-8"), fmt)
    table = default_job.run.tables["weld"]
    assert [r.name for r in rows] == [r.name for r in table.rows]
    assert np.allclose([r.pose[:3, 3] for r in rows], table.corrections[:, :3], atol=0.51e-6)


def test_export_names_the_valid_robots(archived, capsys):
    assert main(["export", archived, RUN, "--robot", "nobody", "--format", "csv"]) == 1
    assert "unknown robot 'nobody'; valid choices: clean1, inspect1, weld1" in capsys.readouterr().err


def test_run_format_csv_is_the_per_point_table_and_markdown_has_pipes(default_job, capsys):
    _print_run(default_job, "csv")
    rows = list(csv.reader(io.StringIO(capsys.readouterr().out)))
    assert rows[0][:3] == ["point", "feature", "DOFs"]
    assert [r[0] for r in rows[1:]] == [p.name for p in default_job.cell.measurement.points]
    _print_run(default_job, "markdown")
    text = capsys.readouterr().out
    assert "| point " in text.replace("|   point", "| point") and "|---" in text


@pytest.mark.slow
def test_pathcorr_run_report_writes_the_page_and_csv_keeps_stdout_a_table(tmp_path, capsys, default_cell):
    from test_report_page import markers

    assert main(["run", "--no-archive", "--report", str(tmp_path / "out"), "--format", "csv"]) == 0
    out = capsys.readouterr()
    rows = list(csv.reader(io.StringIO(out.out)))
    assert rows[0][0] == "point" and len(rows) == 1 + len(default_cell.measurement.points)
    assert f"wrote {tmp_path / 'out' / 'run.html'}" in out.err
    page = (tmp_path / "out" / "run.html").read_text(encoding="utf-8")
    assert markers(page).counts["pt"] == len(default_cell.measurement.points)
