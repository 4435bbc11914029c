"""The server over real transports: loopback TCP and a serial pseudo-terminal pair (pyserial).

Truths: what the session layer answers in-process (test_interface_session) must arrive the
same over a socket and a serial line; the idle and inter-byte timers are seen firing in the
server's log, in order with what the peer sees (no wall-clock figure is asserted: a deadline
only guards against a hang; timings: ``benchmarks/interface.py``); the allow-list's
rejected peer sees the connection closed without a byte.
"""

from __future__ import annotations

import asyncio
import dataclasses
import os
import select
import socket
import threading
import time

import numpy as np
import pytest
from test_interface_session import SEED, TabledStation, run_directly, train_directly

from pathcorr.errors import CellError
from pathcorr.geometry import pose_to_kuka
from pathcorr.interface import messages as m
from pathcorr.interface.client import Client, RequestFailed, SerialLink, TcpLink
from pathcorr.interface.codec import FrameDecoder, encode
from pathcorr.interface.errors import ErrorCode
from pathcorr.interface.server import InterfaceServer, allow_list, peer_allowed
from pathcorr.simulation.robot_sim import measurement_robot
from pathcorr.simulation.runs import plan_measurement
from pathcorr.simulation.sensor_source import SimulatedSensor

E = ErrorCode


class ServerThread:
    """An :class:`InterfaceServer` on its own event loop in a background thread."""

    def __init__(self, station, interface, serial_device: str = "") -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.server, self.port = self.call(self._start(station, interface, serial_device))

    async def _start(self, station, interface, serial_device):
        server = InterfaceServer(station, interface)
        _, port = await server.start_tcp("127.0.0.1", 0)
        if serial_device:
            server.start_serial(serial_device, interface.baudrate)
        return server, port

    def call(self, coro):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(30)

    def client(self, **kw) -> Client:
        return Client(TcpLink("127.0.0.1", self.port), **kw)

    def close(self) -> None:
        self.call(self.server.close())
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(10)
        self.loop.close()


def recv_frames(sock: socket.socket, n: int, timeout: float = 5.0) -> list:
    """The next ``n`` frames or rejections the server sends (fewer if it goes quiet)."""
    decoder, out = FrameDecoder(), []
    sock.settimeout(timeout)
    while len(out) < n:
        try:
            data = sock.recv(65536)
        except TimeoutError:
            break
        if not data:
            break
        out += decoder.feed(data)
    return out


@pytest.fixture(scope="module")
def station(default_cell):
    """Trained, with one finished run (WO-1)."""
    station = TabledStation(default_cell, SimulatedSensor(default_cell, SEED))
    train_directly(station)
    run_directly(station, "WO-1")
    return station


@pytest.fixture
def server(station, default_cell):
    srv = ServerThread(station, dataclasses.replace(default_cell.interface, idle_timeout=1.0))
    yield srv
    srv.close()


def test_four_robots_at_once_each_with_its_own_session(server, default_cell):
    results, errors = {}, []

    def robot(name: str, program: str) -> None:
        try:
            with server.client() as c:
                c.hello(name)
                c.select(default_cell.name, program)
                for _ in range(50):
                    status = c.status()
                    assert status.program == program and status.state == m.SessionState.READY
                results[name] = c.attempts
        except Exception as exc:  # reported below, with the robot's name
            errors.append((name, exc))

    threads = [threading.Thread(target=robot, args=(n, p)) for n, p in
               [("meas", "measure"), ("weld1", "weld"), ("clean1", "clean"), ("inspect1", "inspect")]]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert not errors and results == {"meas": 52, "weld1": 52, "clean1": 52, "inspect1": 52}


