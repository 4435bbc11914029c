"""The page of one run (issue 19, item 1): what it shows, and that a real browser renders it.

Truths: the run itself (its points, their flags from the pipeline, the tables' rows that need
attention per :mod:`planner.outcome`), counted in the page's SVG; headless Chromium (Debian's
``chromium``) for the rendering: no console message, the markers in the rendered DOM, coloured
pixels in the screenshot. A page with a ``console.error`` shows that the check can fail.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from pathcorr.errors import KinematicsError
from pathcorr.report.files import write_run_page
from pathcorr.report.page import run_page
from pathcorr.report.sources import archived_flags, view_of_job
from pathcorr.report.view import view_of_run
from pathcorr.simulation.controller import train_station
from pathcorr.simulation.montecarlo import CorruptedSensor
from pathcorr.simulation.sensor_source import SimulatedSensor

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FAILED = 12


class Markers(HTMLParser):
    """Counts the SVG elements of each class inside the element with id ``within``."""

    def __init__(self, within: str) -> None:
        super().__init__()
        self.within, self.depth, self.counts, self.ids = within, 0, {}, set()
        self.flagged: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if a.get("id"):
            self.ids.add(a["id"])
        if self.depth:
            self.depth += 1
        elif a.get("id") == self.within:
            self.depth = 1
        if self.depth:
            cls = a.get("class", "")
            self.counts[cls] = self.counts.get(cls, 0) + 1
            if cls == "flag":
                self.flagged.append(a["data-point"])

    def handle_startendtag(self, tag, attrs):
        self.handle_starttag(tag, attrs)
        if self.depth:
            self.depth -= 1

    def handle_endtag(self, tag):
        if self.depth:
            self.depth -= 1


def markers(html: str, within: str = "view3d") -> Markers:
    m = Markers(within)
    m.feed(html)
    return m


@pytest.fixture(scope="module")
def flagged_view(default_cell):
    """A run of the default cell whose point 12 was not reached and with 10 % gross outliers."""
    cell = default_cell
    sensor = SimulatedSensor(cell, 5)
    station = train_station(cell, sensor)
    station.sensor = CorruptedSensor(sensor, np.random.default_rng(4), outliers=0.1)
    station.run_begin("WO-flags")
    for i, T in enumerate(sensor.plan.reported):
        if i == FAILED:
            station.point_failed(i, KinematicsError("robot 'meas': IK did not converge"))
        else:
            station.measure_point(i, T, trigger=i + 1)
    run = station.run_end()
    est = run.estimate
    flags = archived_flags(run.corrections, est.outlier, station.trainings)
    condition = np.array([t.condition for t in station.trainings])
    return view_of_run("flagged run", cell, est.corrections, est.cov, est.theta, est.T_cov, run.tables,
                       condition, flags, run.consistency.summary() if run.consistency else None)


def test_the_page_marks_every_flagged_point_and_row_and_links_each_point(flagged_view):
    view = flagged_view
    html = run_page(view)
    m = markers(html)
    flagged = [n for n, r in zip(view.point_names, view.reasons, strict=True) if r]
    assert view.point_names[FAILED] in flagged and len(flagged) >= 2  # the failed point and outliers
    assert any("outlier" in r for r in view.reasons)
    assert m.counts["pt"] == len(view.point_names) and m.counts["arrow"] == len(view.point_names)
    assert sorted(m.flagged) == sorted(flagged)
    rows = sum(len(pv.table.rows) for pv in view.programs)
    assert m.counts["row"] == rows
    assert m.counts.get("rowmark", 0) == sum(bool(w) for pv in view.programs for w in pv.reasons)
    assert all(f"pt-{n}" in m.ids for n in view.point_names)
    assert set(re.findall(r'href="#pt-([^"]+)"', html)) == set(view.point_names)
    attention = html[html.index('id="attention"'):html.index("<h2>Application programs")]
    assert all(f">{n}</a>" in attention for n in flagged)
    assert "not reached" in attention or "IK did not converge" in attention


def test_the_default_runs_page_marks_exactly_the_jobs_flagged_points_and_counts_passes(default_job):
    view = view_of_job(default_job)
    html = run_page(view)
    m = markers(html)
    want = sum(bool(default_job.flags(i)) for i in range(len(view.point_names)))
    assert len(m.flagged) == want
    assert m.counts["pt"] == len(default_job.cell.measurement.points)
    for pv in view.programs:
        fails = int((~pv.passed).sum())
        assert (f"{len(pv.passed) - fails} of {len(pv.passed)} pass") in html


def _chromium(url: str, tmp: Path, *extra: str) -> subprocess.CompletedProcess:
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp / 'profile'}", "--enable-logging=stderr", "--v=0",
             "--window-size=1300,1000"]
    return subprocess.run([CHROMIUM, *flags, *extra, url], capture_output=True, text=True, timeout=120,
                          check=False)


def _console(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ":CONSOLE" in ln or "Uncaught" in ln]


def _check_in_browser(html_path: Path, tmp: Path, n_points: int) -> None:
    url = html_path.resolve().as_uri()
    shot = tmp / f"{html_path.stem}.png"
    r = _chromium(url, tmp, f"--screenshot={shot}")
    assert r.returncode == 0, r.stderr[-2000:]
    assert not _console(r.stderr), _console(r.stderr)
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    spread = img.max(axis=2) - img.min(axis=2)
    assert int((spread > 60).sum()) > 20 * n_points  # coloured markers and arrows were painted
    dom = _chromium(url, tmp, "--dump-dom")
    assert dom.returncode == 0 and not _console(dom.stderr)
    assert markers(dom.stdout).counts.get("pt", 0) == n_points


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium installed (Debian: apt-get install chromium)")
def test_the_pages_render_in_headless_chromium_without_console_messages(tmp_path, default_job, flagged_view):
    page = write_run_page(view_of_job(default_job), tmp_path / "out", "run")
    _check_in_browser(page, tmp_path, len(default_job.cell.measurement.points))
    page = write_run_page(flagged_view, tmp_path / "out", "flagged")
    _check_in_browser(page, tmp_path, len(flagged_view.point_names))
    bad = tmp_path / "bad.html"
    bad.write_text("<html><body><script>console.error('broken')</script></body></html>", encoding="utf-8")
    assert _console(_chromium(bad.resolve().as_uri(), tmp_path, "--dump-dom").stderr)  # the check can fail
