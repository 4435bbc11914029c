"""The line extension of the protocol on the pure session layer (no sockets, no training).

Truths: the station server's own replies (an old client's requests get byte for byte the same
replies from a line server), the protocol's documented codes and texts (docs/protocol.md,
"Lines"), and a measurement run that really fails (every point's training failed: the
correction model has no trained point).
"""

from __future__ import annotations

import pytest

from pathcorr.correction.station import Station
from pathcorr.interface import line_messages as lm
from pathcorr.interface import messages as m
from pathcorr.interface.codec import decode, encode, pack_frame
from pathcorr.interface.errors import ErrorCode
from pathcorr.interface.hub import Hub
from pathcorr.interface.line_hub import LineHub
from pathcorr.interface.line_session import LineSession
from pathcorr.interface.session import Session
from pathcorr.line.loader import load_line
from pathcorr.simulation.line_world import LineSensor

E, S = ErrorCode, m.SessionState


class Wire:
    """A robot speaking frames to a session; :meth:`send` returns the one reply message."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self.seq = 0

    def raw(self, msg: m.Message) -> bytes:
        self.seq += 1
        (reply,) = self.session.feed(encode(msg, self.seq))
        return reply

    def send(self, msg: m.Message) -> m.Message:
        frame = decode(self.raw(msg))
        assert frame.seq == self.seq
        return frame.message

    def error(self, msg: m.Message, code: ErrorCode) -> str:
        reply = self.send(msg)
        assert isinstance(reply, m.ErrorReply) and reply.code == code, reply
        assert reply.request_type == msg.TYPE
        return reply.text


@pytest.fixture(scope="module")
def line():
    return load_line()


@pytest.fixture(scope="module")
def station(line):
    """The measurement station with every point's training failed: its runs fail."""
    st = Station(line.cell, LineSensor(line, 3))
    for i in range(len(line.cell.measurement.points)):
        st.training_failed(i, "no sensor in this test")
    return st


@pytest.fixture()
def hub(line, station):
    return LineHub(line, station)


def test_a_station_server_refuses_line_messages_and_keeps_serving(line, station):
    wire = Wire(Session(Hub(station)))
    wire.send(m.Hello("weld1"))
    for msg in (lm.RefindBegin("respot", "WB-1"), lm.Refind(1, "T1", lm.RefindStatus.FOUND, (1.0, 2.0, 3.0)),
                lm.RefindEnd(), lm.StationRequest("respot", "")):
        text = wire.error(msg, E.UNKNOWN_TYPE)
        assert text == f"{msg.TYPE.name} (0x{msg.TYPE:02X}) is a line message; this server serves one station"
    assert wire.send(m.StatusRequest()).state == S.READY


def test_old_clients_get_the_station_servers_replies(line, station, hub):
    """A station robot's requests get byte for byte the station server's replies, refusals the
    same codes (their texts may name the line's stations)."""
    cell = line.cell
    requests = [m.StatusRequest(), m.Hello("kr16-meas"), m.Select(cell.name, "measure"), m.StatusRequest(),
                m.TrainBegin(1, cell.measurement.points[0].name), m.Abort(), m.Select(cell.name, "nope"),
                m.MeasurePoint(1, "S01", (0.0,) * 6, 1), m.Hello("weld1"),
                m.CorrectionsRequest("weld1", "", "", 0, ""),
                m.CorrectionsRequest("weld1", "weld", "W7", 0, ""),
                m.CorrectionsRequest("nobody", "", "", 0, ""), m.RunEnd()]
    station_wire, line_wire = Wire(Session(Hub(station))), Wire(LineSession(hub))
    for msg in requests:
        got, want = line_wire.raw(msg), station_wire.raw(msg)
        if decode(want).msg_type == m.MsgType.ERROR:
            assert decode(got).message.code == decode(want).message.code, msg
        else:
            assert got == want, msg


