"""Codec of the robot-interface protocol: CRC, field types, every message's round trip.

Independent truths: the CRC and float32 algorithms of docs/protocol.md written out
literally (against binascii and struct), a struct format string for one message's layout,
and the round-trip property over every message type.
"""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pathcorr.errors import ProtocolError
from pathcorr.interface import codec, fields
from pathcorr.interface import messages as m
from pathcorr.interface.errors import ErrorCode

# ---------------------------------------------------------------- strategies

_ASCII = st.characters(min_codepoint=0x20, max_codepoint=0x7E)
_F32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


def kind_strategy(kind) -> st.SearchStrategy:
    """Values of one wire type (every valid value can be drawn)."""
    if isinstance(kind, fields.Enum):
        return st.sampled_from(list(kind.cls))
    if isinstance(kind, fields.UInt):
        return st.integers(0, kind.maximum)
    if isinstance(kind, fields.Text):
        return st.text(_ASCII, max_size=kind.max_len)
    if isinstance(kind, fields.Floats):
        return _F32 if kind.count == 1 else st.tuples(*[_F32] * kind.count)
    if isinstance(kind, fields.Rows):
        return st.lists(record_strategy(kind.cls), max_size=4).map(tuple)
    raise AssertionError(f"no strategy for {kind!r}")


def record_strategy(cls) -> st.SearchStrategy:
    """Instances of a message or row class with arbitrary valid field values."""
    return st.builds(cls, **{name: kind_strategy(k) for name, k in fields.layout(cls)})


any_message = st.one_of(*[record_strategy(c) for c in m.MESSAGES.values()])
"""Any message of the protocol."""

# ---------------------------------------------------------------- CRC


def crc_bitwise(data: bytes) -> int:
    """docs/protocol.md's table-free CRC, 16-bit arithmetic, written out literally."""
    crc = 0xFFFF
    for b in data:
        crc = crc ^ (b * 256)
        for _ in range(8):
            crc = ((crc * 2) - 0x10000) ^ 0x1021 if crc >= 0x8000 else crc * 2
    return crc


def crc_two_bytes(data: bytes) -> int:
    """docs/protocol.md's CRC on two bytes hi, lo, written out literally."""
    hi, lo = 0xFF, 0xFF
    for b in data:
        hi ^= b
        for _ in range(8):
            carry = hi >= 0x80
            hi = (hi * 2) % 256
            if lo >= 0x80:
                hi += 1
            lo = (lo * 2) % 256
            if carry:
                hi ^= 0x10
                lo ^= 0x21
    return hi * 256 + lo


def test_crc_check_value():
    assert codec.crc16(b"123456789") == 0x29B1
    assert crc_bitwise(b"123456789") == 0x29B1
    assert crc_two_bytes(b"123456789") == 0x29B1


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_crc_matches_both_documented_algorithms(data):
    assert codec.crc16(data) == crc_bitwise(data) == crc_two_bytes(data)


# ---------------------------------------------------------------- float32 pseudo-code


def f32_decode(u: int) -> float:
    """docs/protocol.md's arithmetic binary32 decoding."""
    sign, e, mant = u // 2**31, (u // 2**23) % 256, u % 2**23
    v = mant * 2.0**-149 if e == 0 else (1 + mant / 2**23) * 2.0 ** (e - 127)
    return -v if sign == 1 else v


def f32_encode(v: float) -> int:
    """docs/protocol.md's arithmetic binary32 encoding (normal numbers)."""
    if v == 0:
        return 0
    sign, a, e = int(v < 0), abs(v), 0
    while a >= 2:
        a, e = a / 2, e + 1
    while a < 1:
        a, e = a * 2, e - 1
    mant = round((a - 1) * 2**23)
    if mant == 2**23:
        mant, e = 0, e + 1
    return sign * 2**31 + (e + 127) * 2**23 + mant


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_documented_f32_decoding_matches_ieee(u):
    (expected,) = struct.unpack(">f", u.to_bytes(4, "big"))
    if math.isfinite(expected):
        assert f32_decode(u) == expected


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=1.2e-38, max_value=3.4e38) | st.floats(min_value=-3.4e38,
                                                                   max_value=-1.2e-38))
