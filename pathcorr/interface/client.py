"""The robot-side reference client: blocking, stop and wait, retransmission as the spec says.

What a robot program does (``docs/protocol.md``, "Robot-side implementation notes"): one
request at a time with a new sequence number; wait ``REPLY_TIMEOUT_S`` for the reply with
that number (other replies and undecodable bytes are discarded); send the identical frame
again after a timeout or an ERROR BAD_CRC / BAD_LENGTH, at most ``RETRANSMISSIONS`` times;
after ERROR BUSY wait ``BUSY_RETRY_S`` and ask again with a new number, for at most
``BUSY_GIVE_UP_S``. Over TCP (:class:`TcpLink`) or a serial line (:class:`SerialLink`).
"""

from __future__ import annotations

import socket
import time
from collections.abc import Sequence
from typing import Protocol

import serial

from pathcorr.errors import ProtocolError
from pathcorr.interface import line_messages as lm
from pathcorr.interface import messages as m
from pathcorr.interface.codec import (
    BUSY_RETRY_S,
    MAX_PAYLOAD,
    REPLY_TIMEOUT_S,
    RETRANSMISSIONS,
    Frame,
    FrameDecoder,
    encode,
)
from pathcorr.interface.errors import ErrorCode

BUSY_GIVE_UP_S = 10.0
"""A robot gives up after this long (s) of BUSY replies."""
_RESEND = (ErrorCode.BAD_CRC, ErrorCode.BAD_LENGTH)


class NoReply(ProtocolError):
    """No usable reply to a request after all retransmissions (``code`` 0: not a wire code)."""

    def __init__(self, message: str) -> None:
        super().__init__(message, 0)


class RequestFailed(ProtocolError):
    """The server answered a request with ERROR; ``code`` is its :class:`ErrorCode`."""

    def __init__(self, request: m.MsgType, reply: m.ErrorReply) -> None:
        super().__init__(f"{request.name}: {reply.code.name}: {reply.text}", int(reply.code))
        self.reply = reply


class Link(Protocol):
    """A byte stream to the server."""

    def write(self, data: bytes) -> None:
        """Send all of ``data``."""

    def read(self, timeout: float) -> bytes:
        """Bytes received within ``timeout`` s (b"" if none); ProtocolError if the line is gone."""

    def close(self) -> None:
        """Release the connection."""


class TcpLink:
    """A TCP connection to the server."""

    def __init__(self, host: str, port: int, connect_timeout: float = 5.0) -> None:
        try:
            self.sock = socket.create_connection((host, port), timeout=connect_timeout)
        except OSError as exc:
            raise ProtocolError(f"cannot connect to pathcorr at {host}:{port}: {exc}") from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.where = f"{host}:{port}"

    def write(self, data: bytes) -> None:
        try:
            self.sock.sendall(data)
        except OSError as exc:
            raise ProtocolError(f"sending to {self.where} failed: {exc}") from None

    def read(self, timeout: float) -> bytes:
        self.sock.settimeout(max(timeout, 1e-4))
        try:
            data = self.sock.recv(65536)
        except TimeoutError:
            return b""
        except OSError as exc:
            raise ProtocolError(f"receiving from {self.where} failed: {exc}") from None
        if not data:
            raise ProtocolError(f"connection to {self.where} closed by the server")
        return data

    def close(self) -> None:
        self.sock.close()


class SerialLink:
    """A serial line to the server (pyserial; 8N1, no flow control)."""

    def __init__(self, device: str, baudrate: int = 115200) -> None:
        try:
            self.port = serial.serial_for_url(device, baudrate=baudrate, bytesize=serial.EIGHTBITS,
                                              parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE,
                                              timeout=0.1)
        except (serial.SerialException, ValueError) as exc:
            raise ProtocolError(f"cannot open serial device {device}: {exc}") from None
        self.where = device

    def write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except serial.SerialException as exc:
            raise ProtocolError(f"writing to {self.where} failed: {exc}") from None

    def read(self, timeout: float) -> bytes:
        self.port.timeout = max(timeout, 1e-4)
        try:
            return self.port.read(max(1, self.port.in_waiting))
        except serial.SerialException as exc:
            raise ProtocolError(f"reading from {self.where} failed: {exc}") from None

    def close(self) -> None:
        self.port.close()