def test_never_measured_unknown_station_and_out_of_order(hub):
    wire = Wire(LineSession(hub))
    wire.send(m.Hello("weld1"))
    # the documented example text (docs/protocol.md, "ERROR NOT_MEASURED")
    assert wire.error(lm.RefindBegin("respot", "WBX-000999"), E.NOT_MEASURED) == \
        "REFIND_BEGIN: WBX-000999: never measured here (or forgotten)"
    assert "valid choices: framing, respot, sealing" in wire.error(lm.RefindBegin("paint", "W1"),
                                                                    E.UNKNOWN_STATION)
    assert "measures, it has no re-finds" in wire.error(lm.RefindBegin("framing", "W1"), E.UNKNOWN_STATION)
    assert "must not be empty" in wire.error(lm.RefindBegin("respot", ""), E.BAD_FIELD)
    assert "not legal in state READY" in wire.error(lm.Refind(1, "T1", lm.RefindStatus.FOUND, (0.0,) * 3),
                                                     E.OUT_OF_ORDER)
    assert "not legal in state READY" in wire.error(lm.RefindEnd(), E.OUT_OF_ORDER)
    for name in ("framing", "respot"):
        reply = wire.send(lm.StationRequest(name, "WBX-000999"))
        assert (reply.state, reply.run_id, reply.refinds) == (m.RunState.NONE, 0, ())
    assert wire.send(m.StatusRequest()).state == S.READY


def test_a_session_belongs_to_one_station_and_programs_stay_at_theirs(hub):
    wire = Wire(LineSession(hub))
    wire.send(m.Hello("clean1"))
    # clean runs at sealing: the measurement station's table of it would be wrong by the placement
    text = wire.error(m.CorrectionsRequest("clean1", "clean", "", 0, ""), E.UNKNOWN_ROBOT)
    assert text.startswith("at framing: ") and "it works at sealing" in text
    assert "cell or station" in wire.error(m.Select("paint", "clean"), E.UNKNOWN_PROGRAM)
    assert "at sealing" in wire.error(m.Select("sealing", "weld"), E.UNKNOWN_PROGRAM)
    assert wire.send(m.Select("sealing", "clean")) == m.Ack(m.MsgType.SELECT)
    assert wire.send(m.StatusRequest()).cell == "sealing"
    assert "nothing re-found at sealing yet" in wire.error(m.CorrectionsRequest("clean1", "clean", "", 0, ""),
                                                           E.NO_RUN)
    assert "at sealing" in wire.error(m.CorrectionsRequest("weld1", "", "", 0, ""), E.UNKNOWN_ROBOT)
    assert "measure" not in hub.line.station("sealing").programs
    assert wire.error(m.RunBegin("W1"), E.UNKNOWN_PROGRAM).startswith("RUN_BEGIN needs SELECT")


def test_a_failed_measurement_is_not_measured_down_the_line(line, hub):
    meas, robot = Wire(LineSession(hub)), Wire(LineSession(hub))
    meas.send(m.Hello("meas"))
    meas.send(m.Select(line.cell.name, "measure"))
    assert meas.send(m.RunBegin("WB-7")) == m.Ack(m.MsgType.RUN_BEGIN)
    assert meas.send(m.RunEnd()) == m.Ack(m.MsgType.RUN_END)  # computed inline here: it fails
    assert meas.send(m.StatusRequest()).run_state == m.RunState.FAILED
    robot.send(m.Hello("weld1"))
    assert robot.error(lm.RefindBegin("respot", "WB-7"), E.NOT_MEASURED) == \
        "REFIND_BEGIN: WB-7: its measurement run 1 failed"
    robot.send(m.Select("respot", "weld"))
    assert "run 1 failed" in robot.error(m.CorrectionsRequest("weld1", "weld", "WB-7", 0, ""), E.NOT_MEASURED)
    first = robot.send(lm.StationRequest("framing", "WB-7"))
    assert (first.state, first.run_id, first.reason) == (m.RunState.FAILED, 1, "its measurement run 1 failed")
    there = robot.send(lm.StationRequest("respot", "WB-7"))
    assert there.state == m.RunState.FAILED and "not measured" in there.reason


def test_the_line_server_keeps_serving_after_bad_input(hub):
    session = LineSession(hub)
    wire = Wire(session)
    wire.send(m.Hello("weld1"))
    garbage = b"\x00\xffnot a frame\xa5"
    assert session.feed(garbage) == []
    bad = bytearray(encode(lm.RefindBegin("respot", "W1"), 40))
    bad[-1] ^= 0x01
    (reply,) = session.feed(bytes(bad))
    assert decode(reply).message.code == E.BAD_CRC
    (reply,) = session.feed(pack_frame(m.MsgType.REFIND, 41, b"\x00\x01\x02T1\x07" + b"\x00" * 12))
    assert decode(reply).message.code == E.BAD_FIELD  # status 7 is no RefindStatus
    (reply,) = session.feed(pack_frame(0x44, 42, b""))
    assert decode(reply).message.code == E.UNKNOWN_TYPE
    assert wire.send(lm.StationRequest("respot", "")).state == m.RunState.NONE
