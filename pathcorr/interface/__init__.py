"""The robot interface: the packet protocol of ``docs/protocol.md`` (codec, messages).

The robot is the master and the server only answers. :mod:`.codec` turns messages into
frames and byte streams back into frames; :mod:`.messages` holds the message classes, the
request -> reply table and the session state machine; :mod:`.errors` the error codes.
"""

from pathcorr.interface.codec import Frame, FrameDecoder, crc16, decode, encode
from pathcorr.interface.errors import DecodeError, ErrorCode
from pathcorr.interface.messages import (
    LEGAL_IN_STATE,
    MESSAGES,
    PROTOCOL_VERSION,
    REPLY_TO,
    TRANSITIONS,
    Message,
    MsgType,
    SessionState,
    next_state,
)

__all__ = [
    "LEGAL_IN_STATE",
    "MESSAGES",
    "PROTOCOL_VERSION",
    "REPLY_TO",
    "TRANSITIONS",
    "DecodeError",
    "ErrorCode",
    "Frame",
    "FrameDecoder",
    "Message",
    "MsgType",
    "SessionState",
    "crc16",
    "decode",
    "encode",
    "next_state",
]