class Client:
    """A robot's side of one session; every request method returns the reply message.

    ERROR replies raise :class:`RequestFailed` (its ``code`` says which), silence
    :class:`NoReply`. ``attempts`` counts the frames sent (retransmissions included).
    """

    def __init__(self, link: Link, reply_timeout: float = REPLY_TIMEOUT_S,
                 retransmissions: int = RETRANSMISSIONS, busy_retry: float = BUSY_RETRY_S,
                 busy_give_up: float = BUSY_GIVE_UP_S, first_seq: int = 0) -> None:
        self.link = link
        self.reply_timeout = reply_timeout
        self.retransmissions = retransmissions
        self.busy_retry = busy_retry
        self.busy_give_up = busy_give_up
        self.seq = first_seq
        self.attempts = 0
        self._decoder = FrameDecoder(MAX_PAYLOAD)
        self._frames: list[Frame] = []

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.link.close()

    def request(self, msg: m.Message) -> m.Message:
        """Send ``msg``, wait for its reply (retransmitting, retrying after BUSY) and return it."""
        give_up = time.monotonic() + self.busy_give_up
        while True:
            reply = self._exchange(msg)
            if not (isinstance(reply, m.ErrorReply) and reply.code == ErrorCode.BUSY
                    and time.monotonic() + self.busy_retry < give_up):
                break
            time.sleep(self.busy_retry)
        if isinstance(reply, m.ErrorReply):
            raise RequestFailed(msg.TYPE, reply)
        if reply.TYPE != m.REPLY_TO[msg.TYPE]:
            raise ProtocolError(f"{msg.TYPE.name}: got {reply.TYPE.name}, expected "
                                f"{m.REPLY_TO[msg.TYPE].name}", int(ErrorCode.OUT_OF_ORDER))
        return reply

    def _exchange(self, msg: m.Message) -> m.Message:
        self.seq = (self.seq + 1) % 0x10000
        frame = encode(msg, self.seq)
        last = "no reply"
        for _ in range(1 + self.retransmissions):
            self.link.write(frame)
            self.attempts += 1
            reply = self._reply(self.seq, time.monotonic() + self.reply_timeout)
            if reply is None:
                last = f"no reply within {self.reply_timeout} s"
            elif isinstance(reply, m.ErrorReply) and reply.code in _RESEND:
                last = f"{reply.code.name}: {reply.text}"
            else:
                return reply
        raise NoReply(f"{msg.TYPE.name} seq {self.seq}: {last}, after {1 + self.retransmissions} attempts")

    def _reply(self, seq: int, deadline: float) -> m.Message | None:
        while True:
            while self._frames:
                frame = self._frames.pop(0)
                if frame.seq == seq:
                    return frame.message
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            data = self.link.read(left)
            self._frames += [f for f in self._decoder.feed(data) if isinstance(f, Frame)]

    # ------------------------------------------------------------ the requests
    def hello(self, client: str) -> m.HelloReply:
        return self.request(m.Hello(client))

    def select(self, cell: str, program: str) -> m.Ack:
        return self.request(m.Select(cell, program))

    def status(self) -> m.Status:
        return self.request(m.StatusRequest())

    def abort(self) -> m.Ack:
        return self.request(m.Abort())

    def train_begin(self, point_no: int = 0, point: str = "", config: str = "") -> m.Ack:
        return self.request(m.TrainBegin(point_no, point, config))

    def measure_at(self, offset_mm_deg: Sequence[float], pose_mm_deg: Sequence[float],
                   trigger: int) -> m.Ack:
        return self.request(m.MeasureAt(tuple(map(float, offset_mm_deg)),
                                        tuple(map(float, pose_mm_deg)), trigger))

    def train_end(self) -> m.TrainResult:
        return self.request(m.TrainEnd())

    def run_begin(self, workobject: str) -> m.Ack:
        return self.request(m.RunBegin(workobject))

    def measure_point(self, pose_mm_deg: Sequence[float], trigger: int, point_no: int = 0,
                      point: str = "", config: str = "") -> m.Ack:
        return self.request(m.MeasurePoint(point_no, point, tuple(map(float, pose_mm_deg)), trigger, config))

    def run_end(self) -> m.Ack:
        return self.request(m.RunEnd())

    def corrections(self, robot: str, program: str = "", workobject: str = "", point_no: int = 0,
                    point: str = "") -> m.Corrections:
        return self.request(m.CorrectionsRequest(robot, program, workobject, point_no, point))

    def location(self, workobject: str = "") -> m.Location:
        """LOCATION of the run of ``workobject`` ("" = the latest run)."""
        return self.request(m.LocationRequest(workobject))

    # ------------------------------------------------------------ the line's requests
    def refind_begin(self, station: str, workobject: str) -> m.Ack:
        return self.request(lm.RefindBegin(station, workobject))

    def refind(self, point_mm: Sequence[float] | None, refind_no: int = 0, refind: str = "") -> m.Ack:
        """One re-find: the feature point found (mm, work-object frame), or None: not found."""
        if point_mm is None:
            return self.request(lm.Refind(refind_no, refind, lm.RefindStatus.NOT_FOUND, (0.0, 0.0, 0.0)))
        return self.request(lm.Refind(refind_no, refind, lm.RefindStatus.FOUND, tuple(map(float, point_mm))))

    def refind_end(self) -> m.Ack:
        return self.request(lm.RefindEnd())

    def station(self, station: str, workobject: str = "") -> lm.Station:
        return self.request(lm.StationRequest(station, workobject))
