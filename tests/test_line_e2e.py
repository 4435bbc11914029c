"""A line end to end over real loopback TCP: every robot of every station its own process.

``pathcorr serve --line --port 0`` (the simulated line's sensor), the measurement robot
(``pathcorr robot-sim --line --robot meas``: training, then two work objects), and at once the
robots of every station, each a ``pathcorr robot-sim --line --station S --robot R`` process
working through the same two work-object ids: they wait for the measurement, the re-find robots
send their station's re-finds, every robot fetches its corrections there; plus an old station
client (``pathcorr robot-sim --robot weld1`` without ``--line``) that asks for the measurement
station's table as it would from a station server.

Truth: the in-process line job (:class:`pathcorr.simulation.line_job.LineJob` with the same
seed and the per-work-object world, exact float64 poses, offsets and re-find values): every
row the robots received equals its tables to float32 wire precision, every station's pose and
re-find statuses equal its estimates; and the corrected paths are closer to each station's
truth than the uncorrected ones. The server archived both work objects' records across the
stations by default, and recomputing the station visits from that archive reproduces them.
"""

from __future__ import annotations

import json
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
from pathcorr.archive.line_records import read_visits
from pathcorr.geometry import correction_to_mm_deg
from pathcorr.interface import line_messages as lm
from pathcorr.interface import messages as m
from pathcorr.interface.client import Client, RequestFailed, TcpLink
from pathcorr.interface.errors import ErrorCode
from pathcorr.line.loader import load_line
from pathcorr.recompute.line import recompute_visits
from pathcorr.simulation.line_job import LineJob

ROOT = Path(__file__).resolve().parents[1]
SEED = 3
WORKOBJECTS = ("WB-1001", "WB-1002")
ROBOTS = (("framing", "weld1"), ("respot", "weld1"), ("sealing", "clean1"), ("sealing", "inspect1"))


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "pathcorr.cli", *args]


def start_server(log: Path) -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen(cli("serve", "--line", "--port", "0", "--seed", str(SEED)),
                            cwd=log.parent, text=True, stdout=subprocess.PIPE, stderr=log.open("w"))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.5)
        if ready:
            found = re.search(r"listening on tcp 127\.0\.0\.1:(\d+)", proc.stdout.readline())
            if found:
                return proc, int(found.group(1))
        if proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"the line server did not come up: {log.read_text()[-2000:]}")


@pytest.fixture(scope="module")
def reference():
    """What the in-process line job computes for the two work objects (no wire)."""
    job = LineJob(load_line(), seed=SEED, world=True)
    return {wo: job.run(full=False, workobject=wo) for wo in WORKOBJECTS}


def _wire_values(table) -> np.ndarray:
    return np.array([correction_to_mm_deg(c) for c in table.corrections])


