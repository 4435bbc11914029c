"""The incremental frame decoder: rejections with the right codes, resynchronisation, fuzz.

Truth: frames built by the encoder (checked byte for byte in test_protocol_doc.py and
against struct in test_protocol_codec.py), damaged in known ways.
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_protocol_codec import any_message

from pathcorr.errors import ProtocolError
from pathcorr.interface import codec
from pathcorr.interface import messages as m
from pathcorr.interface.errors import DecodeError, ErrorCode

POINT = m.MeasurePoint(1, "S01", (1250.75, -309.5, 841.25, 90.0, 0.0, 180.0), 18)
HELLO = m.Hello("kr16-meas")
F_POINT = codec.encode(POINT, 7)
F_HELLO = codec.encode(HELLO, 1)


def run(data: bytes, max_payload: int = codec.MAX_PAYLOAD, chunk: int | None = None):
    """Feed ``data`` (in pieces of ``chunk`` bytes, or at once), then flush."""
    dec = codec.FrameDecoder(max_payload)
    out = []
    step = chunk or max(len(data), 1)
    for i in range(0, len(data), step):
        out += dec.feed(data[i:i + step])
    out += dec.flush()
    assert dec.pending == 0
    return out


def summary(results):
    """Comparable tuples: ("frame", seq, message) or (code name, seq, type, discarded)."""
    return [("frame", r.seq, r.message) if isinstance(r, codec.Frame)
            else (r.code.name, r.seq, r.msg_type, r.discarded) for r in results]


def test_clean_stream_decodes_every_frame():
    results = run(F_HELLO + F_POINT, chunk=1)
    assert summary(results) == [("frame", 1, HELLO), ("frame", 7, POINT)]
    assert [r.msg_type for r in results] == [m.MsgType.HELLO, m.MsgType.MEASURE_POINT]


def test_bad_crc_is_reported_with_the_header_and_the_rest_is_skipped():
    bad = bytearray(F_POINT)
    bad[-3] ^= 0x01
    assert summary(run(bytes(bad) + F_HELLO)) == [
        ("BAD_CRC", 7, 0x21, 0), ("FRAMING", None, None, len(F_POINT) - 2), ("frame", 1, HELLO)]


def test_garbage_before_between_and_after_frames():
    junk = b"\x00\x11junk\xa5\xa5"
    results = run(junk + F_HELLO + b"zz" + F_POINT + b"\xa5", chunk=3)
    assert summary(results) == [
        ("FRAMING", None, None, len(junk)), ("frame", 1, HELLO),
        ("FRAMING", None, None, 2), ("frame", 7, POINT), ("FRAMING", None, None, 1)]
    assert all(isinstance(r, ProtocolError) for r in results if isinstance(r, DecodeError))


def test_truncated_frame_followed_by_a_frame_resynchronises():
    # The truncated frame's declared length reaches into the next frames: its CRC fails.
    assert summary(run(F_POINT[:20] + F_HELLO + F_HELLO)) == [
        ("BAD_CRC", 7, 0x21, 0), ("FRAMING", None, None, 18), ("frame", 1, HELLO),
        ("frame", 1, HELLO)]


def test_truncated_frame_at_flush_is_bad_length():
    dec = codec.FrameDecoder()
    assert dec.feed(F_POINT[:-1]) == []
    assert dec.pending == len(F_POINT) - 1
    assert summary(dec.flush()) == [("BAD_LENGTH", 7, 0x21, 0),
                                    ("FRAMING", None, None, len(F_POINT) - 3)]
    assert summary(run(F_POINT[:5])) == [("BAD_LENGTH", None, None, 0),
                                        ("FRAMING", None, None, 3)]


def test_corrupt_length_hiding_a_frame_is_recovered_at_flush():
    bogus = codec.START + bytes([1, 0x21, 0, 9, 0x40, 0])   # declares 16384 payload bytes
    dec = codec.FrameDecoder()
    assert dec.feed(bogus + F_HELLO) == []                  # waits: could be a real frame
    assert summary(dec.flush()) == [("BAD_LENGTH", 9, 0x21, 0), ("FRAMING", None, None, 6),
                                    ("frame", 1, HELLO)]


def test_oversized_payload_is_rejected_at_the_header_without_waiting():
    big = codec.encode(m.ErrorReply(ErrorCode.INTERNAL, 0, "x" * 80), 5)
    dec = codec.FrameDecoder(max_payload=64)
    out = dec.feed(big[:codec.HEADER_SIZE])
    assert summary(out) == [("PAYLOAD_TOO_LARGE", 5, 0xFF, 0)]
    assert summary(dec.feed(big[codec.HEADER_SIZE:] + F_HELLO)) == [
        ("FRAMING", None, None, len(big) - 2), ("frame", 1, HELLO)]
    assert summary(run(F_HELLO, max_payload=len(F_HELLO) - codec.FRAME_OVERHEAD)) == [
        ("frame", 1, HELLO)]


def test_unknown_type_with_valid_crc_is_consumed_whole():
    frame = codec.pack_frame(0x55, 12, b"\xa5\x5a\x01")
    assert summary(run(frame + F_HELLO)) == [("UNKNOWN_TYPE", 12, 0x55, 0), ("frame", 1, HELLO)]


def test_version_mismatch():
    frame = codec.pack_frame(m.MsgType.HELLO, 3, codec.encode_payload(HELLO), version=2)
    assert summary(run(frame + F_HELLO)) == [("VERSION_MISMATCH", 3, 0x01, 0),
                                            ("frame", 1, HELLO)]


@pytest.mark.parametrize("payload, code", [
    (codec.encode_payload(HELLO) + b"\x00", ErrorCode.BAD_LENGTH),
    (b"", ErrorCode.BAD_LENGTH),
    (b"\x03a\x00b", ErrorCode.BAD_FIELD),
])
def test_payload_not_fitting_its_type(payload, code):
    frame = codec.pack_frame(m.MsgType.HELLO, 4, payload)
    assert summary(run(frame)) == [(code.name, 4, 0x01, 0)]


def test_lone_marker_byte_at_a_chunk_end_is_kept():
    dec = codec.FrameDecoder()
    assert dec.feed(F_HELLO[:1]) == [] and dec.pending == 1
    assert summary(dec.feed(F_HELLO[1:])) == [("frame", 1, HELLO)]


def test_decode_of_one_frame_raises_the_first_error():
    assert codec.decode(F_POINT) == codec.Frame(7, POINT)
    for data, code in [(F_POINT[:-1], ErrorCode.BAD_LENGTH), (b"x" + F_POINT, ErrorCode.FRAMING),
                       (F_POINT + b"x", ErrorCode.FRAMING), (b"", ErrorCode.BAD_LENGTH),
                       (F_POINT + F_HELLO, ErrorCode.BAD_LENGTH)]:
        with pytest.raises(DecodeError) as info:
            codec.decode(data)
        assert info.value.code == code, data


def test_max_payload_is_checked():
    with pytest.raises(ProtocolError):
        codec.FrameDecoder(max_payload=0x10000)


# ---------------------------------------------------------------- properties

_garbage_free_of_markers = st.binary(max_size=40).map(lambda b: b.replace(b"\xa5", b""))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(_garbage_free_of_markers, any_message, st.integers(0, 0xFFFF)),
                max_size=5),
       st.integers(1, 64))
def test_every_frame_is_recovered_from_garbage_in_any_chunking(parts, chunk):
    stream = b"".join(g + codec.encode(msg, seq) for g, msg, seq in parts)
    out = summary(run(stream, chunk=chunk))
    assert [r for r in out if r[0] == "frame"] == [("frame", s, msg) for _, msg, s in parts]
    assert [r[3] for r in out if r[0] != "frame"] == [len(g) for g, _, _ in parts if g]


_stream = st.lists(
    st.one_of(st.binary(max_size=30), st.just(codec.START), st.just(F_POINT),
              st.just(F_POINT[:17]), st.just(F_HELLO[:-1] + b"\x00")),
    max_size=8).map(b"".join)


@settings(max_examples=200, deadline=None)
@given(_stream, st.lists(st.integers(1, 40), min_size=1, max_size=10))
def test_result_does_not_depend_on_chunking(data, cuts):
    dec = codec.FrameDecoder(max_payload=200)
    out, pos, i = [], 0, 0
    while pos < len(data):
        n = cuts[i % len(cuts)]
        out += dec.feed(data[pos:pos + n])
        pos, i = pos + n, i + 1
    out += dec.flush()
    assert summary(out) == summary(run(data, max_payload=200))


@settings(max_examples=3000, deadline=None)
@given(st.binary(max_size=200), st.integers(1, 50), st.integers(0, 300))
def test_fuzz_random_bytes_only_give_frames_or_protocol_errors(data, chunk, max_payload):
    data = data.replace(b"\xa5\xa5", codec.START)  # make headers frequent
    for r in run(data, max_payload=max_payload, chunk=chunk):
        assert isinstance(r, codec.Frame | DecodeError)
        if isinstance(r, DecodeError):
            assert isinstance(r, ProtocolError) and r.code in set(ErrorCode)


@settings(max_examples=2000, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 0xFF), st.binary(max_size=80)), max_size=4),
       st.integers(1, 50))
def test_fuzz_frames_with_valid_crc_and_random_payloads(frames, chunk):
    stream = b"".join(codec.pack_frame(t, 1, p) for t, p in frames)
    out = run(stream, chunk=chunk)
    assert len(out) == len(frames)  # every frame consumed whole, whatever its payload
    for r, (t, p) in zip(out, frames, strict=True):
        if isinstance(r, codec.Frame):
            assert codec.encode(r.message, 1) == codec.pack_frame(t, 1, p)
        else:
            assert r.code in {ErrorCode.UNKNOWN_TYPE, ErrorCode.BAD_LENGTH, ErrorCode.BAD_FIELD}
            assert (r.seq, r.msg_type) == (1, t)


@settings(max_examples=1000, deadline=None)
@given(st.lists(any_message, min_size=1, max_size=4),
       st.lists(st.tuples(st.integers(0, 10**4), st.integers(0, 0xFF)), max_size=6),
       st.integers(1, 50))
def test_fuzz_damaged_streams_never_raise(msgs, damage, chunk):
    stream = bytearray(b"".join(codec.encode(msg, i) for i, msg in enumerate(msgs)))
    for pos, value in damage:
        stream[pos % len(stream)] = value
    for r in run(bytes(stream), chunk=chunk):
        assert isinstance(r, codec.Frame | DecodeError)