def test_corrections_of_a_finished_run_reach_every_robot_and_a_dropped_run_continues(server, default_cell):
    cell = default_cell
    plan_reported = plan_measurement(cell).reported
    with server.client() as meas:
        meas.hello("meas")
        meas.select(cell.name, "measure")
        meas.run_begin("WO-7")
        for i in range(10):
            meas.measure_point(pose_to_kuka(plan_reported[i]), i + 1, i + 1)
    deadline = time.monotonic() + 5
    while server.server.hub.run.owner is not None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert server.server.hub.run.owner is None and len(server.server.hub.run.measured) == 10
    with server.client() as meas:
        meas.hello("meas")
        meas.select(cell.name, "measure")
        meas.run_begin("WO-7")
        for i in range(10, len(plan_reported)):
            meas.measure_point(pose_to_kuka(plan_reported[i]), i + 1, i + 1)
        meas.run_end()
        assert meas.status().run_state in (m.RunState.COMPUTING, m.RunState.READY)  # in the background
        run_id = server.server.hub.latest[0]
        replies = {}
        for robot in ("weld1", "clean1", "inspect1"):
            with server.client() as c:
                c.hello(robot)
                replies[robot] = c.corrections(robot, "", "WO-7")
    run = server.server.hub.station.last_run()
    assert run.run_id == run_id and run.workobject == "WO-7"
    for robot, reply in replies.items():
        table = next(t for t in run.tables.values() if t.robot == robot)
        got = np.array([r.correction_mm_deg for r in reply.rows])
        want = np.concatenate([table.corrections[:, :3] * 1e3, np.degrees(table.corrections[:, 3:])], axis=1)
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


def test_a_peer_outside_the_allow_list_is_closed_without_a_reply(station, default_cell, caplog):
    caplog.set_level("WARNING", logger="pathcorr.interface.server")
    srv = ServerThread(station, dataclasses.replace(default_cell.interface, allow=("10.20.30.0/24",)))
    try:
        sock = socket.create_connection(("127.0.0.1", srv.port), timeout=5)
        try:
            sock.sendall(encode(m.Hello("intruder"), 1))
            assert sock.recv(100) == b""
        except ConnectionResetError:
            pass  # closed at once: a reset is as good as an orderly close
        sock.close()
    finally:
        srv.close()
    assert "not in [interface] allow: closed" in caplog.text
    nets = allow_list(("127.0.0.1", "192.168.10.0/24"))
    assert peer_allowed("127.0.0.1", nets) and peer_allowed("::ffff:192.168.10.7", nets)
    assert not peer_allowed("192.168.11.7", nets) and peer_allowed("8.8.8.8", ())
    with pytest.raises(CellError, match="not an IP address"):
        allow_list(("robot-hall-3",))


def _peer(sock: socket.socket) -> str:
    """How the server names the other end of ``sock`` in its log: ``host:port``."""
    host, port = sock.getsockname()[:2]
    return f"{host}:{port}"


def _server_log(caplog, peer: str) -> list[str]:
    """The server's log messages about ``peer`` (``host:port``), in order, without the prefix."""
    return [r.getMessage().removeprefix(f"{peer}: ") for r in caplog.records
            if r.name == "pathcorr.interface.server" and r.getMessage().startswith(f"{peer}: ")]


def test_idle_connections_time_out_and_keep_alive_keeps_them(server, caplog):
    caplog.set_level("INFO", logger="pathcorr.interface.server")
    sock = socket.create_connection(("127.0.0.1", server.port), timeout=5)  # 5 s: a hang guard
    silent = _peer(sock)
    try:
        assert sock.recv(100) == b""  # half-open or silent peer: closed by the server
    except TimeoutError:
        pytest.fail("a silent connection was still open after 5 s (idle_timeout 1 s)")
    sock.close()
    with server.client() as c:
        alive = _peer(c.link.sock)
        c.hello("weld1")
        for _ in range(8):
            time.sleep(0.25)
            assert c.status().state == m.SessionState.READY  # 2 s alive on keep-alives
    # the server logs the idle timeout before it closes (its "disconnected" may come later)
    assert _server_log(caplog, silent)[:2] == ["connected", "no request for 1.0 s: idle timeout"]
    assert _server_log(caplog, alive)[0] == "connected"
    assert not [e for e in _server_log(caplog, alive) if "idle" in e]  # kept alive