@pytest.mark.slow
def test_line_server_and_robot_processes(tmp_path, reference):
    server, port = start_server(tmp_path / "server.log")
    ids = ",".join(WORKOBJECTS)
    try:
        with Client(TcpLink("127.0.0.1", port), reply_timeout=2.0, retransmissions=0) as bad:
            bad.link.write(b"\x00garbage\xa5\x5a\x01")  # bytes outside any frame, then a broken header
            bad.hello("nobody")
            with pytest.raises(RequestFailed) as info:
                bad.refind_begin("respot", WORKOBJECTS[0])  # not measured yet
            assert info.value.code == ErrorCode.NOT_MEASURED
            assert bad.station("respot", WORKOBJECTS[0]).state == m.RunState.NONE
            with pytest.raises(RequestFailed):
                bad.request(lm.Refind(1, "T1", lm.RefindStatus.FOUND, (0.0, 0.0, 0.0)))  # out of order
        robots = {(st, r): subprocess.Popen(
            cli("robot-sim", "--line", "--station", st, "--robot", r, "--port", str(port), "--seed",
                str(SEED), "--workobject", ids, "--wait", "300", "--json", str(tmp_path / f"{st}-{r}.json")),
            cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for st, r in ROBOTS}
        meas = subprocess.run(cli("robot-sim", "--line", "--robot", "meas", "--port", str(port),
                                  "--workobject", ids, "--json", str(tmp_path / "meas.json")),
                              cwd=ROOT, capture_output=True, text=True, timeout=600, check=False)
        assert meas.returncode == 0, meas.stderr
        for proc in robots.values():
            _, err = proc.communicate(timeout=600)
            assert proc.returncode == 0, err
        old = subprocess.run(cli("robot-sim", "--robot", "weld1", "--port", str(port), "--workobject",
                                 WORKOBJECTS[0], "--json", str(tmp_path / "old.json")),
                             cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
        assert old.returncode == 0, old.stderr
    finally:
        server.send_signal(signal.SIGINT)
        assert server.wait(30) == 0
    line = load_line()
    measured = json.loads((tmp_path / "meas.json").read_text())
    assert [v["workobject"] for v in measured["visits"]] == list(WORKOBJECTS)
    assert [v["state"] for v in measured["visits"]] == ["READY", "READY"]
    compared = 0
    for st_name, robot in ROBOTS:
        got = json.loads((tmp_path / f"{st_name}-{robot}.json").read_text())
        assert [v["workobject"] for v in got["visits"]] == list(WORKOBJECTS)
        for visit in got["visits"]:
            assert visit["error"] == "" and visit["state"] == "READY", visit
            run = reference[visit["workobject"]]
            if st_name == "framing":
                tables = run.measurement_tables
            else:
                station = next(s for s in run.stations if s.station == st_name)
                tables = station.tables["refind"]
                est = station.estimate
                np.testing.assert_allclose(visit["pose_mm_deg"], correction_to_mm_deg(est.theta), atol=2e-4)
                sigma = correction_to_mm_deg(np.sqrt(np.diagonal(est.T_cov)))
                np.testing.assert_allclose(visit["sigma_mm_deg"], sigma, rtol=1e-3, atol=1e-5)
                want = {"ok": "FOUND", "failed": "NOT_FOUND", "outlier": "OUTLIER"}
                assert [r[1] for r in visit["refinds"]] == [want[s] for s in est.status]
                assert visit["unseen"] == ",".join(est.unobservable)
            for program in visit["programs"]:
                table = tables[program["program"]]
                assert program["program"] in line.station(st_name).programs and table.robot == robot
                assert program["frame"] == table.frame and program["workobject"] == visit["workobject"]
                assert [r["point"] for r in program["rows"]] == [r.name for r in table.rows]
                assert [r["status"].lower() for r in program["rows"]] == list(table.statuses)
                np.testing.assert_allclose([r["correction_mm_deg"] for r in program["rows"]],
                                           _wire_values(table), atol=2e-4)
                np.testing.assert_allclose([r["sigma_mm"] for r in program["rows"]],
                                           [r.sigma * 1e3 for r in table.rows], rtol=1e-3, atol=1e-4)
                applied = np.array([r["applied"] for r in program["rows"]])
                before = np.array([r["before_mm"] for r in program["rows"]])[applied]
                after = np.array([r["after_mm"] for r in program["rows"]])[applied]
                assert np.sqrt(np.mean(after**2)) < np.sqrt(np.mean(before**2)) / 2
                compared += 1
    assert compared == 2 * 4  # weld at framing and respot, clean and inspect at sealing, per work object
    # the old station client got the measurement station's table of its program, unchanged
    old_report = json.loads((tmp_path / "old.json").read_text())
    (program,) = old_report["programs"]
    table = reference[WORKOBJECTS[0]].measurement_tables["weld"]
    np.testing.assert_allclose([r["correction_mm_deg"] for r in program["rows"]], _wire_values(table),
                               atol=2e-4)
    # the archive: the two measurement runs and every station visit, recomputable
    path = tmp_path / "pathcorr-archive" / f"{line.cell.name}.zarr"
    archive = open_archive(path)
    runs = {r.workobject_id: r.run_id for r in list_runs(archive)}
    assert set(runs) == set(WORKOBJECTS)
    visits = read_visits(archive)
    assert sorted((v.workobject_id, v.station) for v in visits) == sorted(
        (wo, s.name) for wo in WORKOBJECTS for s in line.downstream)
    for v in visits:
        assert v.run_id == runs[v.workobject_id]
        station = next(s for s in reference[v.workobject_id].stations if s.station == v.station)
        tables = station.tables["refind"]
        for name, table in v.tables.items():
            np.testing.assert_allclose(table.corrections, tables[name].corrections, atol=2e-7)
    for c in recompute_visits(archive, str(path)):
        assert c.error == "" and c.status_changes == 0 and c.max_mm < 1e-6, c
