"""The pure session layer: a robot's requests as bytes in, one reply frame per request out.

Truths: a Station driven directly (no wire) with the same seed gives the trainings and the
run the wire session must reproduce to float32 precision; the correction tables are built
here from the run's eq. 8 corrections and converted to mm/deg independently of the server;
the protocol's state table and error codes (docs/protocol.md).

Helpers used by the other interface tests live here too.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pathcorr.correction.station import Station
from pathcorr.correction.training import training_offsets
from pathcorr.geometry import apply_correction, correction_to_mm_deg, inverse, pose_to_kuka, rotate_correction
from pathcorr.interface import messages as m
from pathcorr.interface.client import Client, RequestFailed
from pathcorr.interface.codec import FRAME_OVERHEAD, decode, encode, pack_frame
from pathcorr.interface.errors import ErrorCode
from pathcorr.interface.hub import Hub, wire_row
from pathcorr.interface.session import Session
from pathcorr.simulation.robot_sim import measurement_robot
from pathcorr.simulation.runs import plan_measurement
from pathcorr.simulation.sensor_source import SimulatedSensor
from planner.table import CorrectionRow, CorrectionTable

SEED = 11
S, T, E = m.SessionState, m.MsgType, ErrorCode


# ---------------------------------------------------------------- helpers shared by the tests


def eq8_tables(cell, result) -> dict:
    """Correction tables of every application program from a run's eq. 8 corrections.

    A path point takes the correction of its named correction point, else of the nearest
    one on its feature; in the robot's frame axes; no correction (NaN) -> "unavailable".
    """
    wobj = result.corrections.in_wobj(np.nan_to_num(result.corrections.eq8, nan=0.0))
    found = np.all(np.isfinite(result.corrections.eq8), axis=1)
    points = cell.measurement.points
    tables = {}
    for prog in cell.applications:
        robot = cell.robot(prog.robot)
        R_frame_wobj = (np.eye(3) if robot.frame == "wobj" else
                        (inverse(robot.T_world_base) @ cell.workobject.T_world_wobj)[:3, :3])
        rows = []
        for k, pp in enumerate(prog.points):
            if pp.correction_point:
                i = cell.measurement.index(pp.correction_point)
            else:
                i = min((j for j, p in enumerate(points) if p.feature == pp.feature),
                        key=lambda j: abs(points[j].at - pp.at))
            status = "ok" if found[i] else "unavailable"
            rows.append(CorrectionRow(pp.name, k, status, rotate_correction(R_frame_wobj, wobj[i]),
                                      2e-4 + 1e-6 * k, "", 0.0))
        tables[prog.name] = CorrectionTable(prog.robot, prog.name, robot.frame, robot.vendor, tuple(rows),
                                            solve_time=0.0)
    return tables


class TabledStation(Station):
    """A real station whose finished runs carry :func:`eq8_tables`: tables of known values."""

    def run_end(self):
        result = dataclasses.replace(super().run_end(), tables={})
        result = dataclasses.replace(result, tables=eq8_tables(self.cell, result))
        self.runs[-1] = result
        return result


class SessionLink:
    """An in-process byte link from a :class:`Client` to a :class:`Session` (no sockets)."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self.inbox = b""

    def write(self, data: bytes) -> None:
        self.inbox += b"".join(self.session.feed(data))

    def read(self, timeout: float) -> bytes:
        data, self.inbox = self.inbox, b""
        return data

    def close(self) -> None:
        self.session.end()


class Wire:
    """A robot speaking frames to a session; :meth:`send` returns the one reply message."""

    def __init__(self, session: Session, seq: int = 0) -> None:
        self.session = session
        self.seq = seq

    def send(self, msg: m.Message) -> m.Message:
        self.seq = (self.seq + 1) % 0x10000
        replies = self.session.feed(encode(msg, self.seq))
        assert len(replies) == 1
        frame = decode(replies[0])
        assert frame.seq == self.seq
        return frame.message

    def ok(self, msg: m.Message) -> m.Message:
        reply = self.send(msg)
        assert reply.TYPE == m.REPLY_TO[msg.TYPE], reply
        return reply


def train_directly(station: Station) -> None:
    """Train every point of the station's cell with exact offsets, no wire."""
    for i, p in enumerate(station.cell.measurement.points):
        station.train_begin(i)
        for offset in training_offsets(p.dofs, dict(zip(p.dofs, p.steps, strict=True))):
            station.measure_at(offset)
        station.train_end()


