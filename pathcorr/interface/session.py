"""Robot sessions of the interface server: bytes in, reply bytes out, no I/O.

A :class:`Session` is one robot's session (a TCP connection, or a serial line): it decodes
the byte stream (:class:`~pathcorr.interface.codec.FrameDecoder`), answers every request
with exactly one reply, keeps the session's state machine (``docs/protocol.md``) and
replays its last reply for a retransmitted request. All sessions of a server share one
:class:`~pathcorr.interface.hub.Hub` (the station, the open training and run, and the
conversion between the wire's mm/deg and the station's m/rad).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from typing import ClassVar

from pathcorr.errors import PathcorrError, ProtocolError, StationError, unknown_choice
from pathcorr.interface import messages as m
from pathcorr.interface.codec import Frame, FrameDecoder, encode, error_reply
from pathcorr.interface.errors import DecodeError, ErrorCode
from pathcorr.interface.hub import MEASURE_PROGRAM, SERVER_NAME, Hub, refusal, refuse, resolve_point
from pathcorr.interface.location import location_reply
from pathcorr.kinematics.configuration import WIRE_FORM, Configuration

log = logging.getLogger(__name__)

class Session:
    """One robot's session: :meth:`feed` it received bytes, send what it returns.

    ``peer`` names the other end in the log. :attr:`requests` counts decoded frames (the
    transport's idle timeout restarts on each); :attr:`pending` says a frame is half in
    (the transport calls :meth:`flush` after the inter-byte timeout).
    """

    messages: ClassVar[Mapping[int, type]] = m.MESSAGES
    """The message types this session decodes (others are UNKNOWN_TYPE): a station's."""
    handlers: ClassVar[Mapping[m.MsgType, Callable]]
    """The handler of each request type (set below the class)."""

    def __init__(self, hub: Hub, peer: str = "") -> None:
        self.hub = hub
        self.peer = peer
        self.state = m.SessionState.IDLE
        self.client = ""
        self.cell = ""
        self.program = ""
        self.requests = 0
        self._decoder = FrameDecoder(hub.max_payload, self.messages)
        self._last: tuple[Frame, bytes] | None = None

    @property
    def pending(self) -> int:
        """Bytes of an incomplete frame held by the decoder."""
        return self._decoder.pending

    def feed(self, data: bytes) -> list[bytes]:
        """The reply frames to the requests and rejected frames that ``data`` completes."""
        return [r for r in map(self._answer, self._decoder.feed(data)) if r is not None]

    def flush(self) -> list[bytes]:
        """The inter-byte timeout expired: a started frame is truncated (BAD_LENGTH)."""
        return [r for r in map(self._answer, self._decoder.flush()) if r is not None]

    def end(self) -> None:
        """The connection closed or idled out: back to IDLE (the hub keeps an open run)."""
        self.hub.release(self)
        self.state = m.SessionState.IDLE
        self.cell = self.program = ""

    def _answer(self, item: Frame | DecodeError) -> bytes | None:
        if isinstance(item, DecodeError):
            log.info("%s: rejected: %s", self.peer, item)
            return None if item.seq is None else encode(error_reply(item, item.msg_type), item.seq)
        self.requests += 1
        if self._last is not None and self._last[0] == item:
            log.info("%s: %s seq %d again: reply repeated", self.peer, item.msg_type.name, item.seq)
            return self._last[1]
        reply = self.handle(item.message)
        try:
            data = encode(reply, item.seq)
        except ProtocolError as exc:
            log.error("%s: reply to %s not encodable: %s", self.peer, item.msg_type.name, exc)
            data = encode(error_reply(refuse(ErrorCode.INTERNAL, f"reply not encodable: {exc}"),
                                      item.msg_type), item.seq)
        self._last = (item, data)
        return data

    def handle(self, msg: m.Message) -> m.Message:
        """The reply to one decoded request; the state advances only when it succeeds."""
        try:
            after = m.next_state(self.state, msg.TYPE)
            reply = self.handlers[msg.TYPE](self, msg)
        except ProtocolError as exc:
            return error_reply(exc, msg.TYPE)
        except StationError as exc:
            return error_reply(refusal(exc), msg.TYPE)
        except PathcorrError as exc:
            return error_reply(refuse(ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}"), msg.TYPE)
        except Exception as exc:  # a server bug must not end the session: answer and log it
            log.exception("%s: %s failed", self.peer, msg.TYPE.name)
            return error_reply(refuse(ErrorCode.INTERNAL, f"server error {type(exc).__name__}: {exc}"),
                               msg.TYPE)
        self.state = after
        return reply

    # ------------------------------------------------------------ requests
    def _hello(self, msg: m.Hello) -> m.HelloReply:
        self.hub.release(self)
        log.info("%s: HELLO from %r", self.peer, msg.client)
        self.client, self.cell, self.program = msg.client, "", ""
        return m.HelloReply(SERVER_NAME, self.hub.max_payload)

    def _select(self, msg: m.Select) -> m.Ack:
        cell = self.hub.cell
        if msg.cell != cell.name:
            raise refuse(ErrorCode.UNKNOWN_PROGRAM, unknown_choice("cell", msg.cell, [cell.name]))
        programs = [MEASURE_PROGRAM] + [a.name for a in cell.applications]
        if msg.program not in programs:
            raise refuse(ErrorCode.UNKNOWN_PROGRAM, unknown_choice("program", msg.program, programs))
        self.cell, self.program = msg.cell, msg.program
        return m.Ack(msg.TYPE)

    def _status(self, msg: m.StatusRequest) -> m.Status:
        run_id, workobject, run_state = self.hub.latest
        return m.Status(self.state, self.cell, self.program, run_id, workobject, run_state)

    def _abort(self, msg: m.Abort) -> m.Ack:
        self.hub.abort(self)
        return m.Ack(msg.TYPE)

    def _measure_index(self, point_no: int, name: str, what: str) -> int:
        if self.program != MEASURE_PROGRAM:
            raise refuse(ErrorCode.UNKNOWN_PROGRAM, f"{what} needs SELECT {self.hub.cell.name} "
                                                    f"{MEASURE_PROGRAM}; selected: {self.program or 'none'}")
        return resolve_point(point_no, name, self.hub.point_names, what)

    def _train_begin(self, msg: m.TrainBegin) -> m.Ack:
        index = self._measure_index(msg.point_no, msg.point, "TRAIN_BEGIN")
        self.hub.train_begin(self, index, _configuration(msg.config, "TRAIN_BEGIN"))
        return m.Ack(msg.TYPE)

    def _measure_at(self, msg: m.MeasureAt) -> m.Ack:
        self.hub.measure_at(self, msg.offset_mm_deg)
        return m.Ack(msg.TYPE)

    def _train_end(self, msg: m.TrainEnd) -> m.TrainResult:
        return self.hub.train_end(self)

    def _run_begin(self, msg: m.RunBegin) -> m.Ack:
        if self.program != MEASURE_PROGRAM:
            raise refuse(ErrorCode.UNKNOWN_PROGRAM, f"RUN_BEGIN needs SELECT {self.hub.cell.name} "
                                                    f"{MEASURE_PROGRAM}; selected: {self.program or 'none'}")
        if not msg.workobject:
            raise refuse(ErrorCode.BAD_FIELD, "RUN_BEGIN: the work-object id must not be empty")
        self.hub.run_begin(self, msg.workobject)
        return m.Ack(msg.TYPE)

    def _measure_point(self, msg: m.MeasurePoint) -> m.Ack:
        index = self._measure_index(msg.point_no, msg.point, "MEASURE_POINT")
        self.hub.measure_point(self, index, msg.pose_mm_deg, msg.trigger,
                               _configuration(msg.config, "MEASURE_POINT"))
        return m.Ack(msg.TYPE)

    def _run_end(self, msg: m.RunEnd) -> m.Ack:
        self.hub.run_end(self)
        return m.Ack(msg.TYPE)

    def _corrections(self, msg: m.CorrectionsRequest) -> m.Corrections:
        return self.hub.corrections(msg)

    def _location(self, msg: m.LocationRequest) -> m.Location:
        return location_reply(self.hub, msg)


_HANDLERS: dict[m.MsgType, Callable[[Session, m.Message], m.Message]] = {
    m.MsgType.HELLO: Session._hello,
    m.MsgType.SELECT: Session._select,
    m.MsgType.STATUS_REQUEST: Session._status,
    m.MsgType.ABORT: Session._abort,
    m.MsgType.TRAIN_BEGIN: Session._train_begin,
    m.MsgType.MEASURE_AT: Session._measure_at,
    m.MsgType.TRAIN_END: Session._train_end,
    m.MsgType.RUN_BEGIN: Session._run_begin,
    m.MsgType.MEASURE_POINT: Session._measure_point,
    m.MsgType.RUN_END: Session._run_end,
    m.MsgType.CORRECTIONS_REQUEST: Session._corrections,
    m.MsgType.LOCATION_REQUEST: Session._location,
}
Session.handlers = _HANDLERS


def _configuration(text: str, what: str) -> Configuration | None:
    """The configuration a request's ``config`` field reports (None for ""); BAD_FIELD names it."""
    if not text:
        return None
    try:
        return Configuration.from_wire(text)
    except PathcorrError:
        raise refuse(ErrorCode.BAD_FIELD, f"{what}.config: {WIRE_FORM}, not {text!r}") from None
