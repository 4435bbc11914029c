"""The robot-interface server: asyncio TCP and serial lines (pyserial), one session logic.

Every connection and every serial line gets its own :class:`~pathcorr.interface.session.Session`;
all share one :class:`~pathcorr.interface.hub.Hub` (one station). The transports only
move bytes and keep time: the idle timeout (the cell's ``[interface] idle_timeout_s``: a
TCP connection is closed, a serial line goes back to IDLE) and the inter-byte timeout (a
started frame whose next byte is late is dropped, ``INTER_BYTE_TIMEOUT_S``). Safe
defaults: loopback bind, the cell's packet limit, and the ``[interface] allow`` list of
peer addresses or networks (a peer outside a non-empty list is closed at once, without a
reply, and logged). The corrections after RUN_END are computed in a worker thread so the
loop keeps answering within milliseconds.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
import signal
import socket
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import serial

from pathcorr.cell.model import InterfaceConfig
from pathcorr.correction.station import Station
from pathcorr.errors import CellError
from pathcorr.interface.codec import FRAME_OVERHEAD, INTER_BYTE_TIMEOUT_S, MAX_PAYLOAD
from pathcorr.interface.hub import Done, Hub, Work
from pathcorr.interface.session import Session

log = logging.getLogger(__name__)

REOPEN_S = 1.0
"""Pause (s) before a serial device that failed or vanished is opened again."""

Network = ipaddress.IPv4Network | ipaddress.IPv6Network


def payload_limit(interface: InterfaceConfig) -> int:
    """Largest request payload (bytes) from the cell's ``max_packet_bytes`` (whole frames)."""
    return min(interface.max_packet_bytes - FRAME_OVERHEAD, MAX_PAYLOAD)


def allow_list(entries: tuple[str, ...]) -> tuple[Network, ...]:
    """The ``[interface] allow`` entries (addresses or networks, e.g. ``10.0.0.0/24``) parsed."""
    out = []
    for entry in entries:
        try:
            out.append(ipaddress.ip_network(entry, strict=False))
        except ValueError:
            raise CellError(f"[interface] allow: {entry!r} is not an IP address or network "
                            "(e.g. 192.168.10.21 or 192.168.10.0/24)") from None
    return tuple(out)


def peer_allowed(host: str, allow: tuple[Network, ...]) -> bool:
    """Whether a peer address may connect (every peer if ``allow`` is empty)."""
    if not allow:
        return True
    ip = ipaddress.ip_address(host.split("%")[0])
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return any(ip in net for net in allow)


class _Link:
    """A session on a byte transport, with its idle and inter-byte timers."""

    def __init__(self, session: Session, loop: asyncio.AbstractEventLoop, write: Callable[[bytes], None],
                 on_idle: Callable[[], None], idle_timeout: float) -> None:
        self.session = session
        self._loop = loop
        self._write = write
        self._on_idle = on_idle
        self._idle_timeout = idle_timeout
        self._seen = 0
        self._last_request = loop.time()
        self._last_byte = 0.0
        self._idle: asyncio.TimerHandle | None = loop.call_later(idle_timeout, self._idle_check)
        self._byte: asyncio.TimerHandle | None = None

    def received(self, data: bytes) -> None:
        replies = self.session.feed(data)
        if replies:
            self._write(b"".join(replies))
        now = self._loop.time()
        if self.session.requests != self._seen:
            self._seen, self._last_request = self.session.requests, now
            if self._idle is None:
                self._idle = self._loop.call_later(self._idle_timeout, self._idle_check)
        if self.session.pending:
            self._last_byte = now
            if self._byte is None:
                self._byte = self._loop.call_later(INTER_BYTE_TIMEOUT_S, self._byte_check)

    def _byte_check(self) -> None:
        self._byte = None
        if not self.session.pending:
            return
        left = self._last_byte + INTER_BYTE_TIMEOUT_S - self._loop.time()
        if left > 0:
            self._byte = self._loop.call_later(left, self._byte_check)
            return
        log.info("%s: %d byte(s) of a frame, then silence: dropped", self.session.peer, self.session.pending)
        replies = self.session.flush()
        if replies:
            self._write(b"".join(replies))

    def _idle_check(self) -> None:
        left = self._last_request + self._idle_timeout - self._loop.time()
        if left > 0:
            self._idle = self._loop.call_later(left, self._idle_check)
            return
        self._idle = None
        log.info("%s: no request for %.1f s: idle timeout", self.session.peer, self._idle_timeout)
        self._on_idle()

    def stop(self) -> None:
        for handle in (self._idle, self._byte):
            if handle is not None:
                handle.cancel()
        self._idle = self._byte = None
        self.session.end()


class _TcpConnection(asyncio.Protocol):
    def __init__(self, server: InterfaceServer) -> None:
        self.server = server
        self.transport: asyncio.Transport | None = None
        self.link: _Link | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        host, port = transport.get_extra_info("peername")[:2]
        peer = f"{host}:{port}"
        if not peer_allowed(host, self.server.allow):
            log.warning("%s: not in [interface] allow: closed", peer)
            transport.abort()
            return
        transport.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
        self.transport = transport
        self.link = _Link(self.server.new_session(peer), asyncio.get_running_loop(), transport.write,
                          transport.close, self.server.interface.idle_timeout)
        self.server.connections.add(self)
        log.info("%s: connected", peer)

    def data_received(self, data: bytes) -> None:
        if self.link is not None:
            self.link.received(data)

    def connection_lost(self, exc: Exception | None) -> None:
        if self.link is not None:
            log.info("%s: disconnected%s", self.link.session.peer, f" ({exc})" if exc else "")
            self.link.stop()
            self.server.connections.discard(self)
            self.link = None

    def pause_writing(self) -> None:
        self.transport.pause_reading()

    def resume_writing(self) -> None:
        self.transport.resume_reading()