def test_documented_f32_encoding_matches_ieee_to_half_an_ulp(v):
    u = f32_encode(v)
    (ieee,) = struct.unpack(">I", struct.pack(">f", v))
    assert abs(u - ieee) <= 1  # round-half-up vs IEEE round-half-even on exact ties
    if f32_decode(ieee) == v:  # exactly representable: identical bytes
        assert u == ieee


# ---------------------------------------------------------------- round trips


@pytest.mark.parametrize("cls", list(m.MESSAGES.values()), ids=lambda c: c.__name__)
@settings(max_examples=60, deadline=None)
@given(data=st.data(), seq=st.integers(0, 0xFFFF))
def test_every_message_round_trips(cls, data, seq):
    msg = data.draw(record_strategy(cls))
    frame = codec.encode(msg, seq)
    assert codec.decode(frame) == codec.Frame(seq, msg)
    assert len(frame) == codec.FRAME_OVERHEAD + len(codec.encode_payload(msg))


def test_measure_point_layout_matches_an_independent_struct_format():
    msg = m.MeasurePoint(513, "S01", (1250.75, -309.5, 841.25, 90.0, -0.5, 180.0), 70000)
    frame = codec.encode(msg, 0x1234)
    head = struct.pack(">2sBBHHHB3s6fI", b"\xa5\x5a", 1, 0x21, 0x1234, 34, 513, 3, b"S01",
                       *msg.pose_mm_deg, 70000)
    assert frame == head + crc_bitwise(head).to_bytes(2, "big")


def test_corrections_rows_layout_is_count_then_rows():
    row = m.CorrectionRow(2, "WS02", m.CorrectionStatus.CLIPPED, (1, 2, 3, 4, 5, 6), 0.5)
    payload = codec.encode_payload(m.Corrections("weld1", "wobj", "W1", 9, (row, row)))
    row_bytes = struct.pack(">HB4sB6ff", 2, 4, b"WS02", 1, 1, 2, 3, 4, 5, 6, 0.5)
    assert payload == (b"\x05weld1\x04wobj\x02W1" + struct.pack(">IH", 9, 2) + row_bytes * 2)


def test_largest_request_payload_is_the_documented_134_bytes():
    def size(kind):
        return 1 + kind.max_len if isinstance(kind, fields.Text) else kind.size

    largest = max(sum(size(k) for _, k in fields.layout(c))
                  for t, c in m.MESSAGES.items() if t < 0x80)
    assert largest == 134


# ---------------------------------------------------------------- bad values


@pytest.mark.parametrize("msg", [
    m.Hello("x" * 33),                                   # name too long
    m.Hello("caf\u00e9"),                                # not ASCII
    m.Hello("tab\there"),                                # not printable
    m.Hello(7),                                          # not a string
    m.TrainBegin(0x10000, "S01"),                        # u16 overflow
    m.TrainBegin(-1, "S01"),                             # negative
    m.TrainBegin(True, "S01"),                           # bool is not an int here
    m.MeasurePoint(1, "S01", (0, 0, 0, 0, 0, math.nan), 1),        # NaN
    m.MeasurePoint(1, "S01", (0, 0, 0, 0, 0, math.inf), 1),        # infinity
    m.MeasurePoint(1, "S01", (0, 0, 0, 0, 0, 1e39), 1),            # beyond float32
    m.MeasurePoint(1, "S01", (0, 0, 0, 0, 0), 1),                  # five values
    m.MeasurePoint(1, "S01", "123456", 1),                         # a string
    m.MeasurePoint(1, "S01", 5.0, 1),                              # not a sequence
    m.TrainResult(1, "S01", 7, 0, 0, 0, 0.0, 0),                   # not a TrainStatus
    m.TrainResult(1, "S01", m.TrainStatus.OK, 0x40, 0, 0, 0.0, 0),  # mask beyond rz
    m.Corrections("r", "wobj", "", 0, ("row",)),                    # not a CorrectionRow
    m.Corrections("r", "wobj", "", 0, None),                        # not rows
])
def test_unencodable_values_are_bad_field_naming_the_field(msg):
    with pytest.raises(ProtocolError) as info:
        codec.encode(msg, 1)
    assert info.value.code == ErrorCode.BAD_FIELD
    assert type(msg).__name__ in str(info.value)