def test_a_frame_cut_short_is_answered_after_the_inter_byte_timeout(server, caplog):
    caplog.set_level("INFO", logger="pathcorr.interface.server")
    sock = socket.create_connection(("127.0.0.1", server.port), timeout=5)
    peer = _peer(sock)
    frame = encode(m.Hello("weld1"), 42)
    sock.sendall(frame[:11])
    answer = recv_frames(sock, 1)  # waits at most 5 s: a hang guard
    assert len(answer) == 1, "no answer within 5 s to a frame cut short (inter-byte timeout 0.5 s)"
    (err,) = answer
    # the answer came from the inter-byte timer, which dropped the 11 bytes
    assert _server_log(caplog, peer) == ["connected", "11 byte(s) of a frame, then silence: dropped"]
    assert err.seq == 42 and err.message.code == E.BAD_LENGTH
    sock.sendall(frame)
    (reply,) = recv_frames(sock, 1)
    assert reply.seq == 42 and reply.message.TYPE == m.MsgType.HELLO_REPLY
    sock.close()


class NullModem:
    """Two pseudo-terminal pairs joined master to master: a serial cable between two ttys."""

    def __init__(self) -> None:
        (self.m1, self.s1), (self.m2, self.s2) = os.openpty(), os.openpty()
        self.ends = os.ttyname(self.s1), os.ttyname(self.s2)
        self.running = True
        self.thread = threading.Thread(target=self._relay, daemon=True)

    def start(self) -> None:
        self.thread.start()

    def _relay(self) -> None:
        pair = {self.m1: self.m2, self.m2: self.m1}
        while self.running:
            ready, _, _ = select.select(list(pair), [], [], 0.05)
            for fd in ready:
                try:
                    os.write(pair[fd], os.read(fd, 4096))
                except OSError:
                    return

    def close(self) -> None:
        self.running = False
        self.thread.join(2)
        for fd in (self.m1, self.s1, self.m2, self.s2):
            os.close(fd)


def test_the_same_session_over_a_serial_line(station, default_cell):
    cell = default_cell
    modem = NullModem()
    srv = ServerThread(station, cell.interface, serial_device=modem.ends[0])
    try:
        link = SerialLink(modem.ends[1], cell.interface.baudrate)
        time.sleep(0.2)  # the server opens its end
        modem.start()
        with Client(link) as c:
            assert c.hello("weld1").max_payload == cell.interface.max_packet_bytes - 10
            reply = c.corrections("weld1", "", "")
            assert reply.run_id >= 1 and len(reply.rows) == len(cell.applications[0].points)
            status = c.status()
            assert status.state == m.SessionState.READY and status.run_state == m.RunState.READY
            with pytest.raises(RequestFailed, match="OUT_OF_ORDER"):
                c.run_end()
            c.link.write(b"\x00\xa5\x5a\x01")  # line noise, then a partial header
            time.sleep(0.6)
            assert c.status().state == m.SessionState.READY
    finally:
        srv.close()
        modem.close()


def test_the_measurement_robot_over_a_serial_line(default_cell):
    cell = default_cell
    station = TabledStation(cell, SimulatedSensor(cell, SEED))
    modem = NullModem()
    srv = ServerThread(station, cell.interface, serial_device=modem.ends[0])
    try:
        link = SerialLink(modem.ends[1], cell.interface.baudrate)
        time.sleep(0.2)
        modem.start()
        with Client(link) as c:
            report = measurement_robot(c, cell, "WO-serial")
        assert report.run_state == "READY" and len(report.trainings) == len(cell.measurement.points)
        assert station.last_run().workobject == "WO-serial"
    finally:
        srv.close()
        modem.close()