class _SerialLine:
    """A serial device on the event loop: non-blocking pyserial reads and writes on its fd."""

    def __init__(self, server: InterfaceServer, device: str, baudrate: int) -> None:
        self.server = server
        self.device = device
        self.baudrate = baudrate
        self.port: serial.SerialBase | None = None
        self.link: _Link | None = None
        self._out = bytearray()
        self._gone: asyncio.Future | None = None
        self._loop = asyncio.get_running_loop()

    async def run(self) -> None:
        """Serve the line; reopen the device after it failed."""
        while True:
            try:
                self._open()
            except (serial.SerialException, OSError) as exc:
                log.error("serial %s: cannot open: %s", self.device, exc)
            else:
                self._gone = self._loop.create_future()
                await self._gone
            await asyncio.sleep(REOPEN_S)

    def _open(self) -> None:
        port = serial.serial_for_url(self.device, baudrate=self.baudrate, bytesize=serial.EIGHTBITS,
                                     parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE,
                                     timeout=0, write_timeout=0)
        self.port, self._out = port, bytearray()
        self.link = _Link(self.server.new_session(f"serial {self.device}"), self._loop, self._send,
                          self._idle, self.server.interface.idle_timeout)
        self._loop.add_reader(port.fileno(), self._readable)
        log.info("serial %s: open at %d baud", self.device, self.baudrate)

    def _idle(self) -> None:
        self.link.session.end()

    def _readable(self) -> None:
        try:
            data = self.port.read(self.port.in_waiting or 1)
        except (serial.SerialException, OSError) as exc:
            self.close(f"read failed: {exc}")
            return
        if data:
            self.link.received(data)

    def _send(self, data: bytes) -> None:
        self._out += data
        self._drain()

    def _drain(self) -> None:
        try:
            n = self.port.write(bytes(self._out))
        except (serial.SerialException, OSError) as exc:
            self.close(f"write failed: {exc}")
            return
        del self._out[:n]
        if self._out:
            self._loop.add_writer(self.port.fileno(), self._drain)
        else:
            self._loop.remove_writer(self.port.fileno())

    def close(self, why: str = "") -> None:
        """Stop serving the device (``why`` is logged; :meth:`run` reopens it)."""
        if self.port is None:
            return
        if why:
            log.error("serial %s: %s", self.device, why)
        self._loop.remove_reader(self.port.fileno())
        self._loop.remove_writer(self.port.fileno())
        self.link.stop()
        self.port.close()
        self.port = self.link = None
        if self._gone is not None and not self._gone.done():
            self._gone.set_result(None)


class InterfaceServer:
    """The server of one station: TCP listeners and serial lines, started on a running loop."""

    def __init__(self, station: Station, interface: InterfaceConfig) -> None:
        self.interface = interface
        self.allow = allow_list(interface.allow)
        self.hub = Hub(station, payload_limit(interface), background=self._background)
        self.connections: set[_TcpConnection] = set()
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="pathcorr-run")
        self._listeners: list[asyncio.base_events.Server] = []
        self._lines: list[tuple[_SerialLine, asyncio.Task]] = []

    def new_session(self, peer: str) -> Session:
        """The session of a new connection or serial line (a line server's serve a line)."""
        return Session(self.hub, peer)

    def _background(self, work: Work, done: Done) -> None:
        def finished(f: Future) -> None:
            if not f.cancelled():
                done(f.result() if f.exception() is None else f.exception())

        asyncio.get_running_loop().run_in_executor(self._executor, work).add_done_callback(finished)

    async def start_tcp(self, host: str, port: int) -> tuple[str, int]:
        """Listen on ``host:port`` (0 = any free port); returns the bound address."""
        listener = await asyncio.get_running_loop().create_server(
            lambda: _TcpConnection(self), host, port, reuse_address=True)
        self._listeners.append(listener)
        bound = listener.sockets[0].getsockname()
        log.info("listening on tcp %s:%d", bound[0], bound[1])
        return bound[0], bound[1]

    def start_serial(self, device: str, baudrate: int) -> None:
        """Serve the serial device ``device`` (8N1, no flow control)."""
        line = _SerialLine(self, device, baudrate)
        self._lines.append((line, asyncio.get_running_loop().create_task(line.run())))

    async def close(self) -> None:
        """Stop listening, close every connection and line, wait for a computing run."""
        for listener in self._listeners:
            listener.close()
        for conn in list(self.connections):
            conn.transport.close()
        for line, task in self._lines:
            task.cancel()
            line.close()
        await asyncio.sleep(0)
        self._executor.shutdown(wait=True)


def run_server(station: Station, interface: InterfaceConfig, host: str, port: int,
               serial_device: str = "", announce: Callable[[str], None] = print,
               make_server: Callable[[], InterfaceServer] | None = None) -> int:
    """Serve until SIGINT or SIGTERM; ``announce`` gets one line per transport once it is up.

    ``make_server``: builds the server on the running loop (default: ``InterfaceServer(station,
    interface)``; a line: :class:`pathcorr.interface.line_server.LineServer`)."""

    async def main() -> None:
        server = InterfaceServer(station, interface) if make_server is None else make_server()
        bound_host, bound_port = await server.start_tcp(host, port)
        announce(f"tcp {bound_host}:{bound_port}")
        if serial_device:
            server.start_serial(serial_device, interface.baudrate)
            announce(f"serial {serial_device} {interface.baudrate} baud")
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await stop.wait()
        log.info("stopping")
        await server.close()

    asyncio.run(main())
    return 0
