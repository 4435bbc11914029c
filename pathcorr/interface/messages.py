"""Messages of the robot-interface protocol, their registry and the session state machine.

Each message is a frozen dataclass; its fields, in wire order, carry their wire types
(:mod:`pathcorr.interface.fields`) and its ``TYPE`` is the message-type byte. Units are
those of the robot programmer, named in the fields: ``pose_mm_deg`` is ``X, Y, Z`` (mm),
``A, B, C`` (deg, KUKA Z-Y'-X'': ``R = Rz(A) Ry(B) Rx(C)``) of the TCP in the work-object
frame; ``offset_mm_deg`` and ``correction_mm_deg`` are correction 6-vectors
``dX, dY, dZ`` (mm), ``dRX, dRY, dRZ`` (deg, rotation vector) in a named frame, the
rotation about the point itself (``pathcorr.geometry.apply_correction`` after
``correction_from_mm_deg``). Point numbers count from 1 in path order; 0 = not given.

The robot is the master: requests have types below 0x80; every request gets exactly one
reply (:data:`REPLY_TO`, or :class:`ErrorReply`). ``docs/protocol.md`` is the reference.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar

from pathcorr.errors import ProtocolError, unknown_choice
from pathcorr.geometry import DOF_NAMES
from pathcorr.interface.errors import ErrorCode
from pathcorr.interface.fields import F32, NAME, TEXT, U8, U16, U32, VEC6, Enum, Rows, UInt, wire

PROTOCOL_VERSION = 1
"""The protocol version this module speaks (header byte 2)."""

MASK6 = UInt(1, 0x3F)
"""A DOF bit mask: bit i set for ``DOF_NAMES[i]`` (x = bit 0 ... rz = bit 5)."""


class MsgType(IntEnum):
    """Message-type byte. Requests < 0x80; a data reply is its request's type + 0x80."""

    HELLO = 0x01
    SELECT = 0x02
    STATUS_REQUEST = 0x03
    ABORT = 0x04
    TRAIN_BEGIN = 0x10
    MEASURE_AT = 0x11
    TRAIN_END = 0x12
    RUN_BEGIN = 0x20
    MEASURE_POINT = 0x21
    RUN_END = 0x22
    CORRECTIONS_REQUEST = 0x30
    LOCATION_REQUEST = 0x31
    REFIND_BEGIN = 0x40
    REFIND = 0x41
    REFIND_END = 0x42
    STATION_REQUEST = 0x43
    ACK = 0x80
    HELLO_REPLY = 0x81
    STATUS = 0x83
    TRAIN_RESULT = 0x92
    CORRECTIONS = 0xB0
    LOCATION = 0xB1
    STATION = 0xC3
    ERROR = 0xFF


class SessionState(IntEnum):
    """State of one session (a TCP connection, or a serial line since its last HELLO)."""

    IDLE = 0
    READY = 1
    TRAINING = 2
    MEASURING = 3
    REFINDING = 4
    """A line station's re-finds are open (line servers only, ``pathcorr.interface.line_messages``)."""


class TrainStatus(IntEnum):
    """Outcome of training one point."""

    OK = 0
    ILL_POSED = 1
    FAILED = 2


class RunState(IntEnum):
    """State of the latest measurement run's corrections."""

    NONE = 0
    COMPUTING = 1
    READY = 2
    FAILED = 3


class CorrectionStatus(IntEnum):
    """Status of one correction row; what the robot does with it is in docs/protocol.md."""

    OK = 0
    CLIPPED = 1
    REJECTED = 2
    FLAGGED = 3
    PREDICTED = 4
    UNAVAILABLE = 5


@dataclass(frozen=True)
class Hello:
    """Request: open the session (legal in every state; -> READY). Reply HELLO_REPLY."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO
    client: str = wire(NAME)
    """The robot controller's name (the robot's name in the cell file, or any id)."""


@dataclass(frozen=True)
class HelloReply:
    """Reply to HELLO."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO_REPLY
    server: str = wire(NAME)
    """Server software name and version."""
    max_payload: int = wire(U16)
    """Largest request payload (bytes) the server accepts."""


@dataclass(frozen=True)
class Select:
    """Request: select the cell and program the following requests refer to. Reply ACK."""

    TYPE: ClassVar[MsgType] = MsgType.SELECT
    cell: str = wire(NAME)
    program: str = wire(NAME)
    """A program of the cell file (``[programs.<name>]``): ``measure`` or an application's."""


