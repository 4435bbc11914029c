"""The line extension of the protocol: re-finds at a downstream station and a station's state.

A line server (``pathcorr serve --line``) speaks every message of
:mod:`pathcorr.interface.messages` unchanged, plus these (``docs/protocol.md``, "Lines"): a
downstream station opens its re-find step for a work object the measurement station has
measured (REFIND_BEGIN), reports each re-find's found feature point (REFIND), closes it
(REFIND_END: the station's corrections are computed), and any robot asks where a work object
stands at a station (STATION_REQUEST). A station server does not know these types and
answers them UNKNOWN_TYPE, which is how a line robot program tells the two apart.

Units as on the rest of the wire: mm and degrees, work-object frame and axes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar

from pathcorr.interface.fields import F32, NAME, TEXT, U16, U32, VEC6, Enum, Floats, Rows, wire
from pathcorr.interface.messages import MASK6, MESSAGES, MsgType, RunState

VEC3 = Floats(3)
"""Three f32: a point (mm)."""


class RefindStatus(IntEnum):
    """What became of one re-find: the robot reports FOUND or NOT_FOUND; OUTLIER is the
    server's verdict (dropped by the leave-one-out test), never sent by a robot."""

    FOUND = 0
    NOT_FOUND = 1
    OUTLIER = 2


@dataclass(frozen=True)
class RefindBegin:
    """Request: open a downstream station's re-finds of one work object (-> REFINDING)."""

    TYPE: ClassVar[MsgType] = MsgType.REFIND_BEGIN
    station: str = wire(NAME)
    """A downstream station of the line file."""
    workobject: str = wire(NAME)
    """The work object's id, as the measurement station measured it."""


@dataclass(frozen=True)
class Refind:
    """Request: one re-find's result. Reply ACK."""

    TYPE: ClassVar[MsgType] = MsgType.REFIND
    refind_no: int = wire(U16)
    refind: str = wire(NAME)
    """The re-find by number (1-based, line-file order) and/or name."""
    status: RefindStatus = wire(Enum(RefindStatus))
    """FOUND or NOT_FOUND."""
    point_mm: tuple[float, ...] = wire(VEC3)
    """The feature point found, work-object frame (0, 0, 0 when NOT_FOUND)."""


@dataclass(frozen=True)
class RefindEnd:
    """Request: every re-find is reported (-> READY); the corrections are computed. Reply ACK."""

    TYPE: ClassVar[MsgType] = MsgType.REFIND_END


@dataclass(frozen=True)
class StationRequest:
    """Request: where a work object stands at a station. Reply STATION."""

    TYPE: ClassVar[MsgType] = MsgType.STATION_REQUEST
    station: str = wire(NAME)
    """Any station of the line (the measurement station: its measurement run)."""
    workobject: str = wire(NAME)
    """The work object ("" = the station's latest)."""


@dataclass(frozen=True)
class RefindRow:
    """One re-find of a :class:`Station` reply."""

    refind_no: int = wire(U16)
    refind: str = wire(NAME)
    status: RefindStatus = wire(Enum(RefindStatus))
    norm: float = wire(F32)
    """Leave-one-out norm (chi with the re-find's rows; 0 when not used)."""
    detectable_mm: float = wire(F32)
    """The smallest gross error the outlier test flags at this re-find (0 when not used)."""


@dataclass(frozen=True)
class Station:
    """Reply to STATION_REQUEST: the work object's state at the station and its pose."""

    TYPE: ClassVar[MsgType] = MsgType.STATION
    station: str = wire(NAME)
    workobject: str = wire(NAME)
    """The work object ("" = none yet at this station)."""
    run_id: int = wire(U32)
    """The measurement run whose shape the station uses (0 = none)."""
    state: RunState = wire(Enum(RunState))
    """NONE (nothing for it here yet), COMPUTING, READY (corrections ready), FAILED."""
    pose_mm_deg: tuple[float, ...] = wire(VEC6)
    """The work object's estimated pose correction at the station, ``dX .. dRZ`` (wobj axes)."""
    sigma_mm_deg: tuple[float, ...] = wire(VEC6)
    """1-sigma of each of its six components."""
    unseen: int = wire(MASK6)
    """Pose DOFs the re-finds cannot see (taken from the fixture's prior)."""
    reason: str = wire(TEXT)
    """Why the corrections are refused or failed ("" = they are not)."""
    refinds: tuple[RefindRow, ...] = wire(Rows(RefindRow))
    """Per re-find what became of it (none at the measurement station)."""


LINE_MESSAGES: Mapping[MsgType, type] = {cls.TYPE: cls for cls in
                                         (RefindBegin, Refind, RefindEnd, StationRequest, Station)}
"""The line extension's message classes by type byte."""

ALL_MESSAGES: Mapping[MsgType, type] = {**MESSAGES, **LINE_MESSAGES}
"""Every message class a line server and the reference client know."""
