"""Framing of the robot-interface protocol: CRC, frames, and the incremental stream decoder.

A frame (``docs/protocol.md``, "Framing") is, big-endian::

    offset  size  field
    0       2     start marker A5 5A
    2       1     protocol version (1)
    3       1     message type
    4       2     sequence number (u16; a reply echoes its request's)
    6       2     payload length n (u16)
    8       n     payload
    8+n     2     CRC-16/CCITT-FALSE over bytes 0 .. 8+n-1

Pure functions, no I/O: :func:`encode` and :func:`decode` for one frame,
:class:`FrameDecoder` for a byte stream (TCP, serial) that arrives in arbitrary pieces.
Every rejection is a :class:`~pathcorr.interface.errors.DecodeError` carrying the protocol
error code and, when a header was read, the frame's sequence number and type.
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Mapping
from dataclasses import dataclass

from pathcorr.errors import ProtocolError, unknown_choice
from pathcorr.interface import fields
from pathcorr.interface.errors import DecodeError, ErrorCode
from pathcorr.interface.line_messages import ALL_MESSAGES, LINE_MESSAGES
from pathcorr.interface.messages import PROTOCOL_VERSION, ErrorReply, Message, MsgType

START = b"\xa5\x5a"
"""Start marker of every frame."""
HEADER_SIZE = 8
"""Bytes before the payload: marker, version, type, sequence number, payload length."""
CRC_SIZE = 2
FRAME_OVERHEAD = HEADER_SIZE + CRC_SIZE
"""Bytes of a frame besides its payload."""
MAX_PAYLOAD = 0xFFFF
"""Largest payload the length field can declare."""

REPLY_TIMEOUT_S = 2.0
"""The robot retransmits a request whose reply has not arrived within this time."""
RETRANSMISSIONS = 3
"""Retransmissions (same frame, same sequence number) before the robot faults."""
INTER_BYTE_TIMEOUT_S = 0.5
"""A receiver drops a frame whose next byte is this late (``FrameDecoder.flush``)."""
BUSY_RETRY_S = 0.2
"""After a BUSY reply the robot waits this long, then asks again with a new sequence number."""

_HEADER = struct.Struct(">2sBBHH")


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor)."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode_payload(msg: Message) -> bytes:
    """Payload bytes of a message (ProtocolError BAD_FIELD for an unencodable value)."""
    return fields.pack(msg)


def decode_payload(msg_type: int, payload: bytes, messages: Mapping[int, type] = ALL_MESSAGES) -> Message:
    """The message of type ``msg_type`` from its payload bytes; ``messages``: the types the
    receiver knows (a station server: :data:`pathcorr.interface.messages.MESSAGES`, without the
    line extension's).

    Raises ProtocolError with UNKNOWN_TYPE, BAD_LENGTH or BAD_FIELD.
    """
    cls = messages.get(msg_type)  # type: ignore[call-overload]
    if cls is None and msg_type in LINE_MESSAGES:
        raise ProtocolError(f"{MsgType(msg_type).name} (0x{msg_type:02X}) is a line message; this server "
                            "serves one station", ErrorCode.UNKNOWN_TYPE)
    if cls is None:
        raise ProtocolError(
            unknown_choice("message type", f"0x{msg_type:02X}",
                           [f"0x{t:02X}={t.name}" for t in messages]),
            ErrorCode.UNKNOWN_TYPE,
        )
    return fields.unpack(cls, payload)


def pack_frame(msg_type: int, seq: int, payload: bytes, version: int = PROTOCOL_VERSION) -> bytes:
    """A complete frame around raw payload bytes (any type/version byte: also for tests)."""
    if not (0 <= msg_type <= 0xFF and 0 <= seq <= 0xFFFF and 0 <= version <= 0xFF):
        raise ProtocolError(
            f"frame header out of range: type {msg_type}, seq {seq}, version {version} "
            "(type and version 0..255, seq 0..65535)", ErrorCode.BAD_FIELD)
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}",
                            ErrorCode.PAYLOAD_TOO_LARGE)
    head = _HEADER.pack(START, version, msg_type, seq, len(payload)) + payload
    return head + crc16(head).to_bytes(2, "big")


def encode(msg: Message, seq: int) -> bytes:
    """The frame of a message with sequence number ``seq`` (0..65535)."""
    return pack_frame(msg.TYPE, seq, encode_payload(msg))


@dataclass(frozen=True)
class Frame:
    """A valid frame: its sequence number and decoded message."""

    seq: int
    message: Message

    @property
    def msg_type(self) -> MsgType:
        """The message-type byte."""
        return self.message.TYPE


class FrameDecoder:
    """Incremental decoder of a byte stream into frames and rejections.

    :meth:`feed` the bytes as they arrive; it returns, in stream order, every
    :class:`Frame` and :class:`DecodeError` that the bytes so far complete. Rules:

    * bytes before a start marker are discarded and reported as one ``FRAMING`` error
      per run, when the run ends (at the next marker, or at :meth:`flush`);
    * a declared payload above ``max_payload`` is ``PAYLOAD_TOO_LARGE`` as soon as the
      header is in;
    * a complete frame with a wrong CRC is ``BAD_CRC``;
    * after those, the decoder drops the two marker bytes only and scans on, so a real
      frame hidden behind a corrupt header is still found;
    * a frame with a valid CRC is consumed whole; it is ``VERSION_MISMATCH``,
      ``UNKNOWN_TYPE``, ``BAD_LENGTH``/``BAD_FIELD`` (payload does not fit the type's
      layout), or a :class:`Frame`.

    The result does not depend on how the stream is split into pieces.
    """

    def __init__(self, max_payload: int = MAX_PAYLOAD, messages: Mapping[int, type] = ALL_MESSAGES) -> None:
        if not 0 <= max_payload <= MAX_PAYLOAD:
            raise ProtocolError(f"max_payload must be 0..{MAX_PAYLOAD}; got {max_payload}",
                                ErrorCode.BAD_FIELD)
        self.max_payload = max_payload
        self.messages = messages
        """The message types this receiver knows (others are UNKNOWN_TYPE)."""
        self._buf = bytearray()
        self._garbage = 0

    @property
    def pending(self) -> int:
        """Bytes held back: the start of a frame not complete yet."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[Frame | DecodeError]:
        """Add received bytes; return the frames and errors they complete."""
        self._buf += data
        return self._scan(final=False)

    def flush(self) -> list[Frame | DecodeError]:
        """End of input (stream closed, or the inter-byte timeout expired).

        A frame still incomplete is ``BAD_LENGTH`` (truncated) and the bytes after its
        marker are scanned again; the decoder is empty afterwards.
        """
        return self._scan(final=True)

    def _scan(self, final: bool) -> list[Frame | DecodeError]:
        out: list[Frame | DecodeError] = []
        buf = self._buf
        while True:
            i = buf.find(START)
            if i < 0:
                keep = 1 if buf[-1:] == START[:1] and not final else 0
                self._garbage += len(buf) - keep
                del buf[:len(buf) - keep]
                break
            if i:
                self._garbage += i
                del buf[:i]
            self._report_garbage(out)
            if len(buf) < HEADER_SIZE:
                if not final:
                    break
                out.append(DecodeError(f"truncated frame: {len(buf)} of {HEADER_SIZE} header "
                                       "bytes", ErrorCode.BAD_LENGTH))
                del buf[:len(START)]
                continue
            _, version, msg_type, seq, n = _HEADER.unpack_from(buf)
            total = HEADER_SIZE + n + CRC_SIZE
            if n > self.max_payload:
                out.append(DecodeError(
                    f"payload length {n} exceeds the maximum {self.max_payload}",
                    ErrorCode.PAYLOAD_TOO_LARGE, seq=seq, msg_type=msg_type))
            elif len(buf) < total and not final:
                break
            elif len(buf) < total:
                out.append(DecodeError(
                    f"truncated frame: {len(buf)} of {total} bytes (payload length {n})",
                    ErrorCode.BAD_LENGTH, seq=seq, msg_type=msg_type))
            elif (got := int.from_bytes(buf[total - CRC_SIZE:total], "big")) != (
                    want := crc16(buf[:total - CRC_SIZE])):
                out.append(DecodeError(f"bad CRC: 0x{got:04X} received, 0x{want:04X} computed",
                                       ErrorCode.BAD_CRC, seq=seq, msg_type=msg_type))
            else:
                out.append(_frame_or_error(version, msg_type, seq,
                                           bytes(buf[HEADER_SIZE:total - CRC_SIZE]), self.messages))
                del buf[:total]
                continue
            del buf[:len(START)]
        if final:
            self._report_garbage(out)
        return out

    def _report_garbage(self, out: list[Frame | DecodeError]) -> None:
        if self._garbage:
            out.append(DecodeError(f"discarded {self._garbage} byte(s) outside any frame",
                                   ErrorCode.FRAMING, discarded=self._garbage))
            self._garbage = 0


def _frame_or_error(version: int, msg_type: int, seq: int, payload: bytes,
                    messages: Mapping[int, type]) -> Frame | DecodeError:
    if version != PROTOCOL_VERSION:
        return DecodeError(f"protocol version {version}; this side speaks {PROTOCOL_VERSION}",
                           ErrorCode.VERSION_MISMATCH, seq=seq, msg_type=msg_type)
    try:
        return Frame(seq, decode_payload(msg_type, payload, messages))
    except ProtocolError as exc:
        return DecodeError(str(exc), ErrorCode(exc.code), seq=seq, msg_type=msg_type)


def decode(data: bytes, max_payload: int = MAX_PAYLOAD) -> Frame:
    """Decode exactly one complete frame (a datagram, a fieldbus telegram, a test vector).

    Raises the first :class:`DecodeError` if ``data`` is not exactly one valid frame.
    """
    decoder = FrameDecoder(max_payload)
    results = decoder.feed(data) + decoder.flush()
    for r in results:
        if isinstance(r, DecodeError):
            raise r
    if len(results) != 1:
        raise DecodeError(f"expected exactly one frame, got {len(results)}",
                          ErrorCode.BAD_LENGTH)
    return results[0]


def error_reply(exc: ProtocolError, request_type: int | None) -> ErrorReply:
    """The ERROR reply for a protocol error: its code and its message, cut to 80 characters.

    Non-printable characters become ``?``; a code outside :class:`ErrorCode` is INTERNAL.
    """
    text = "".join(c if " " <= c <= "~" else "?" for c in str(exc))
    code = exc.code if exc.code in set(ErrorCode) else ErrorCode.INTERNAL
    return ErrorReply(ErrorCode(code), request_type or 0, text[:fields.TEXT.max_len])
