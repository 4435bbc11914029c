"""The robot-side reference client over a damaged line: retransmission as docs/protocol.md says.

Truth: the spec's robot-side algorithm. A real session serves the requests behind a TCP
peer that damages frames on a script (drops, bit flips, stale replies, a BUSY), and the
test checks what the client did, in order: the frames it sent, the reply timeouts it ran
out, the waits it asked for. No wall-clock figure is asserted (timings:
``benchmarks/interface.py``).
"""

from __future__ import annotations

import socket
import threading
import time

import pytest

import pathcorr.interface.client as client_module
from pathcorr.correction.station import Station
from pathcorr.interface import messages as m
from pathcorr.interface.client import Client, NoReply, RequestFailed, TcpLink
from pathcorr.interface.codec import HEADER_SIZE, decode, encode
from pathcorr.interface.errors import ErrorCode
from pathcorr.interface.hub import Hub
from pathcorr.interface.session import Session
from pathcorr.simulation.sensor_source import SimulatedSensor


def flip(frame: bytes, at: int) -> bytes:
    return frame[:at] + bytes([frame[at] ^ 0x10]) + frame[at + 1:]


class DamagingPeer:
    """A TCP peer serving a real :class:`Session`, damaging frames as ``script`` says.

    One action per request frame received: ``ok``, ``drop-request``, ``corrupt-request``,
    ``drop-reply``, ``corrupt-reply``, ``stale`` (the previous reply first), ``busy`` (ERROR
    BUSY instead of serving). ``received`` keeps every request frame as it arrived.
    """

    def __init__(self, hub: Hub, script: list[str]) -> None:
        self.session = Session(hub, "peer")
        self.script = list(script)
        self.received: list[bytes] = []
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _read(self, conn: socket.socket, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = conn.recv(n - len(data))
            if not chunk:
                raise EOFError
            data += chunk
        return data

    def _serve(self) -> None:
        conn, _ = self.listener.accept()
        previous = b""
        with conn:
            while True:
                try:
                    head = self._read(conn, HEADER_SIZE)
                    frame = head + self._read(conn, int.from_bytes(head[6:8], "big") + 2)
                except (EOFError, OSError):
                    return
                self.received.append(frame)
                action = self.script.pop(0) if self.script else "ok"
                if action == "drop-request":
                    continue
                if action == "busy":
                    seq = int.from_bytes(frame[4:6], "big")
                    conn.sendall(encode(m.ErrorReply(ErrorCode.BUSY, frame[3], "computing"), seq))
                    continue
                (reply,) = self.session.feed(flip(frame, len(frame) - 1) if action == "corrupt-request"
                                             else frame)
                if action == "stale":
                    conn.sendall(previous)
                if action == "corrupt-reply":
                    conn.sendall(flip(reply, HEADER_SIZE))
                elif action != "drop-reply":
                    conn.sendall(reply)
                previous = reply


class RecordingLink:
    """A real :class:`TcpLink` that logs, in order, what the client does with it.

    ``events``: ``"sent"`` per frame written, ``"received"`` per read that returned bytes,
    ``"timeout"`` per read that returned none (the client's reply timeout ran out), and
    ``("wait", s)`` per pause the client asked for (recorded by :func:`record_waits`).
    """

    def __init__(self, port: int) -> None:
        self.link = TcpLink("127.0.0.1", port)
        self.events: list = []

    def write(self, data: bytes) -> None:
        self.events.append("sent")
        self.link.write(data)

    def read(self, timeout: float) -> bytes:
        data = self.link.read(timeout)
        self.events.append("received" if data else "timeout")
        return data

    def close(self) -> None:
        self.link.close()

    def story(self) -> list:
        """``events`` with repeats of ``"received"`` / ``"timeout"`` merged (a reply may come
        in pieces; a socket timeout may end a moment early and be waited out again)."""
        out: list = []
        for event in self.events:
            if not (out and event == out[-1] and event in ("received", "timeout")):
                out.append(event)
        return out


@pytest.fixture
def record_waits(monkeypatch):
    """Log every pause the client asks for into the link's events (and still take it)."""
    links: list[RecordingLink] = []
    real_sleep = time.sleep

    def sleep(seconds: float) -> None:
        for link in links:
            link.events.append(("wait", seconds))
        real_sleep(seconds)

    monkeypatch.setattr(client_module.time, "sleep", sleep)
    return links


@pytest.fixture(scope="module")
def hub(default_cell):
    return Hub(Station(default_cell, SimulatedSensor(default_cell, 3)))


REPLY_TIMEOUT = 0.3
"""The client's reply timeout here (s): long enough that a loaded machine answers in time."""


def client_for(peer: DamagingPeer, **kw) -> Client:
    kw = {"reply_timeout": REPLY_TIMEOUT, "busy_retry": 0.05, **kw}
    return Client(RecordingLink(peer.port), **kw)


def test_lost_and_damaged_frames_are_sent_again_with_the_same_sequence_number(hub):
    peer = DamagingPeer(hub, ["drop-request", "drop-reply", "corrupt-request", "ok", "corrupt-reply", "ok"])
    with client_for(peer) as c:
        assert c.hello("weld1").TYPE == m.MsgType.HELLO_REPLY
        assert c.attempts == 4 and len(set(peer.received)) == 1  # the identical frame each time
        # two reply timeouts (request lost, reply lost), then the BAD_CRC answer to the
        # corrupted request is sent again at once, without waiting out a timeout
        assert c.link.story() == ["sent", "timeout", "sent", "timeout",
                                  "sent", "received", "sent", "received"]
        # the retransmission after the lost reply was answered from the repeat cache
        assert peer.session.requests == 2 and peer.session.state == m.SessionState.READY
        c.link.events.clear()
        assert c.status().state == m.SessionState.READY and c.attempts == 6
        # a reply damaged on the way is discarded: the client waits out its timeout, sends again
        assert c.link.story() == ["sent", "received", "timeout", "sent", "received"]


def test_a_stale_reply_is_discarded(hub):
    peer = DamagingPeer(hub, ["ok", "stale"])
    with client_for(peer) as c:
        c.hello("weld1")
        status = c.status()  # the stale HELLO_REPLY (seq 1) arrives first
    assert status.TYPE == m.MsgType.STATUS and c.attempts == 2


def test_busy_is_asked_again_with_a_new_sequence_number(hub, record_waits):
    peer = DamagingPeer(hub, ["ok", "busy", "busy", "ok"])
    with client_for(peer) as c:
        record_waits.append(c.link)
        c.hello("weld1")
        c.link.events.clear()
        assert c.status().state == m.SessionState.READY
        # after each BUSY the client waits busy_retry, then asks again (no reply timeout)
        assert c.link.story() == ["sent", "received", ("wait", 0.05), "sent", "received", ("wait", 0.05),
                                  "sent", "received"]
    seqs = [decode(f).seq for f in peer.received]
    assert seqs == [1, 2, 3, 4]


def test_silence_faults_after_the_retransmissions_and_errors_raise(hub):
    peer = DamagingPeer(hub, ["ok"] + ["drop-request"] * 4)
    with client_for(peer) as c:
        c.hello("weld1")
        c.link.events.clear()
        with pytest.raises(NoReply, match="4 attempts"):
            c.status()
        assert c.attempts == 5
        assert c.link.story() == ["sent", "timeout"] * 4
        with pytest.raises(RequestFailed) as info:
            c.train_end()
        assert info.value.code == ErrorCode.OUT_OF_ORDER
        assert info.value.reply.request_type == m.MsgType.TRAIN_END


def test_busy_gives_up_after_its_time(hub, record_waits):
    peer = DamagingPeer(hub, ["ok"] + ["busy"] * 100)
    with client_for(peer, busy_give_up=0.3) as c:
        record_waits.append(c.link)
        c.hello("weld1")
        c.link.events.clear()
        with pytest.raises(RequestFailed) as info:
            c.status()
    assert info.value.code == ErrorCode.BUSY
    waits = [e[1] for e in c.link.events if isinstance(e, tuple)]
    asks = c.link.events.count("sent")
    # a wait between two asks and none after the last; it never waits past its give-up time
    assert asks >= 2 and waits == [0.05] * (asks - 1) and sum(waits) < 0.3
    assert "timeout" not in c.link.events and len(set(peer.received[1:])) == asks  # new numbers