def test_bad_frame_header_values_are_rejected():
    for args in [(0x100, 1, b""), (1, 0x10000, b""), (1, -1, b"")]:
        with pytest.raises(ProtocolError) as info:
            codec.pack_frame(*args)
        assert info.value.code == ErrorCode.BAD_FIELD
    with pytest.raises(ProtocolError) as info:
        codec.pack_frame(1, 1, bytes(0x10000))
    assert info.value.code == ErrorCode.PAYLOAD_TOO_LARGE


GOOD = codec.encode_payload(m.TrainResult(1, "S01", m.TrainStatus.OK, 0x0E, 0, 3, 0.5, 7))


@pytest.mark.parametrize("payload, code", [
    (GOOD[:-1], ErrorCode.BAD_LENGTH),                          # truncated
    (GOOD + b"\x00", ErrorCode.BAD_LENGTH),                     # one byte extra
    (b"", ErrorCode.BAD_LENGTH),                                # empty
    (GOOD[:2] + b"\x21" + GOOD[3:], ErrorCode.BAD_FIELD),       # name length 33
    (GOOD[:2] + b"\x03S0\x01" + GOOD[6:], ErrorCode.BAD_FIELD),  # control char in name
    (GOOD[:2] + b"\x03S0\xe9" + GOOD[6:], ErrorCode.BAD_FIELD),  # non-ASCII byte
    (GOOD[:6] + b"\x09" + GOOD[7:], ErrorCode.BAD_FIELD),       # status 9 undefined
    (GOOD[:7] + b"\x41" + GOOD[8:], ErrorCode.BAD_FIELD),       # trained mask bit 6
    (GOOD[:10] + b"\x7f\xc0\x00\x00" + GOOD[14:], ErrorCode.BAD_FIELD),  # rcond NaN
    (GOOD[:10] + b"\x7f\x80\x00\x00" + GOOD[14:], ErrorCode.BAD_FIELD),  # rcond +inf
])
def test_bad_payloads_get_the_right_code(payload, code):
    with pytest.raises(ProtocolError) as info:
        codec.decode_payload(m.MsgType.TRAIN_RESULT, payload)
    assert info.value.code == code
    assert "TrainResult" in str(info.value)


def test_name_length_byte_beyond_payload_is_bad_length():
    with pytest.raises(ProtocolError) as info:
        codec.decode_payload(m.MsgType.HELLO, b"\x05abc")
    assert info.value.code == ErrorCode.BAD_LENGTH


def test_rows_count_beyond_payload_is_bad_length():
    payload = codec.encode_payload(m.Corrections("r", "wobj", "", 0, ()))
    with pytest.raises(ProtocolError) as info:
        codec.decode_payload(m.MsgType.CORRECTIONS, payload[:-2] + b"\x00\x01")
    assert info.value.code == ErrorCode.BAD_LENGTH
    assert "rows[0]" in str(info.value)


def test_unknown_type_lists_the_valid_types():
    with pytest.raises(ProtocolError) as info:
        codec.decode_payload(0x55, b"")
    assert info.value.code == ErrorCode.UNKNOWN_TYPE
    assert "0x55" in str(info.value) and "0x21=MEASURE_POINT" in str(info.value)


# ---------------------------------------------------------------- helpers


def test_error_reply_keeps_the_code_and_fits_text():
    exc = ProtocolError("point 'S\u00e499' " + "x" * 100, ErrorCode.UNKNOWN_POINT)
    reply = codec.error_reply(exc, m.MsgType.MEASURE_POINT)
    assert (reply.code, reply.request_type) == (ErrorCode.UNKNOWN_POINT, 0x21)
    assert len(reply.text) == 80 and reply.text.startswith("point 'S?99' xx")
    assert codec.decode(codec.encode(reply, 3)).message == reply
    assert codec.error_reply(ProtocolError("odd", code=99), None).code == ErrorCode.INTERNAL
    assert codec.error_reply(ProtocolError("odd", code=99), None).request_type == 0


def test_dof_masks():
    assert m.dof_mask(["y", "z", "rx"]) == 0x0E
    assert m.dofs_of_mask(0x0E) == ("y", "z", "rx")
    assert m.dofs_of_mask(m.dof_mask(["rz", "x"])) == ("x", "rz")
    with pytest.raises(ProtocolError, match="valid choices: rx, ry, rz, x, y, z"):
        m.dof_mask(["q"])
