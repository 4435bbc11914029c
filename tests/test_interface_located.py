"""The pre-locating design over the robot interface: LOCATION_REQUEST / LOCATION.

Truth: :func:`pathcorr.simulation.controller.measure_located`, the same design in process (same
cell, same seed, exact float64 poses), on the frame-rail cell (the one it is for: placements
that move the features out of the taught poses' view). The measurement robot of ``robot_sim`` measures
``WO/locate`` over real loopback TCP, fetches its LOCATION, shifts its program by it and measures
``WO``; the server's simulated world follows it (:class:`LocatingSensor`). The location, the
located run's corrections and statuses must equal the in-process ones to the wire's float32
precision. Then the error cases: NO_RUN, OUT_OF_ORDER, a failed run, an old (line-less) client.
"""

from __future__ import annotations

import dataclasses
import json
import re
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_interface_server import ServerThread

from pathcorr.cell.loader import load_cell
from pathcorr.correction.station import Station
from pathcorr.geometry import correction_to_mm_deg, pose_to_kuka
from pathcorr.interface import messages as m
from pathcorr.interface.client import RequestFailed
from pathcorr.interface.errors import ErrorCode
from pathcorr.interface.hub import Hub
from pathcorr.interface.location import location_of, shift_pose
from pathcorr.interface.session import Session
from pathcorr.simulation.controller import measure_located, train_station
from pathcorr.simulation.located_sensor import LOCATE_SUFFIX, LocatingSensor
from pathcorr.simulation.robot_sim import measurement_robot
from pathcorr.simulation.sensor_source import SimulatedSensor

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "cells" / "frame-rail-kr210.toml"
SEED = 3
WO = "WO-7"


@pytest.fixture(scope="module")
def cell():
    return load_cell(str(CELL))


@pytest.fixture(scope="module")
def in_process(cell):
    """``measure_located`` in process: (the locate run, the located run)."""
    sensor = SimulatedSensor(cell, SEED)
    station = train_station(cell, sensor)
    located = measure_located(station, sensor, WO)
    return station.runs[0], located


@pytest.fixture(scope="module")
def over_the_wire(cell):
    """The robot_sim measurement robot with ``located`` against a real TCP server: (its report,
    the LOCATION it got, every application program's CORRECTIONS, the server's station)."""
    station = Station(cell, LocatingSensor(cell, SEED))
    server = ServerThread(station, dataclasses.replace(cell.interface, idle_timeout=30.0))
    try:
        with server.client() as c:
            report = measurement_robot(c, cell, WO, located=True, wait=300.0)
            loc = c.location(WO + LOCATE_SUFFIX)
            replies = {a.name: c.corrections(a.robot, a.name, WO) for a in cell.applications}
    finally:
        server.close()
    return report, loc, replies, station


def test_location_over_the_wire_is_the_in_process_pose_correction(in_process, over_the_wire):
    locate, _ = in_process
    report, loc, _, station = over_the_wire
    assert report.run_state == "READY" and report.workobject == WO
    assert [r.workobject for r in station.runs] == [WO + LOCATE_SUFFIX, WO]
    assert loc.workobject == WO + LOCATE_SUFFIX and loc.run_id == station.runs[0].run_id
    assert loc.status == m.LocationStatus.OK and loc.reason == ""
    want = correction_to_mm_deg(locate.estimate.theta)
    np.testing.assert_allclose(loc.shift_mm_deg, want, atol=2e-4)
    sigma = correction_to_mm_deg(np.sqrt(np.diag(locate.estimate.T_cov)))
    np.testing.assert_allclose(loc.sigma_mm_deg, sigma, rtol=1e-3, atol=1e-6)
    # the shift moves a taught pose as the in-process design does: T @ T_wobj_tcp
    np.testing.assert_allclose(shift_pose(loc), locate.estimate.T, atol=1e-6)


def test_located_run_over_the_wire_equals_measure_located(in_process, over_the_wire):
    _, located = in_process
    _, _, replies, station = over_the_wire
    np.testing.assert_allclose(station.runs[1].estimate.theta, located.estimate.theta, atol=1e-6)
    # the located run measured at the shifted poses, not the taught ones
    taught = SimulatedSensor(station.cell, SEED).plan.reported
    moved = np.linalg.norm(station.runs[1].T_wobj_tcp_reported[:, :3, 3] - taught[:, :3, 3], axis=1)
    assert moved.min() > 1e-4
    np.testing.assert_allclose(station.runs[1].T_wobj_tcp_reported, located.T_wobj_tcp_reported, atol=1e-6)
    assert located.tables
    for name, table in located.tables.items():
        reply = replies[name]
        assert reply.workobject == WO and reply.frame == table.frame
        assert [r.point for r in reply.rows] == [r.name for r in table.rows]
        assert [r.status.name.lower() for r in reply.rows] == list(table.statuses)
        np.testing.assert_allclose([r.correction_mm_deg for r in reply.rows],
                                   correction_to_mm_deg(table.corrections), atol=2e-4)
        np.testing.assert_allclose([r.sigma_mm for r in reply.rows], [r.sigma * 1e3 for r in table.rows],
                                   rtol=1e-3, atol=1e-4)