def run_directly(station: Station, workobject: str):
    """One measurement run with the fly-by plan's reported poses, no wire."""
    plan = plan_measurement(station.cell)
    station.run_begin(workobject)
    for i, T_wobj_tcp in enumerate(plan.reported):
        station.measure_point(i, T_wobj_tcp, i + 1)
    return station.run_end()


def start_measuring(wire: Wire, cell, workobject: str) -> None:
    wire.ok(m.Hello("meas"))
    wire.ok(m.Select(cell.name, "measure"))
    wire.ok(m.RunBegin(workobject))


def measure(wire: Wire, cell, indices) -> None:
    plan = plan_measurement(cell)
    for i in indices:
        wire.ok(m.MeasurePoint(i + 1, "", tuple(pose_to_kuka(plan.reported[i])), 100 + i))


# ---------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def cell(default_cell):
    return default_cell


@pytest.fixture(scope="module")
def reference(cell):
    """A station trained and run directly: what the wire must reproduce."""
    station = TabledStation(cell, SimulatedSensor(cell, SEED))
    train_directly(station)
    return station, run_directly(station, "WO-1")


@pytest.fixture(scope="module")
def served(cell):
    """A hub whose station was trained and run through the wire by the simulated robot."""
    hub = Hub(TabledStation(cell, SimulatedSensor(cell, SEED)))
    report = measurement_robot(Client(SessionLink(Session(hub, "meas"))), cell, "WO-1")
    return hub, report


@pytest.fixture(scope="module")
def any_sensor(cell):
    """A simulated sensor for tests whose profiles need no particular random stream."""
    return SimulatedSensor(cell, SEED)


@pytest.fixture
def hub(cell, any_sensor):
    """A fresh hub over an untrained station."""
    return Hub(Station(cell, any_sensor))


@pytest.fixture
def trained_hub(cell):
    """A fresh hub over a station trained like the reference (no run yet)."""
    station = TabledStation(cell, SimulatedSensor(cell, SEED))
    train_directly(station)
    return Hub(station)


# ---------------------------------------------------------------- the measurement robot's session