@dataclass(frozen=True)
class StatusRequest:
    """Request: the session's and the server's state (every state). Reply STATUS."""

    TYPE: ClassVar[MsgType] = MsgType.STATUS_REQUEST


@dataclass(frozen=True)
class Status:
    """Reply to STATUS_REQUEST."""

    TYPE: ClassVar[MsgType] = MsgType.STATUS
    state: SessionState = wire(Enum(SessionState))
    cell: str = wire(NAME)
    """Selected cell ("" = none)."""
    program: str = wire(NAME)
    """Selected program ("" = none)."""
    run_id: int = wire(U32)
    """Latest measurement run (0 = none)."""
    workobject: str = wire(NAME)
    """Work-object id of the latest run ("" = none)."""
    run_state: RunState = wire(Enum(RunState))


@dataclass(frozen=True)
class Abort:
    """Request: drop an open training or run (-> READY). Reply ACK."""

    TYPE: ClassVar[MsgType] = MsgType.ABORT


@dataclass(frozen=True)
class Ack:
    """Reply: the request was accepted and done."""

    TYPE: ClassVar[MsgType] = MsgType.ACK
    request_type: int = wire(U8)
    """Type byte of the acknowledged request."""


@dataclass(frozen=True)
class TrainBegin:
    """Request: start training one point of the selected program (-> TRAINING)."""

    TYPE: ClassVar[MsgType] = MsgType.TRAIN_BEGIN
    point_no: int = wire(U16)
    point: str = wire(NAME)
    config: str = wire(NAME, absent="")
    """The robot configuration the point is trained in (``Configuration.wire``); "" = not reported."""


@dataclass(frozen=True)
class MeasureAt:
    """Request: one training measurement at an elemental offset. Reply ACK."""

    TYPE: ClassVar[MsgType] = MsgType.MEASURE_AT
    offset_mm_deg: tuple[float, ...] = wire(VEC6)
    """Commanded elemental offset from the nominal pose (all zero = the nominal sample)."""
    pose_mm_deg: tuple[float, ...] = wire(VEC6)
    """TCP pose the robot had at the trigger, work-object frame."""
    trigger: int = wire(U32)
    """The robot's trigger-pulse counter for this measurement."""


@dataclass(frozen=True)
class TrainEnd:
    """Request: finish the point's training (-> READY). Reply TRAIN_RESULT."""

    TYPE: ClassVar[MsgType] = MsgType.TRAIN_END


@dataclass(frozen=True)
class TrainResult:
    """Reply to TRAIN_END: how well the point's DOFs can be corrected."""

    TYPE: ClassVar[MsgType] = MsgType.TRAIN_RESULT
    point_no: int = wire(U16)
    point: str = wire(NAME)
    status: TrainStatus = wire(Enum(TrainStatus))
    trained_dofs: int = wire(MASK6)
    ill_posed_dofs: int = wire(MASK6)
    """Trained DOFs the sensor cannot see (or only ill-conditioned): not corrected."""
    rank: int = wire(U8)
    rcond: float = wire(F32)
    """Reciprocal condition number of S per elemental move, 0..1 (0 = rank deficient)."""
    samples: int = wire(U16)


@dataclass(frozen=True)
class RunBegin:
    """Request: start the measurement run of one work object (-> MEASURING)."""

    TYPE: ClassVar[MsgType] = MsgType.RUN_BEGIN
    workobject: str = wire(NAME)
    """Id of the work object (body number, serial)."""


@dataclass(frozen=True)
class MeasurePoint:
    """Request: the robot triggered the sensor at a correction point. Reply ACK."""

    TYPE: ClassVar[MsgType] = MsgType.MEASURE_POINT
    point_no: int = wire(U16)
    point: str = wire(NAME)
    pose_mm_deg: tuple[float, ...] = wire(VEC6)
    """TCP pose the robot had at the trigger, work-object frame."""
    trigger: int = wire(U32)
    config: str = wire(NAME, absent="")
    """The robot configuration it passed the point in (``Configuration.wire``); "" = not reported."""


@dataclass(frozen=True)
class RunEnd:
    """Request: the run is complete (-> READY); corrections are computed. Reply ACK."""

    TYPE: ClassVar[MsgType] = MsgType.RUN_END


