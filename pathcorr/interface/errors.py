"""Error codes of the robot-interface protocol and the decoder's error value.

The numbers are part of the wire format (the ``code`` byte of an ERROR packet) and are
documented, with what the robot should do for each, in ``docs/protocol.md``.
"""

from __future__ import annotations

from enum import IntEnum

from pathcorr.errors import ProtocolError


class ErrorCode(IntEnum):
    """Protocol error codes (one byte on the wire)."""

    FRAMING = 1
    """Bytes outside any frame (no start marker) were discarded; never answered."""
    BAD_CRC = 2
    """The CRC of a frame does not match its header and payload."""
    UNKNOWN_TYPE = 3
    """The message type is not defined in this protocol version."""
    BAD_LENGTH = 4
    """A frame is truncated, or its payload length does not fit its message type."""
    PAYLOAD_TOO_LARGE = 5
    """The declared payload length exceeds the receiver's maximum."""
    VERSION_MISMATCH = 6
    """The frame's protocol version is not the one the receiver speaks."""
    BAD_FIELD = 7
    """A field value is invalid (string too long or not printable ASCII, value out of range)."""
    OUT_OF_ORDER = 8
    """The request is not legal in the session's current state."""
    UNKNOWN_POINT = 9
    """The point number or name is not a point of the selected program."""
    UNKNOWN_ROBOT = 10
    """The robot name is not a robot of the cell."""
    UNKNOWN_PROGRAM = 11
    """The cell or program name is unknown, or no program is selected."""
    NO_RUN = 12
    """No measurement run is available (for that work object)."""
    BUSY = 13
    """The server cannot serve the request yet (corrections being computed); retry."""
    INTERNAL = 14
    """The server failed while serving a valid request."""
    UNKNOWN_STATION = 15
    """The station name is not a station of the line (line servers)."""
    NOT_MEASURED = 16
    """The work object has no usable measurement: never measured, or its measurement run
    failed or was refused (line servers)."""


class DecodeError(ProtocolError):
    """A frame or byte run the decoder rejected, returned (not raised) by ``FrameDecoder``.

    Attributes:
        code: the :class:`ErrorCode`.
        seq: sequence number from the rejected frame's header, ``None`` if there was none.
        msg_type: message type byte from the header, ``None`` if there was none.
        discarded: number of bytes skipped, for :attr:`ErrorCode.FRAMING` (else 0).
    """

    def __init__(
        self,
        message: str,
        code: ErrorCode,
        *,
        seq: int | None = None,
        msg_type: int | None = None,
        discarded: int = 0,
    ) -> None:
        super().__init__(message, int(code))
        self.code = ErrorCode(code)
        self.seq = seq
        self.msg_type = msg_type
        self.discarded = discarded

    def __repr__(self) -> str:
        return (f"DecodeError({self.code.name}, seq={self.seq}, msg_type={self.msg_type}, "
                f"discarded={self.discarded}: {self.args[0]!r})")