def test_training_over_the_wire_equals_direct_training(served, reference):
    hub, report = served
    direct = reference[0].trainings
    for got, want, tp in zip(hub.station.trainings, direct, report.trainings, strict=True):
        assert got.dofs == want.dofs and got.rank == want.rank
        np.testing.assert_allclose(got.S, want.S, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(got.s0, want.s0, rtol=0, atol=1e-12)
        assert tp.samples == len(want.samples.offsets) == 1 + 2 * len(want.dofs)
        assert tp.rank == want.rank and tp.trained == ",".join(want.dofs)
        assert tp.status == ("ILL_POSED" if want.is_ill_posed else "OK")
        assert tp.ill_posed == ",".join(want.ill_posed_dofs)
        assert tp.rcond == pytest.approx(1 / want.condition if np.isfinite(want.condition) else 0.0, rel=1e-5)


def test_run_over_the_wire_equals_direct_run(served, reference):
    hub, report = served
    got, want = hub.station.last_run(), reference[1]
    assert (report.run_id, report.run_state, report.workobject) == (1, "READY", "WO-1")
    assert hub.latest == (1, "WO-1", m.RunState.READY)
    # the wire carries float32 mm/deg: reported poses agree to well below a micrometre
    np.testing.assert_allclose(got.T_wobj_tcp_reported[:, :3, 3], want.T_wobj_tcp_reported[:, :3, 3],
                               atol=2e-7)
    np.testing.assert_allclose(got.corrections.eq8, want.corrections.eq8, atol=2e-6, equal_nan=True)


def test_corrections_reply_is_the_table_in_mm_deg(served, cell):
    hub, _ = served
    table = hub.station.last_run().tables["clean"]
    assert table.frame == "base"
    wire = Wire(Session(hub, "clean1"))
    wire.ok(m.Hello("clean1"))
    reply = wire.ok(m.CorrectionsRequest("clean1", "", "", 0, ""))
    assert (reply.robot, reply.frame, reply.workobject, reply.run_id) == ("clean1", "base", "WO-1", 1)
    clean = next(a for a in cell.applications if a.name == "clean")
    assert [r.point for r in reply.rows] == [p.name for p in clean.points]
    for row, want in zip(reply.rows, table.rows, strict=True):
        assert row.point_no == want.index + 1 and row.status.name.lower() == want.status
        mm_deg = np.concatenate([want.correction[:3] * 1000.0, want.correction[3:] * 180.0 / np.pi])
        np.testing.assert_allclose(row.correction_mm_deg, mm_deg, rtol=1e-6, atol=1e-9)
        assert row.sigma_mm == pytest.approx(want.sigma * 1000.0, rel=1e-6)


def test_one_point_by_number_or_name_and_the_latest_or_named_run(served):
    hub, _ = served
    wire = Wire(Session(hub, "weld1"))
    wire.ok(m.Hello("weld1"))
    every = wire.ok(m.CorrectionsRequest("weld1", "weld", "WO-1", 0, "")).rows
    by_no = wire.ok(m.CorrectionsRequest("weld1", "", "", 3, "")).rows
    by_name = wire.ok(m.CorrectionsRequest("weld1", "weld", "", 0, every[2].point)).rows
    assert by_no == by_name == (every[2],)
    for req, code in [
        (m.CorrectionsRequest("weld9", "", "", 0, ""), E.UNKNOWN_ROBOT),
        (m.CorrectionsRequest("weld1", "clean", "", 0, ""), E.UNKNOWN_PROGRAM),
        (m.CorrectionsRequest("weld1", "paint", "", 0, ""), E.UNKNOWN_PROGRAM),
        (m.CorrectionsRequest("meas", "", "", 0, ""), E.UNKNOWN_PROGRAM),
        (m.CorrectionsRequest("weld1", "", "", 999, ""), E.UNKNOWN_POINT),
        (m.CorrectionsRequest("weld1", "", "", 1, every[2].point), E.UNKNOWN_POINT),
        (m.CorrectionsRequest("weld1", "", "WO-2", 0, ""), E.NO_RUN),
    ]:
        reply = wire.send(req)
        assert isinstance(reply, m.ErrorReply) and reply.code == code, (req, reply)
        assert reply.request_type == T.CORRECTIONS_REQUEST
    assert wire.session.state == S.READY


def test_rows_never_carry_wild_values():
    nan = CorrectionRow("P1", 4, "ok", np.array([0.001, 0, 0, 0, 0, 0]), float("nan"), "", 0.0)
    rejected = CorrectionRow("P2", 5, "rejected", np.full(6, 0.01), 1e-4, "translation", 2.0)
    clipped = CorrectionRow("P3", 6, "clipped", np.array([0.004, 0, 0, 0, 0, 0.01]), 1e-4, "translation", 1.5)
    assert wire_row(nan) == m.CorrectionRow(5, "P1", m.CorrectionStatus.UNAVAILABLE, (0.0,) * 6, 0.0)
    assert wire_row(rejected) == m.CorrectionRow(6, "P2", m.CorrectionStatus.REJECTED, (0.0,) * 6, 0.0)
    row = wire_row(clipped)
    assert row.status == m.CorrectionStatus.CLIPPED and row.point_no == 7
    np.testing.assert_allclose(row.correction_mm_deg, [4.0, 0, 0, 0, 0, np.degrees(0.01)])


# ---------------------------------------------------------------- bad input, the session stays usable


def test_every_bad_packet_gets_an_error_naming_it(hub, cell):
    session = Session(hub, "robot")
    wire = Wire(session)
    wire.ok(m.Hello("robot"))
    hello = encode(m.Hello("x"), 7)
    bad_crc = hello[:-1] + bytes([hello[-1] ^ 1])
    cases = [
        (bad_crc, E.BAD_CRC, "CRC"),
        (pack_frame(0x55, 7, b""), E.UNKNOWN_TYPE, "0x55"),
        (pack_frame(T.STATUS_REQUEST, 7, b"\x00"), E.BAD_LENGTH, "StatusRequest"),
        (pack_frame(T.HELLO, 7, b"\x02\x01\x02"), E.BAD_FIELD, "printable"),
        (pack_frame(T.HELLO, 7, b"\x01A", version=2), E.VERSION_MISMATCH, "version 2"),
        (pack_frame(T.HELLO, 7, b"\x00" * (hub.max_payload + 1)), E.PAYLOAD_TOO_LARGE, "exceeds"),
        (encode(m.MeasurePoint(1, "", (0.0,) * 6, 1), 7), E.OUT_OF_ORDER, "READY"),
        (encode(m.Ack(1), 7), E.OUT_OF_ORDER, "ACK"),
        (encode(m.TrainBegin(1, ""), 7), E.UNKNOWN_PROGRAM, "SELECT"),
    ]
    for data, code, word in cases:
        replies = session.feed(data)
        assert len(replies) >= 1
        reply = decode(replies[0])
        assert reply.seq == 7 and isinstance(reply.message, m.ErrorReply), data
        assert reply.message.code == code and word in reply.message.text, reply.message
        assert reply.message.request_type == data[3]
        session.flush()
        assert wire.ok(m.StatusRequest()).state == S.READY
    wire.ok(m.Select(cell.name, "measure"))
    for req in (m.TrainBegin(0, ""), m.TrainBegin(99, ""), m.TrainBegin(1, "S02"), m.TrainBegin(0, "nope")):
        reply = wire.send(req)
        assert reply.code == E.UNKNOWN_POINT and session.state == S.READY, reply
    assert wire.send(m.RunBegin("")).code == E.BAD_FIELD
    assert wire.send(m.Select("other-cell", "measure")).code == E.UNKNOWN_PROGRAM
    assert wire.send(m.Select(cell.name, "paint")).code == E.UNKNOWN_PROGRAM


def test_garbage_is_not_answered_and_a_truncated_frame_is_after_the_flush(hub):
    session = Session(hub, "robot")
    assert session.feed(b"\x00\x13garbage") == []
    frame = encode(m.Hello("robot"), 9)
    assert session.feed(frame[:12]) == [] and session.pending == 12
    (reply,) = session.flush()
    assert decode(reply).message.code == E.BAD_LENGTH and decode(reply).seq == 9
    assert session.feed(frame[:5]) == []
    assert session.flush() == []  # the header was not complete: no sequence number to answer
    (reply,) = session.feed(frame)
    assert decode(reply).message.TYPE == T.HELLO_REPLY


def test_hello_reply_states_the_payload_limit(hub):
    reply = Wire(Session(hub)).ok(m.Hello("r"))
    assert reply.max_payload == hub.max_payload == 1024 and reply.server.startswith("pathcorr")


def test_a_retransmitted_request_is_answered_again_not_executed_again(hub, cell):
    session = Session(hub, "meas")
    wire = Wire(session)
    wire.ok(m.Hello("meas"))
    wire.ok(m.Select(cell.name, "measure"))
    wire.ok(m.TrainBegin(1, ""))
    p = cell.measurement.points[0]
    for k, offset in enumerate(training_offsets(p.dofs, dict(zip(p.dofs, p.steps, strict=True)))):
        dx = rotate_correction(p.R_wobj_train, offset)
        frame = encode(m.MeasureAt(tuple(correction_to_mm_deg(dx)),
                                   tuple(pose_to_kuka(apply_correction(p.T_wobj_tcp, dx))), k), 50 + k)
        first = session.feed(frame)
        assert session.feed(frame) == first  # the same bytes again: the reply repeated
    assert hub.training.samples == 7
    wire.seq = 80
    result = wire.ok(m.TrainEnd())
    assert result.status != m.TrainStatus.FAILED and result.samples == 7  # one nominal sample only


# ---------------------------------------------------------------- runs outlive connections


def test_a_run_survives_the_disconnect_and_continues_in_a_new_session(trained_hub, cell, reference):
    first = Wire(Session(trained_hub, "meas#1"))
    start_measuring(first, cell, "WO-1")
    measure(first, cell, range(20))
    first.session.end()  # connection lost mid-run
    assert trained_hub.run.owner is None and len(trained_hub.run.measured) == 20
    second = Wire(Session(trained_hub, "meas#2"))
    second.ok(m.Hello("meas"))
    assert second.send(m.RunBegin("WO-1")).code == E.UNKNOWN_PROGRAM  # nothing selected yet
    start_measuring(second, cell, "WO-1")
    reply = second.send(m.RunEnd())
    assert reply.code == E.OUT_OF_ORDER and "R01" in reply.text and second.session.state == S.MEASURING
    second.ok(m.Hello("meas"))  # a restarted robot program: the run stays open
    start_measuring(second, cell, "WO-1")
    measure(second, cell, range(20, len(cell.measurement.points)))
    second.ok(m.RunEnd())
    run = trained_hub.station.last_run()
    np.testing.assert_allclose(run.corrections.eq8, reference[1].corrections.eq8, atol=2e-6, equal_nan=True)


def test_abort_or_another_work_object_drops_the_open_run(trained_hub, cell):
    wire = Wire(Session(trained_hub, "meas"))
    start_measuring(wire, cell, "WO-1")
    measure(wire, cell, range(5))
    wire.ok(m.Abort())
    assert trained_hub.run is None and wire.session.state == S.READY
    wire.ok(m.RunBegin("WO-1"))
    measure(wire, cell, range(3))
    wire.session.end()
    other = Wire(Session(trained_hub, "meas"))
    start_measuring(other, cell, "WO-2")
    assert trained_hub.run.workobject == "WO-2" and trained_hub.run.measured == set()


def test_a_second_session_takes_over_the_training(hub, cell):
    a, b = Wire(Session(hub, "a")), Wire(Session(hub, "b"))
    for w in (a, b):
        w.ok(m.Hello("meas"))
        w.ok(m.Select(cell.name, "measure"))
    a.ok(m.TrainBegin(1, ""))
    b.ok(m.TrainBegin(2, ""))
    assert a.session.state == S.READY and b.session.state == S.TRAINING
    assert a.send(m.MeasureAt((0.0,) * 6, (0.0,) * 6, 1)).code == E.OUT_OF_ORDER
    b.ok(m.MeasureAt((0.0,) * 6, (0.0,) * 6, 1))
    result = b.ok(m.TrainEnd())  # only the nominal sample: nothing stored
    assert result.status == m.TrainStatus.FAILED and result.point == "S02" and result.samples == 1


# ---------------------------------------------------------------- corrections computed in the background


def test_busy_while_computing_then_ready(cell, reference):
    pending = []
    station = TabledStation(cell, SimulatedSensor(cell, SEED))
    station.trainings = list(reference[0].trainings)
    hub = Hub(station, background=lambda work, done: pending.append((work, done)))
    meas, weld = Wire(Session(hub, "meas")), Wire(Session(hub, "weld1"))
    weld.ok(m.Hello("weld1"))
    assert weld.send(m.CorrectionsRequest("weld1", "", "", 0, "")).code == E.NO_RUN
    start_measuring(meas, cell, "WO-1")
    measure(meas, cell, range(len(cell.measurement.points)))
    meas.ok(m.RunEnd())
    assert weld.ok(m.StatusRequest()).run_state == m.RunState.COMPUTING
    assert weld.send(m.CorrectionsRequest("weld1", "", "", 0, "")).code == E.BUSY
    assert meas.send(m.RunBegin("WO-2")).code == E.BUSY and meas.session.state == S.READY
    work, done = pending.pop()
    done(work())
    status = weld.ok(m.StatusRequest())
    assert (status.run_id, status.workobject, status.run_state) == (1, "WO-1", m.RunState.READY)
    assert len(weld.ok(m.CorrectionsRequest("weld1", "", "", 0, "")).rows) == len(cell.applications[0].points)


def test_a_failed_run_is_no_run(trained_hub, cell):
    hub = trained_hub
    hub.background = lambda work, done: done(RuntimeError("estimation diverged"))
    meas = Wire(Session(hub, "meas"))
    start_measuring(meas, cell, "WO-1")
    measure(meas, cell, range(len(cell.measurement.points)))
    meas.ok(m.RunEnd())
    assert meas.ok(m.StatusRequest()).run_state == m.RunState.FAILED
    reply = meas.send(m.CorrectionsRequest("weld1", "", "", 0, ""))
    assert reply.code == E.NO_RUN and "diverged" in reply.text


def test_reference_client_raises_the_error_code(hub):
    client = Client(SessionLink(Session(hub, "r")))
    with pytest.raises(RequestFailed) as info:
        client.select("x", "y")
    assert info.value.code == E.OUT_OF_ORDER and "IDLE" in str(info.value)
    assert client.hello("r").max_payload == 1024 and client.attempts == 2


def test_payload_limit_leaves_room_for_the_largest_request(hub):
    largest = m.CorrectionsRequest("r" * 32, "p" * 32, "w" * 32, 65535, "n" * 32)
    assert len(encode(largest, 1)) - FRAME_OVERHEAD == 134 <= hub.max_payload
