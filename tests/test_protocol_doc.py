"""docs/protocol.md against the code: hex examples byte for byte, and every table.

The examples below are the ones the page shows; each appears there as an annotated hex
dump (``<!-- example: NAME -->``, bytes left of ``|``), which must decode to the message
listed here and be what the encoder writes. The page's enum, layout and state tables are
parsed and compared with the code, so neither can change without the other.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from pathcorr import geometry
from pathcorr.interface import codec, fields
from pathcorr.interface import line_messages as lm
from pathcorr.interface import messages as m
from pathcorr.interface.errors import DecodeError, ErrorCode

DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"

EXAMPLES: dict[str, tuple[int, m.Message]] = {
    "hello": (1, m.Hello("kr16-meas")),
    "hello-reply": (1, m.HelloReply("pathcorr 0.1.0", 1024)),
    "select": (2, m.Select("biw-side-panel", "measure")),
    "ack-select": (2, m.Ack(m.MsgType.SELECT)),
    "train-begin": (3, m.TrainBegin(1, "S01")),
    "measure-at": (4, m.MeasureAt((0.0, 4.0, 0.0, 0.0, 0.0, 0.0),
                                  (1250.5, -310.25, 842.0, 90.0, 0.0, 180.0), 17)),
    "train-end": (5, m.TrainEnd()),
    "train-result": (5, m.TrainResult(1, "S01", m.TrainStatus.ILL_POSED, 0b001110, 0b001000,
                                      2, 0.0, 7)),
    "run-begin": (6, m.RunBegin("WBX-000123")),
    "measure-point": (7, m.MeasurePoint(1, "S01", (1250.75, -309.5, 841.25, 90.0, 0.0, 180.0),
                                        18)),
    "run-end": (8, m.RunEnd()),
    "corrections-request": (9, m.CorrectionsRequest("weld1", "", "WBX-000123", 0, "")),
    "corrections": (9, m.Corrections("weld1", "wobj", "WBX-000123", 7, (
        m.CorrectionRow(1, "WS01", m.CorrectionStatus.OK,
                        (0.25, -0.5, 0.125, 0.0, 0.0, 0.0625), 0.0625),
        m.CorrectionRow(2, "WS02", m.CorrectionStatus.FLAGGED,
                        (0.5, -1.75, 0.0, 0.0, 0.0, 0.0), 1.5),
    ))),
    "status-request": (10, m.StatusRequest()),
    "status": (10, m.Status(m.SessionState.READY, "biw-side-panel", "measure", 7, "WBX-000123",
                            m.RunState.READY)),
    "out-of-order": (11, m.ErrorReply(ErrorCode.OUT_OF_ORDER, m.MsgType.MEASURE_POINT,
                                      "MEASURE_POINT is not legal in state READY")),
    # pre-locating (docs/protocol.md, after the worked session)
    "location-request": (12, m.LocationRequest("WBX-000123/locate")),
    "location": (12, m.Location("WBX-000123/locate", 6, m.LocationStatus.OK,
                                (2.5, -1.25, 0.75, 0.0625, -0.03125, 0.125),
                                (0.25, 0.1875, 0.125, 0.015625, 0.015625, 0.0078125), "")),
    # the line session (docs/protocol.md, "Lines")
    "select-station": (2, m.Select("respot", "weld")),
    "refind-begin": (3, lm.RefindBegin("respot", "WBX-000123")),
    "refind": (4, lm.Refind(1, "T1", lm.RefindStatus.FOUND, (99.5, 10.25, 0.375))),
    "refind-not-found": (5, lm.Refind(2, "T2", lm.RefindStatus.NOT_FOUND, (0.0, 0.0, 0.0))),
    "refind-end": (10, lm.RefindEnd()),
    "station-request": (11, lm.StationRequest("respot", "WBX-000123")),
    "station": (11, lm.Station("respot", "WBX-000123", 7, m.RunState.READY,
                               (0.25, -0.5, 0.75, 0.0625, 0.0, -0.125),
                               (0.125, 0.125, 0.0625, 0.015625, 0.015625, 0.03125), 0, "",
                               (lm.RefindRow(1, "T1", lm.RefindStatus.FOUND, 0.5, 4.5),
                                lm.RefindRow(2, "T2", lm.RefindStatus.NOT_FOUND, 0.0, 0.0)))),
    "not-measured": (12, m.ErrorReply(ErrorCode.NOT_MEASURED, m.MsgType.REFIND_BEGIN,
                                      "REFIND_BEGIN: WBX-000999: never measured here (or forgotten)")),
}
"""Example name -> (sequence number, message), in the order of the page's transcript."""