class _Failing:
    """A sensor whose run profiles fail: the run's corrections FAIL (the hub's NO_RUN case)."""

    def __init__(self, sensor) -> None:
        self.sensor = sensor

    def training_profile(self, point, offset):
        return self.sensor.training_profile(point, offset)

    def run_profiles(self, triggers):
        raise RuntimeError("sensor lost")


def _session(station) -> Session:
    s = Session(Hub(station), "test")
    s.handle(m.Hello("meas"))
    return s


def test_location_errors(cell, over_the_wire):
    *_, station = over_the_wire
    fresh = Station(cell, SimulatedSensor(cell, SEED))
    s = _session(fresh)
    none = s.handle(m.LocationRequest(""))
    assert isinstance(none, m.ErrorReply) and none.code == ErrorCode.NO_RUN
    assert "no finished measurement run" in none.text
    s = _session(station)
    other = s.handle(m.LocationRequest("WO-404"))
    assert isinstance(other, m.ErrorReply) and other.code == ErrorCode.NO_RUN and "WO-404" in other.text
    latest = s.handle(m.LocationRequest(""))
    assert isinstance(latest, m.Location) and latest.workobject == WO
    assert latest.run_id == station.runs[1].run_id
    # legal in READY only: not in IDLE (no HELLO), not while measuring
    idle = Session(Hub(station), "idle").handle(m.LocationRequest(""))
    assert isinstance(idle, m.ErrorReply) and idle.code == ErrorCode.OUT_OF_ORDER
    assert s.state == m.SessionState.READY


def test_location_of_a_failed_run_is_no_run(cell):
    sensor = SimulatedSensor(cell, SEED)
    station = train_station(cell, sensor)
    station.sensor = _Failing(sensor)
    s = _session(station)
    assert isinstance(s.handle(m.Select(cell.name, "measure")), m.Ack)
    assert isinstance(s.handle(m.RunBegin("WO-F")), m.Ack)
    plan = sensor.plan
    for i, p in enumerate(cell.measurement.points):
        pose = tuple(float(v) for v in pose_to_kuka(plan.reported[i]))
        assert isinstance(s.handle(m.MeasurePoint(i + 1, p.name, pose, i + 1)), m.Ack)
    during = s.handle(m.LocationRequest(""))  # MEASURING: not legal
    assert isinstance(during, m.ErrorReply) and during.code == ErrorCode.OUT_OF_ORDER
    assert isinstance(s.handle(m.RunEnd()), m.Ack)  # computed inline: the run FAILED
    failed = s.handle(m.LocationRequest("WO-F"))
    assert isinstance(failed, m.ErrorReply) and failed.code == ErrorCode.NO_RUN
    assert "failed" in failed.text and "sensor lost" in failed.text


def test_flagged_and_refused_runs(in_process):
    locate, _ = in_process
    assert location_of(locate).status == m.LocationStatus.OK
    cons = locate.consistency
    assert cons is not None
    flagged = dataclasses.replace(locate, consistency=dataclasses.replace(
        cons, flagged=True, message="model mismatch: residual scale 3.7x the modelled noise"))
    loc = location_of(flagged)
    assert loc.status == m.LocationStatus.FLAGGED and "3.7x" in loc.reason
    np.testing.assert_allclose(loc.shift_mm_deg, correction_to_mm_deg(locate.estimate.theta))
    refused = dataclasses.replace(flagged, consistency=dataclasses.replace(cons, action="refuse"))
    loc = location_of(refused)
    assert loc.status == m.LocationStatus.UNUSABLE and loc.shift_mm_deg == (0.0,) * 6
    np.testing.assert_array_equal(shift_pose(loc), np.eye(4))
    nan = dataclasses.replace(locate, estimate=dataclasses.replace(
        locate.estimate, theta=np.full(6, np.nan)))
    assert location_of(nan).status == m.LocationStatus.UNUSABLE


def test_a_station_server_without_location_is_unknown_type():
    """An old server: LOCATION_REQUEST's type byte is not among its messages (UNKNOWN_TYPE)."""
    from pathcorr.interface.codec import FrameDecoder, encode

    old = {t: c for t, c in m.MESSAGES.items() if t != m.MsgType.LOCATION_REQUEST}
    (item,) = FrameDecoder(1024, old).feed(encode(m.LocationRequest(""), 3))
    assert item.code == ErrorCode.UNKNOWN_TYPE and item.seq == 3