@dataclass(frozen=True)
class CorrectionsRequest:
    """Request: corrections of a robot's program (all points, or one). Reply CORRECTIONS."""

    TYPE: ClassVar[MsgType] = MsgType.CORRECTIONS_REQUEST
    robot: str = wire(NAME)
    program: str = wire(NAME)
    """Application program ("" = the robot's only program)."""
    workobject: str = wire(NAME)
    """Work-object id of the run ("" = the latest run)."""
    point_no: int = wire(U16)
    point: str = wire(NAME)
    """One point by number or name; 0 and "" = all points."""


@dataclass(frozen=True)
class CorrectionRow:
    """One row of a :class:`Corrections` reply."""

    point_no: int = wire(U16)
    point: str = wire(NAME)
    status: CorrectionStatus = wire(Enum(CorrectionStatus))
    correction_mm_deg: tuple[float, ...] = wire(VEC6)
    sigma_mm: float = wire(F32)
    """Predicted 1-sigma of the corrected position (largest principal axis), mm."""


@dataclass(frozen=True)
class Corrections:
    """Reply to CORRECTIONS_REQUEST: one row per point, in path order."""

    TYPE: ClassVar[MsgType] = MsgType.CORRECTIONS
    robot: str = wire(NAME)
    frame: str = wire(NAME)
    """Frame whose axes the corrections are expressed in (``wobj``, ``base``, ...)."""
    workobject: str = wire(NAME)
    run_id: int = wire(U32)
    rows: tuple[CorrectionRow, ...] = wire(Rows(CorrectionRow))


class LocationStatus(IntEnum):
    """Whether a run's work-object pose correction (LOCATION) may be used to shift a program."""

    OK = 0
    FLAGGED = 1
    """The run's residuals do not fit the noise model (its consistency check): the values are
    the estimate, their sigmas may be too small."""
    UNUSABLE = 2
    """No usable pose correction (the run was refused, or its estimate is not finite): values 0."""


@dataclass(frozen=True)
class LocationRequest:
    """Request: a run's work-object pose correction, as a program frame shift. Reply LOCATION."""

    TYPE: ClassVar[MsgType] = MsgType.LOCATION_REQUEST
    workobject: str = wire(NAME)
    """Work-object id of the run ("" = the latest run)."""


@dataclass(frozen=True)
class Location:
    """Reply to LOCATION_REQUEST: the run's work-object pose correction ``T`` (a nominal point
    ``p`` of the work object is at ``T p``), the frame shift a robot applies to its program."""

    TYPE: ClassVar[MsgType] = MsgType.LOCATION
    workobject: str = wire(NAME)
    run_id: int = wire(U32)
    status: LocationStatus = wire(Enum(LocationStatus))
    shift_mm_deg: tuple[float, ...] = wire(VEC6)
    """``dX, dY, dZ, dRX, dRY, dRZ`` in work-object axes, the rotation vector about the
    work-object origin: ``p' = Rot(r) p + d``, ``R' = Rot(r) R`` (zeros when UNUSABLE)."""
    sigma_mm_deg: tuple[float, ...] = wire(VEC6)
    """1-sigma of each of the six (zeros when UNUSABLE)."""
    reason: str = wire(TEXT)
    """Why it is FLAGGED or UNUSABLE ("" = OK)."""


@dataclass(frozen=True)
class ErrorReply:
    """Reply: the request failed (or a frame was rejected); the state is unchanged."""

    TYPE: ClassVar[MsgType] = MsgType.ERROR
    code: ErrorCode = wire(Enum(ErrorCode))
    request_type: int = wire(U8)
    """Type byte of the request answered (0 if it could not be read)."""
    text: str = wire(TEXT)


Message = (Hello | HelloReply | Select | StatusRequest | Status | Abort | Ack | TrainBegin
           | MeasureAt | TrainEnd | TrainResult | RunBegin | MeasurePoint | RunEnd
           | CorrectionsRequest | Corrections | LocationRequest | Location | ErrorReply)

MESSAGES: Mapping[MsgType, type] = {cls.TYPE: cls for cls in Message.__args__}
"""Every message class of a station server by its type byte (the line's, which a station server
answers UNKNOWN_TYPE: :data:`pathcorr.interface.line_messages.ALL_MESSAGES`)."""