REJECTED: dict[str, tuple[ErrorCode, int]] = {
    "bad-crc": (ErrorCode.BAD_CRC, 7),
}
"""Rejected example name -> (error code, sequence number in its header)."""


def _doc() -> str:
    return DOC.read_text(encoding="utf-8")


def _dumps(kind: str) -> dict[str, bytes]:
    """Hex dumps marked ``<!-- KIND: NAME -->``: bytes left of ``|`` in the next text block."""
    out = {}
    for name, block in re.findall(rf"<!-- {kind}: ([\w-]+) -->\s*```text\n(.*?)```", _doc(),
                                  re.S):
        out[name] = bytes.fromhex(" ".join(line.split("|")[0] for line in block.splitlines()))
    return out


def _table(marker: str) -> list[list[str]]:
    """Rows (cells stripped of backticks) of the markdown table after ``<!-- marker -->``."""
    after = _doc().split(f"<!-- {marker} -->", 1)
    assert len(after) == 2, f"docs/protocol.md has no <!-- {marker} --> table"
    rows = []
    for line in after[1].lstrip().splitlines():
        if not line.startswith("|"):
            break
        cells = [c.strip().replace("`", "") for c in line.strip().strip("|").split("|")]
        if not set("".join(cells)) <= set("-: "):
            rows.append(cells)
    return rows[1:]


def test_every_example_is_in_the_doc_and_nothing_else():
    assert set(_dumps("example")) == set(EXAMPLES)
    assert set(_dumps("rejected")) == set(REJECTED)


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_doc_example_decodes_and_encodes_byte_for_byte(name):
    seq, msg = EXAMPLES[name]
    data = _dumps("example")[name]
    assert codec.decode(data) == codec.Frame(seq, msg)
    assert codec.encode(msg, seq) == data


@pytest.mark.parametrize("name", sorted(REJECTED))
def test_doc_rejected_example_gives_its_error(name):
    code, seq = REJECTED[name]
    with pytest.raises(DecodeError) as info:
        codec.decode(_dumps("rejected")[name])
    assert (info.value.code, info.value.seq) == (code, seq)


@pytest.mark.parametrize("enum", [m.MsgType, ErrorCode, m.SessionState, m.TrainStatus,
                                  m.RunState, m.CorrectionStatus, m.LocationStatus, lm.RefindStatus])
def test_doc_enum_table_matches_code(enum):
    rows = _table(f"enum: {enum.__name__}")
    assert [(int(r[0], 0), r[1]) for r in rows] == [(e.value, e.name) for e in enum]


def test_doc_reply_column_matches_reply_table():
    rows = _table("enum: MsgType")
    replies = {r[1]: r[3] for r in rows if int(r[0], 0) < 0x80}
    assert replies == {t.name: f"{m.REPLY_TO[t].name} or ERROR" for t in m.REPLY_TO}


def _doc_type(kind) -> str:
    if isinstance(kind, fields.Enum):
        return f"u8 {kind.cls.__name__}"
    if isinstance(kind, fields.Rows):
        return f"rows {kind.cls.__name__}"
    if isinstance(kind, fields.Text):
        return {32: "name", 80: "text"}[kind.max_len]
    if isinstance(kind, fields.Floats):
        return "f32" if kind.count == 1 else f"f32[{kind.count}]"
    if kind is m.MASK6:
        return "u8 mask"
    return f"u{8 * kind.size}"


@pytest.mark.parametrize("cls", [*lm.ALL_MESSAGES.values(), m.CorrectionRow, lm.RefindRow],
                         ids=lambda c: c.__name__)