def test_request_failed_names_the_request(cell):
    fresh = Station(cell, SimulatedSensor(cell, SEED))
    server = ServerThread(fresh, cell.interface)
    try:
        with server.client() as c:
            c.hello("meas")
            with pytest.raises(RequestFailed) as info:
                c.location("")
    finally:
        server.close()
    assert info.value.reply.code == ErrorCode.NO_RUN


def _port(proc: subprocess.Popen, log: Path) -> int:
    """The TCP port ``pathcorr serve --port 0`` announces."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.5)
        found = ready and re.search(r"listening on tcp 127\.0\.0\.1:(\d+)", proc.stdout.readline())
        if found:
            return int(found.group(1))
        if proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"the server did not come up: {log.read_text()[-2000:]}")


@pytest.mark.slow
def test_serve_and_robot_sim_processes_located(tmp_path, cell, in_process):
    """``pathcorr serve`` and ``pathcorr robot-sim --located`` as processes: the same run."""
    _, located = in_process
    cmd = [sys.executable, "-m", "pathcorr.cli"]
    server = subprocess.Popen([*cmd, "serve", "--cell", str(CELL), "--port", "0", "--seed", str(SEED),
                               "--no-archive"], cwd=tmp_path, text=True, stdout=subprocess.PIPE,
                              stderr=(tmp_path / "server.log").open("w"))
    try:
        port = _port(server, tmp_path / "server.log")
        out = tmp_path / "meas.json"
        meas = subprocess.run([*cmd, "robot-sim", "--cell", str(CELL), "--robot", cell.sensor.robot,
                               "--port", str(port), "--workobject", WO, "--located", "--json", str(out)],
                              cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
        assert meas.returncode == 0, meas.stderr
        app = cell.applications[0]
        got = tmp_path / "app.json"
        run = subprocess.run([*cmd, "robot-sim", "--cell", str(CELL), "--robot", app.robot,
                              "--port", str(port), "--seed", str(SEED), "--workobject", WO,
                              "--json", str(got)],
                             cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
        assert run.returncode == 0, run.stderr
    finally:
        server.terminate()
        server.wait(30)
    report = json.loads(out.read_text())
    assert report["run_state"] == "READY" and report["workobject"] == WO and report["run_id"] == 2
    program = next(p for p in json.loads(got.read_text())["programs"] if p["program"] == app.name)
    table = located.tables[app.name]
    assert [r["status"].lower() for r in program["rows"]] == list(table.statuses)
    np.testing.assert_allclose([r["correction_mm_deg"] for r in program["rows"]],
                               correction_to_mm_deg(table.corrections), atol=2e-4)


def test_a_line_server_answers_location_from_its_measurement_station():
    """Served on a line too (the measurement station's hub): NO_RUN before any run, not UNKNOWN_TYPE."""
    from pathcorr.interface.line_hub import LineHub
    from pathcorr.interface.line_session import LineSession
    from pathcorr.line.loader import load_line
    from pathcorr.simulation.line_world import LineSensor

    line = load_line()
    session = LineSession(LineHub(line, Station(line.cell, LineSensor(line, 3))), "line")
    assert isinstance(session.handle(m.Hello("weld1")), m.HelloReply)
    reply = session.handle(m.LocationRequest(""))
    assert isinstance(reply, m.ErrorReply) and reply.code == ErrorCode.NO_RUN
    assert reply.request_type == m.MsgType.LOCATION_REQUEST


def test_the_simulated_world_shifts_for_a_located_run_only(cell, in_process):
    """``WO`` after a finished ``WO/locate``: the plan of the shifted program; ``WO/locate`` itself
    and a work object without a locate run: the taught plan."""
    locate, _ = in_process
    sensor = LocatingSensor(cell, SEED)

    class _Runs:
        def finished_run(self, workobject):
            located = workobject == WO + LOCATE_SUFFIX
            return dataclasses.replace(locate, workobject=workobject) if located else None

    sensor.run_begin(WO, _Runs())
    assert sensor.location is not None
    want = shift_pose(sensor.location) @ sensor.taught_plan.reported  # the robot reports where it was
    np.testing.assert_allclose(sensor.plan.reported[:, :3, 3], want[:, :3, 3], atol=1e-5)
    assert np.abs(sensor.plan.reported[:, :3, 3] - sensor.taught_plan.reported[:, :3, 3]).max() > 1e-3
    for other in (WO + LOCATE_SUFFIX, "WO-8"):
        sensor.run_begin(other, _Runs())
        assert sensor.location is None and sensor.plan is sensor.taught_plan
