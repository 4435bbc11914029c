"""End to end over real loopback TCP, every party its own process, as on a line.

``pathcorr serve --port 0`` (the simulator as its sensor), then ``pathcorr robot-sim`` for
the measurement robot (training and one fly-by measurement run), then the three
application robots at once. Truth: what ``pathcorr run`` computes for the same cell and
seed (its job run in-process, exact float64 poses and offsets): the corrections the robots
received equal its tables to float32 wire precision; and the corrected paths are closer to
the simulator's truth than the uncorrected ones; the server archived the run by default.
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pathcorr.archive import list_runs, open_archive
from pathcorr.simulation.job import run_job

ROOT = Path(__file__).resolve().parents[1]
SEED = 5
APPS = ("weld1", "clean1", "inspect1")


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "pathcorr.cli", *args]


def start_server(log: Path) -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen(cli("serve", "--port", "0", "--seed", str(SEED)), cwd=log.parent, text=True,
                            stdout=subprocess.PIPE, stderr=log.open("w"))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.5)
        if ready:
            line = proc.stdout.readline()
            found = re.search(r"listening on tcp 127\.0\.0\.1:(\d+)", line)
            if found:
                return proc, int(found.group(1))
        if proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"the server did not come up: {log.read_text()[-2000:]}")


@pytest.fixture(scope="module")
def reference(default_cell):
    """What ``pathcorr run --seed SEED`` computes (its job, in-process)."""
    return run_job(default_cell, seed=SEED).run


@pytest.mark.slow
def test_server_and_four_robot_processes(tmp_path, default_cell, reference):
    server, port = start_server(tmp_path / "server.log")
    try:
        meas = subprocess.run(cli("robot-sim", "--robot", "meas", "--port", str(port), "--json",
                                  str(tmp_path / "meas.json")), cwd=ROOT, capture_output=True, text=True,
                              timeout=300, check=False)
        assert meas.returncode == 0, meas.stderr
        apps = [subprocess.Popen(cli("robot-sim", "--robot", r, "--port", str(port), "--seed", str(SEED),
                                     "--json", str(tmp_path / f"{r}.json")), cwd=ROOT, text=True,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE) for r in APPS]
        for proc in apps:
            out, err = proc.communicate(timeout=300)
            assert proc.returncode == 0, err
            assert "corrected" in out and "uncorrected" in out
    finally:
        server.send_signal(signal.SIGINT)
        assert server.wait(30) == 0
    report = json.loads((tmp_path / "meas.json").read_text())
    assert report["run_state"] == "READY" and report["workobject"] == "WO-0001"
    assert len(report["trainings"]) == len(default_cell.measurement.points)
    assert {p["status"] for p in report["trainings"]} <= {"OK", "ILL_POSED"}
    assert reference.tables, "the in-process run produced no correction tables"
    for robot in APPS:
        got = json.loads((tmp_path / f"{robot}.json").read_text())
        assert got["run_id"] == 1 and got["workobject"] == "WO-0001"
        for program in got["programs"]:
            table = reference.tables[program["program"]]
            assert table.robot == robot and program["frame"] == table.frame
            assert [r["point"] for r in program["rows"]] == [r.name for r in table.rows]
            assert [r["status"].lower() for r in program["rows"]] == list(table.statuses)
            c = table.corrections
            want = np.concatenate([c[:, :3] * 1e3, np.degrees(c[:, 3:])], axis=1)
            np.testing.assert_allclose([r["correction_mm_deg"] for r in program["rows"]], want, atol=2e-4)
            np.testing.assert_allclose([r["sigma_mm"] for r in program["rows"]],
                                       [r.sigma * 1e3 for r in table.rows], rtol=1e-3, atol=1e-4)
            before = np.array([r["before_mm"] for r in program["rows"]])
            after = np.array([np.nan if r["after_mm"] is None else r["after_mm"] for r in program["rows"]])
            applied = np.array([r["applied"] for r in program["rows"]])
            assert np.sqrt(np.mean(after[applied] ** 2)) < np.sqrt(np.mean(before[applied] ** 2))
    assert os.path.getsize(tmp_path / "server.log") > 0
    # The server archived the training and the run by default, under its working directory.
    (run,) = list_runs(open_archive(tmp_path / "pathcorr-archive" / f"{default_cell.name}.zarr"))
    assert run.workobject_id == "WO-0001" and run.status == "complete"