def test_doc_layout_table_matches_code(cls):
    layout = fields.layout(cls)
    if not layout:
        assert f"<!-- layout: {cls.__name__} --> (no payload)" in _doc()
        return
    rows = _table(f"layout: {cls.__name__}")
    assert [(r[0], r[1]) for r in rows] == [(name, _doc_type(k)) for name, k in layout]


def test_doc_state_table_matches_transitions():
    rows = _table("table: transitions")
    header = [s.name for s in m.SessionState]
    documented = {}
    for r in rows:
        assert len(r) == 1 + len(header), r
        for state, cell in zip(header, r[1:], strict=True):
            if cell != "-":
                documented[(m.SessionState[state], m.MsgType[r[0]])] = m.SessionState[cell]
    assert documented == dict(m.TRANSITIONS)
    assert {r[0] for r in rows} == {t.name for t in m.REPLY_TO}


def test_doc_states_the_crc_check_value():
    assert "0x29B1" in _doc()
    assert codec.crc16(b"123456789") == 0x29B1


def test_doc_timeouts_table_matches_code():
    rows = _table("table: timeouts")
    assert {r[0]: float(r[1]) for r in rows} == {
        name: float(getattr(codec, name))
        for name in ("REPLY_TIMEOUT_S", "RETRANSMISSIONS", "INTER_BYTE_TIMEOUT_S", "BUSY_RETRY_S")}


def test_doc_orientation_check_values():
    R = geometry.rotation_from_kuka_abc(np.array([30.0, 20.0, 10.0]))
    q = geometry.abb_quaternion_from_rotation(R)
    doc = _doc()
    assert "q1, q2, q3, q4 = " + ", ".join(f"{v:.6f}" for v in q) in doc
    for row in R:
        assert "(" + ", ".join(f"{v:.6f}" for v in row) + ")" in doc


def test_doc_first_order_rotation_bound():
    """Rz(dRZ) Ry(dRY) Rx(dRX) differs from Rot(r) by less than |r|^2 / 2 (docs, KRL)."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        r = rng.normal(size=3)
        r *= np.radians(rng.uniform(0.1, 5.0)) / np.linalg.norm(r)
        approx = geometry.rot_z(r[2]) @ geometry.rot_y(r[1]) @ geometry.rot_x(r[0])
        err = np.linalg.norm(geometry.log_so3(approx.T @ geometry.exp_so3(r)))
        assert err < np.linalg.norm(r) ** 2 / 2
    assert np.degrees(np.radians(2.0) ** 2 / 2) == pytest.approx(0.035, abs=5e-4)


def test_doc_exact_kuka_abc_of_a_rotation_vector():
    """The doc's M and ATAN2 formulas give the A, B, C of Rot(r)."""
    r = np.radians([1.5, -2.0, 0.7])
    th = np.linalg.norm(r)
    k1, k2, k3 = r / th
    ct, st_, vt = np.cos(th), np.sin(th), 1 - np.cos(th)
    M11, M21, M31 = ct + k1 * k1 * vt, k3 * st_ + k1 * k2 * vt, -k2 * st_ + k1 * k3 * vt
    M32, M33 = k1 * st_ + k2 * k3 * vt, ct + k3 * k3 * vt
    abc = np.degrees([np.arctan2(M21, M11), np.arctan2(-M31, np.hypot(M11, M21)),
                      np.arctan2(M32, M33)])
    np.testing.assert_allclose(geometry.rotation_from_kuka_abc(abc), geometry.exp_so3(r),
                               atol=1e-12)


def test_doc_float32_resolution_claims():
    um = {v: float(np.spacing(np.float32(v))) * 1e3 for v in (20.0, 1000.0, 2000.0)}
    assert round(um[1000.0], 3) == 0.061 and round(um[2000.0], 3) == 0.122
    assert round(um[20.0], 3) == 0.002 and um[2000.0] / 2 < 0.07
    deg = float(np.spacing(np.float32(180.0)))
    assert round(deg, 6) == 1.5e-5 and round(np.radians(deg) * 1e6, 2) == 0.27
    assert "0.061 um at 1000 mm" in _doc() and "1.5e-5 deg at 180 deg" in _doc()
