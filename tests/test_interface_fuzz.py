"""Fuzzing the server: random and mutated packets never crash it, never hang it, never go unanswered.

Truths: the protocol's rules. Every reply is a valid frame of a reply type; a well-formed
request gets exactly one reply with its sequence number (its success reply or an ERROR);
nothing that is not a frame with a readable header is answered; the hub's ownership
invariants hold; and a well-formed session still works afterwards. The bulk (>= 10,000
packets) goes through the pure session layer; a few hundred go over a real socket.
"""

from __future__ import annotations

import dataclasses
import socket

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_interface_server import ServerThread
from test_interface_session import SEED, Wire, train_directly

from pathcorr.correction.station import Station
from pathcorr.interface import messages as m
from pathcorr.interface.codec import START, FrameDecoder, decode, encode, pack_frame
from pathcorr.interface.errors import DecodeError
from pathcorr.interface.hub import Hub
from pathcorr.interface.session import Session
from pathcorr.simulation.sensor_source import SimulatedSensor

T = m.MsgType
REQUESTS = [t for t in T if t < 0x80]
_NAME = st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=32)
_F32 = st.floats(-2000.0, 2000.0, width=32)
_VEC = st.tuples(*[_F32] * 6)
_POINT = st.one_of(st.integers(0, 45), st.integers(0, 0xFFFF))


def _names(cell) -> st.SearchStrategy:
    """Names a robot would send: the cell's own (so requests get far) or any."""
    known = [cell.name, "measure", "WO-1", *(r.name for r in cell.robots),
             *(a.name for a in cell.applications), *(p.name for p in cell.measurement.points)]
    return st.one_of(st.sampled_from(known), _NAME)


def requests(cell) -> st.SearchStrategy:
    """Well-formed requests (and a few reply types, which a server must refuse)."""
    name = _names(cell)
    return st.one_of(
        st.builds(m.Hello, name), st.builds(m.Select, name, name), st.just(m.StatusRequest()),
        st.just(m.Abort()), st.builds(m.TrainBegin, _POINT, name),
        st.builds(m.MeasureAt, _VEC, _VEC, st.integers(0, 2**32 - 1)), st.just(m.TrainEnd()),
        st.builds(m.RunBegin, name), st.builds(m.MeasurePoint, _POINT, name, _VEC, st.integers(0, 99)),
        st.just(m.RunEnd()), st.builds(m.CorrectionsRequest, name, name, name, _POINT, name),
        st.builds(m.Ack, st.integers(0, 255)), st.builds(m.ErrorReply, st.sampled_from(list(m.ErrorCode)),
                                                          st.integers(0, 255), _NAME),
    )


def packets(cell) -> st.SearchStrategy:
    """One packet: a valid frame, a mutated one, or noise, as (kind, bytes)."""
    request, seq, kinds = requests(cell), st.integers(0, 0xFFFF), st.sampled_from(
        ["valid", "valid", "flip", "cut", "extend", "header", "noise"])
    byte, bit, tail = st.integers(0, 255), st.integers(0, 7), st.binary(min_size=1, max_size=40)
    payload, version = st.binary(max_size=140), st.sampled_from([1, 1, 0, 2, 255])
    noise, ends = st.binary(max_size=80), st.sampled_from([b"", START, START + b"\x01"])

    @st.composite
    def packet(draw) -> tuple[str, bytes]:
        frame = encode(draw(request), draw(seq))
        kind = draw(kinds)
        if kind == "flip":
            at = draw(st.integers(0, len(frame) - 1))
            frame = frame[:at] + bytes([frame[at] ^ (1 << draw(bit))]) + frame[at + 1:]
        elif kind == "cut":
            frame = frame[:draw(st.integers(0, len(frame) - 1))]
        elif kind == "extend":
            frame += draw(tail)
        elif kind == "header":
            frame = pack_frame(draw(byte), draw(seq), draw(payload), version=draw(version))
        elif kind == "noise":
            frame = draw(noise) + draw(ends)
        return kind, frame

    return packet()


def check_reply(data: bytes):
    """A reply frame is valid and of a reply type."""
    frame = decode(data)
    assert frame.message.TYPE >= 0x80 and frame.message.TYPE != T.ACK or frame.message.request_type < 0x80
    return frame