REPLY_TO: Mapping[MsgType, MsgType] = {
    MsgType.HELLO: MsgType.HELLO_REPLY,
    MsgType.SELECT: MsgType.ACK,
    MsgType.STATUS_REQUEST: MsgType.STATUS,
    MsgType.ABORT: MsgType.ACK,
    MsgType.TRAIN_BEGIN: MsgType.ACK,
    MsgType.MEASURE_AT: MsgType.ACK,
    MsgType.TRAIN_END: MsgType.TRAIN_RESULT,
    MsgType.RUN_BEGIN: MsgType.ACK,
    MsgType.MEASURE_POINT: MsgType.ACK,
    MsgType.RUN_END: MsgType.ACK,
    MsgType.CORRECTIONS_REQUEST: MsgType.CORRECTIONS,
    MsgType.LOCATION_REQUEST: MsgType.LOCATION,
    MsgType.REFIND_BEGIN: MsgType.ACK,
    MsgType.REFIND: MsgType.ACK,
    MsgType.REFIND_END: MsgType.ACK,
    MsgType.STATION_REQUEST: MsgType.STATION,
}
"""The success reply of every request (the line's too); any request may instead get an ERROR."""

_S = SessionState
TRANSITIONS: Mapping[tuple[SessionState, MsgType], SessionState] = {
    **{(s, MsgType.HELLO): _S.READY for s in _S},
    **{(s, MsgType.STATUS_REQUEST): s for s in _S},
    **{(s, MsgType.ABORT): _S.READY for s in (_S.READY, _S.TRAINING, _S.MEASURING, _S.REFINDING)},
    (_S.READY, MsgType.SELECT): _S.READY,
    (_S.READY, MsgType.TRAIN_BEGIN): _S.TRAINING,
    (_S.TRAINING, MsgType.MEASURE_AT): _S.TRAINING,
    (_S.TRAINING, MsgType.TRAIN_END): _S.READY,
    (_S.READY, MsgType.RUN_BEGIN): _S.MEASURING,
    (_S.MEASURING, MsgType.MEASURE_POINT): _S.MEASURING,
    (_S.MEASURING, MsgType.RUN_END): _S.READY,
    (_S.READY, MsgType.CORRECTIONS_REQUEST): _S.READY,
    (_S.READY, MsgType.LOCATION_REQUEST): _S.READY,
    (_S.READY, MsgType.REFIND_BEGIN): _S.REFINDING,
    (_S.REFINDING, MsgType.REFIND): _S.REFINDING,
    (_S.REFINDING, MsgType.REFIND_END): _S.READY,
    (_S.READY, MsgType.STATION_REQUEST): _S.READY,
}
"""(state, request) -> state after a successful reply; pairs not listed are OUT_OF_ORDER.

A request answered with an ERROR leaves the state unchanged."""

LEGAL_IN_STATE: Mapping[SessionState, frozenset[MsgType]] = {
    s: frozenset(t for (s2, t) in TRANSITIONS if s2 == s) for s in SessionState
}
"""The requests legal in each state (derived from :data:`TRANSITIONS`)."""


def next_state(state: SessionState, msg_type: int) -> SessionState:
    """The session state after a successful reply to ``msg_type`` received in ``state``.

    Raises ProtocolError(OUT_OF_ORDER) naming the requests legal in ``state``.
    """
    state = SessionState(state)
    try:
        return TRANSITIONS[(state, MsgType(msg_type))]
    except (KeyError, ValueError):
        legal = sorted(t.name for t in LEGAL_IN_STATE[state])
        got = MsgType(msg_type).name if msg_type in set(MsgType) else f"0x{msg_type:02X}"
        raise ProtocolError(
            f"{got} is not legal in state {state.name}; legal there: {', '.join(legal)}",
            ErrorCode.OUT_OF_ORDER,
        ) from None


def dof_mask(dofs: Iterable[str]) -> int:
    """Bit mask of DOF names (bit i = ``DOF_NAMES[i]``)."""
    mask = 0
    for d in dofs:
        if d not in DOF_NAMES:
            raise ProtocolError(unknown_choice("DOF", d, DOF_NAMES), ErrorCode.BAD_FIELD)
        mask |= 1 << DOF_NAMES.index(d)
    return mask


def dofs_of_mask(mask: int) -> tuple[str, ...]:
    """DOF names of a bit mask, in ``DOF_NAMES`` order."""
    return tuple(d for i, d in enumerate(DOF_NAMES) if mask >> i & 1)