def check_invariants(session: Session) -> None:
    hub = session.hub
    assert session.state in set(m.SessionState)
    if session.state == m.SessionState.TRAINING:
        assert hub.training is not None and hub.training.owner is session
    if session.state == m.SessionState.MEASURING:
        assert hub.run is not None and hub.run.owner is session


@pytest.fixture(scope="module")
def hub(default_cell):
    station = Station(default_cell, SimulatedSensor(default_cell, SEED))
    train_directly(station)
    return Hub(station)


def test_ten_thousand_packets_through_the_session_layer(hub, default_cell):
    fed = []

    @settings(max_examples=110, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(batch=st.lists(packets(default_cell), min_size=92, max_size=92),
           stream=st.booleans(), cut=st.integers(1, 64), opened=st.sampled_from(["", "train", "run"]))
    def run(batch, stream, cut, opened):
        session = Session(hub, "fuzz")
        if opened:  # start inside a step, so that the random requests reach the station
            wire = Wire(session, seq=50000)
            wire.ok(m.Hello("fuzz"))
            wire.ok(m.Select(default_cell.name, "measure"))
            wire.ok(m.TrainBegin(3, "") if opened == "train" else m.RunBegin("WO-F"))
        if stream:  # everything as one byte stream, split anywhere
            data = b"".join(p for _, p in batch)
            replies = []
            for i in range(0, len(data), cut):
                replies += session.feed(data[i:i + cut])
            replies += session.flush()
            for r in replies:
                check_reply(r)
            assert len(replies) <= data.count(START)
        else:  # one packet at a time
            for kind, packet in batch:
                replies = session.feed(packet) + session.flush()
                for r in replies:
                    check_reply(r)
                assert len(replies) <= packet.count(START)
                if kind == "valid":
                    (reply,) = replies
                    request = decode(packet)
                    got = decode(reply)
                    assert got.seq == request.seq
                    assert got.message.TYPE in (T.ERROR, m.REPLY_TO.get(request.msg_type))
                check_invariants(session)
        fed.append(len(batch))
        wire = Wire(session, seq=40000)
        assert wire.ok(m.Hello("after")).TYPE == T.HELLO_REPLY
        assert wire.ok(m.StatusRequest()).state == m.SessionState.READY
        session.end()

    run()
    assert sum(fed) >= 10_000


def _valid_decoder_items(data: bytes) -> list:
    decoder = FrameDecoder()
    return [f for f in decoder.feed(data) if not isinstance(f, DecodeError)]


def test_hundreds_of_packets_over_a_socket(station_for_socket, default_cell):
    srv = ServerThread(station_for_socket, dataclasses.replace(default_cell.interface, max_packet_bytes=266))
    try:
        sock = socket.create_connection(("127.0.0.1", srv.port), timeout=5)
        fed = 0

        @settings(max_examples=12, deadline=None, database=None,
                  suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
        @given(batch=st.lists(packets(default_cell), min_size=25, max_size=25))
        def run(batch):
            nonlocal fed
            decoder = FrameDecoder()
            for k, (_, packet) in enumerate(batch):
                # the padding completes any frame the packet left open: then the sentinel is read
                sentinel = encode(m.StatusRequest(), 60000 + k)
                sock.sendall(packet + bytes(266) + sentinel)
                while True:
                    data = sock.recv(65536)
                    assert data, "the server closed the connection"
                    items = decoder.feed(data)
                    assert not [i for i in items if isinstance(i, DecodeError)]
                    for item in items:
                        assert item.message.TYPE >= 0x80
                    if any(i.seq == 60000 + k and i.message.TYPE == T.STATUS for i in items):
                        break
                fed += 1

        run()
        assert fed >= 300
        sock.close()
        sock = socket.create_connection(("127.0.0.1", srv.port), timeout=5)
        sock.sendall(encode(m.Hello("after"), 1))
        assert _valid_decoder_items(sock.recv(1000))[0].message.TYPE == T.HELLO_REPLY
        sock.close()
    finally:
        srv.close()


@pytest.fixture(scope="module")
def station_for_socket(default_cell):
    station = Station(default_cell, SimulatedSensor(default_cell, SEED))
    train_directly(station)
    return station
