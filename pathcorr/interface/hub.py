"""What all robot sessions of one interface server share: the station and the open steps.

A :class:`Hub` holds the :class:`~pathcorr.correction.station.Station` and who owns the open training
and the open run (:mod:`pathcorr.interface.session` is one robot's session; every session of
a server talks to one hub).

Units: the wire speaks mm and degrees (poses ``X, Y, Z, A, B, C`` and corrections in
work-object axes); the station speaks m and rad, point indices from 0, offsets in each
point's training frame. Converting happens here and nowhere else.

A run outlives its connection: when the measurement robot's session ends (closed, idle,
or a new HELLO) the run collected so far stays open at the hub, owned by nobody, and a
RUN_BEGIN with the same work-object id (from any session) continues it with every point
already measured; ABORT, or a RUN_BEGIN of another work object, drops it. An open training
is dropped as the protocol says. Long work (the corrections after RUN_END) is handed to
``background``; meanwhile requests that need the station answer BUSY.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from pathcorr import __version__
from pathcorr.cell.model import ApplicationProgram, CorrectionPoint
from pathcorr.correction.station import Station
from pathcorr.errors import (
    CellError,
    NoRunError,
    OutOfOrderError,
    PathcorrError,
    ProtocolError,
    StationError,
    UnknownPointError,
    unknown_choice,
)
from pathcorr.geometry import correction_from_mm_deg, correction_to_mm_deg, pose_from_kuka, rotate_correction
from pathcorr.interface import messages as m
from pathcorr.interface.codec import MAX_PAYLOAD
from pathcorr.interface.errors import ErrorCode
from pathcorr.kinematics.configuration import Configuration

log = logging.getLogger(__name__)

SERVER_NAME = f"pathcorr {__version__}"
"""What HELLO_REPLY names the server."""
MIN_PAYLOAD = 256
"""Smallest request-payload limit a server may state in HELLO_REPLY (docs/protocol.md)."""
MEASURE_PROGRAM = "measure"
"""The measurement program's name in SELECT."""
OFFSET_SNAP = 1e-5
"""Offset components below this fraction of the largest one are float32 residue: set to 0."""
ROW_STATUS = {s.name.lower(): s for s in m.CorrectionStatus}
"""Status names of correction-table rows -> the protocol's CorrectionStatus."""

Work = Callable[[], object]
Done = Callable[[object], None]
Background = Callable[[Work, Done], None]
"""``background(work, done)``: run ``work()`` off the caller, then ``done(result or exception)``."""


class Owner(Protocol):
    """What the hub needs of a robot's session (:class:`pathcorr.interface.session.Session`):
    an owner token that names its peer and client in the log, and whose state the hub resets
    when another session takes its training or run over."""

    peer: str
    client: str
    state: m.SessionState


def run_inline(work: Work, done: Done) -> None:
    """The :data:`Background` that runs the work at once (tests, the pure layer)."""
    try:
        result = work()
    except Exception as exc:  # noqa: BLE001  (handed to done, which reports it)
        done(exc)
        return
    done(result)


def refuse(code: ErrorCode, message: str) -> ProtocolError:
    """The :class:`ProtocolError` of ``code`` with ``message`` (answered as an ERROR reply)."""
    return ProtocolError(message, int(code))


STATION_CODES: dict[type[StationError], ErrorCode] = {
    UnknownPointError: ErrorCode.UNKNOWN_POINT,
    OutOfOrderError: ErrorCode.OUT_OF_ORDER,
    NoRunError: ErrorCode.NO_RUN,
}
"""The protocol's error code of each refusal of the station."""


def refusal(exc: StationError) -> ProtocolError:
    """The station's refusal ``exc`` as the protocol's error (INTERNAL for an unmapped kind)."""
    return refuse(STATION_CODES.get(type(exc), ErrorCode.INTERNAL), str(exc))


def resolve_point(point_no: int, name: str, names: list[str], where: str) -> int:
    """0-based index of the point given by 1-based ``point_no`` and/or ``name`` (UNKNOWN_POINT)."""
    if point_no == 0 and not name:
        raise refuse(ErrorCode.UNKNOWN_POINT, f"{where}: give a point number 1..{len(names)} or a name")
    if point_no > len(names):
        raise refuse(ErrorCode.UNKNOWN_POINT, f"{where}: point number {point_no} outside 1..{len(names)}")
    if name and name not in names:
        raise refuse(ErrorCode.UNKNOWN_POINT, f"{where}: " + unknown_choice("point", name, names))
    index = point_no - 1 if point_no else names.index(name)
    if name and names[index] != name:
        raise refuse(ErrorCode.UNKNOWN_POINT,
                     f"{where}: point {point_no} is {names[index]!r}, not {name!r}")
    return index


def training_offset(point: CorrectionPoint, offset_mm_deg: tuple[float, ...]) -> np.ndarray:
    """A MEASURE_AT offset (wobj axes, mm/deg) as the station's (6,) m/rad in the training frame.

    float32 on the wire leaves relative residues of ~1e-7 in the other axes after the
    rotation; they are set back to exactly 0 (a training move runs along one DOF).
    """
    dx = rotate_correction(point.R_wobj_train.T, correction_from_mm_deg(np.array(offset_mm_deg)))
    for part in (dx[:3], dx[3:]):
        part[np.abs(part) < OFFSET_SNAP * np.abs(part).max()] = 0.0
    return dx


def wire_row(row) -> m.CorrectionRow:
    """One correction-table row (m/rad, 0-based index) as the protocol's row (mm/deg, 1-based).

    REJECTED and UNAVAILABLE rows carry zeros; a row with a non-finite value, or a status
    the protocol does not know, is sent as UNAVAILABLE (never a wild correction).
    """
    status = ROW_STATUS.get(row.status)
    values = correction_to_mm_deg(np.asarray(row.correction, dtype=float))
    sigma = float(row.sigma) * 1e3
    if status is None or not (np.all(np.isfinite(values)) and np.isfinite(sigma)):
        log.warning("row %s of status %r with correction %s, sigma %s sent as UNAVAILABLE",
                    row.name, row.status, values, sigma)
        status = m.CorrectionStatus.UNAVAILABLE
    if status in (m.CorrectionStatus.REJECTED, m.CorrectionStatus.UNAVAILABLE):
        values, sigma = np.zeros(6), 0.0
    return m.CorrectionRow(row.index + 1, row.name, status, tuple(float(v) for v in values), sigma)


@dataclass
class _OpenTraining:
    point: int
    owner: Owner
    samples: int = 0
    failed: list[str] = field(default_factory=list)


@dataclass
class _OpenRun:
    workobject: str
    run_id: int
    owner: Owner | None
    measured: set[int] = field(default_factory=set)


class Hub:
    """What every session of one server shares: the station and the open steps.

    At most one training and one run are open; the session that opens one owns it (a
    second session's TRAIN_BEGIN or RUN_BEGIN takes it over: the old owner, a robot that
    restarted on a half-open connection, is put back to READY). ``latest`` describes the
    latest run for STATUS.
    """

    def __init__(self, station: Station, max_payload: int = 1024,
                 background: Background = run_inline) -> None:
        if not MIN_PAYLOAD <= max_payload <= MAX_PAYLOAD:
            raise CellError(f"request payload limit {max_payload} outside {MIN_PAYLOAD}..{MAX_PAYLOAD} "
                            "bytes ([interface] max_packet_bytes minus the 10 frame bytes)")
        self.station = station
        self.cell = station.cell
        self.max_payload = max_payload
        self.background = background
        self.training: _OpenTraining | None = None
        self.run: _OpenRun | None = None
        self.computing = False
        last = station.runs[-1] if station.runs else None
        self.latest = (last.run_id, last.workobject, m.RunState.READY) if last else (0, "", m.RunState.NONE)
        """(run id, work object, RunState) of the latest run."""
        self.failure = ""
        self.point_names = [p.name for p in self.cell.measurement.points]
        """Names of the measurement program's correction points, in path order."""
        self._programs = {a.name: a for a in self.cell.applications}

    # ------------------------------------------------------------ ownership
    def release(self, session: Owner) -> None:
        """``session`` ends or says HELLO: drop its training, keep its run open for later."""
        if self.training is not None and self.training.owner is session:
            log.info("%s: training of %s dropped", session.peer, self.point_names[self.training.point])
            self.training = None
        if self.run is not None and self.run.owner is session:
            self.run.owner = None
            log.info("%s: run %d of %r kept open (%d of %d points measured); RUN_BEGIN %r continues it",
                     session.peer, self.run.run_id, self.run.workobject, len(self.run.measured),
                     len(self.point_names), self.run.workobject)

    def abort(self, session: Owner) -> None:
        """ABORT: drop what ``session`` has open (nothing in READY)."""
        if self.training is not None and self.training.owner is session:
            self.training = None
        if self.run is not None and self.run.owner is session:
            log.info("%s: run %d of %r dropped by ABORT", session.peer, self.run.run_id, self.run.workobject)
            self.run = None

    def _take_over(self, owner: Owner | None, session: Owner, what: str) -> None:
        if owner is not None and owner is not session:
            log.warning("%s: %s taken over from %s (client %r)", session.peer, what, owner.peer, owner.client)
            owner.state = m.SessionState.READY

    def _not_busy(self, what: str) -> None:
        if self.computing:
            run_id, workobject, _ = self.latest
            raise refuse(ErrorCode.BUSY, f"{what}: corrections of run {run_id} ({workobject}) are being "
                                         "computed; ask again")

    # ------------------------------------------------------------ training
    def train_begin(self, session: Owner, point: int, configuration: Configuration | None = None) -> None:
        """TRAIN_BEGIN of correction point ``point`` (0-based) by ``session``, trained in the
        robot ``configuration`` (None: not reported)."""
        self._not_busy("TRAIN_BEGIN")
        self.station.train_begin(point, configuration)
        if self.training is not None:
            self._take_over(self.training.owner, session, "training")
        self.training = _OpenTraining(point, session)

    def _own_training(self, session: Owner, what: str) -> _OpenTraining:
        self._not_busy(what)
        if self.training is None or self.training.owner is not session:
            raise refuse(ErrorCode.OUT_OF_ORDER, f"{what}: this session has no open training")
        return self.training

    def measure_at(self, session: Owner, offset: tuple[float, ...]) -> None:
        """MEASURE_AT: one sample at ``offset`` (mm/deg, wobj axes); a failed one fails TRAIN_END."""
        t = self._own_training(session, "MEASURE_AT")
        try:
            self.station.measure_at(training_offset(self.cell.measurement.points[t.point], offset))
        except (ProtocolError, StationError):
            raise
        except PathcorrError as exc:
            t.failed.append(str(exc))
        t.samples += 1

    def train_end(self, session: Owner) -> m.TrainResult:
        """TRAIN_END: fit the point (FAILED keeps its previous training) and say how it went."""
        t = self._own_training(session, "TRAIN_END")
        point = self.cell.measurement.points[t.point]
        self.training = None
        failed = t.failed[0] if t.failed else ""
        if failed:  # a sample failed: the station hears of it here (untrained unless trained before)
            failed = self.station.training_failed(t.point, failed)
        else:
            try:
                training = self.station.train_end()
            except (ProtocolError, StationError):
                raise
            except PathcorrError as exc:  # the station recorded it
                failed = str(exc)
        if failed:
            log.warning("%s: training of %s failed: %s", session.peer, point.name, failed)
            return m.TrainResult(t.point + 1, point.name, m.TrainStatus.FAILED, m.dof_mask(point.dofs),
                                 0, 0, 0.0, min(t.samples, 0xFFFF))
        rcond = 1.0 / training.condition if np.isfinite(training.condition) and training.condition else 0.0
        status = m.TrainStatus.ILL_POSED if training.is_ill_posed else m.TrainStatus.OK
        return m.TrainResult(t.point + 1, point.name, status, m.dof_mask(training.dofs),
                             m.dof_mask(training.ill_posed_dofs), training.rank, min(rcond, 1.0),
                             len(training.samples.offsets))

    # ------------------------------------------------------------ runs
    def run_begin(self, session: Owner, workobject: str) -> None:
        """RUN_BEGIN: continue the open run of ``workobject``, or start a new one."""
        self._not_busy("RUN_BEGIN")
        run = self.run
        if run is not None and run.workobject == workobject:
            self._take_over(run.owner, session, f"run {run.run_id}")
            run.owner = session
            log.info("%s: run %d of %r continued (%d of %d points measured)", session.peer, run.run_id,
                     workobject, len(run.measured), len(self.point_names))
            return
        run_id = self.station.run_begin(workobject)
        follow = getattr(self.station.sensor, "run_begin", None)
        if follow is not None:  # a sensor that wants to know the run (the simulator's world)
            follow(workobject, self.station)
        if run is not None:
            log.warning("%s: run %d of %r dropped for a run of %r", session.peer, run.run_id,
                        run.workobject, workobject)
            self._take_over(run.owner, session, f"run {run.run_id}")
        self.run = _OpenRun(workobject, run_id, session)

    def _own_run(self, session: Owner, what: str) -> _OpenRun:
        if self.run is None or self.run.owner is not session:
            raise refuse(ErrorCode.OUT_OF_ORDER, f"{what}: this session has no open run")
        return self.run

    def measure_point(self, session: Owner, point: int, pose_mm_deg: tuple[float, ...],
                      trigger: int, configuration: Configuration | None = None) -> None:
        """MEASURE_POINT: the pose reported at trigger ``trigger`` at ``point`` (0-based), as
        the wire gives it (``X, Y, Z, A, B, C`` in mm, deg, work-object frame), passed in the
        robot ``configuration`` (None: not reported)."""
        run = self._own_run(session, "MEASURE_POINT")
        self.station.measure_point(point, pose_from_kuka(np.array(pose_mm_deg)), trigger, configuration)
        run.measured.add(point)

    def run_end(self, session: Owner) -> None:
        """RUN_END: every point measured? Then compute the corrections in the background."""
        run = self._own_run(session, "RUN_END")
        missing = [n for i, n in enumerate(self.point_names)
                   if i not in run.measured and i not in self.station.untrained]
        if missing:
            more = f" (+{len(missing) - 4} more)" if len(missing) > 4 else ""
            raise refuse(ErrorCode.OUT_OF_ORDER, f"RUN_END: not measured: {', '.join(missing[:4])}{more}")
        self.run = None
        self.computing = True
        self.latest = (run.run_id, run.workobject, m.RunState.COMPUTING)
        self.background(self.station.run_end, self._run_done)

    def _run_done(self, result: object) -> None:
        self.computing = False
        run_id, workobject, _ = self.latest
        if isinstance(result, BaseException):
            self.failure = f"{type(result).__name__}: {result}"
            self.latest = (run_id, workobject, m.RunState.FAILED)
            log.error("run %d of %r failed: %s", run_id, workobject, self.failure)
            return
        self.latest = (result.run_id, result.workobject, m.RunState.READY)
        log.info("run %d of %r: corrections ready for %s", result.run_id, result.workobject,
                 ", ".join(sorted(result.tables)) or "no program")

    # ------------------------------------------------------------ corrections
    def _program(self, robot: str, program: str) -> ApplicationProgram:
        robots = [r.name for r in self.cell.robots]
        if robot not in robots:
            raise refuse(ErrorCode.UNKNOWN_ROBOT, unknown_choice("robot", robot, robots))
        own = [a.name for a in self.cell.applications if a.robot == robot]
        if not program:
            if len(own) != 1:
                raise refuse(ErrorCode.UNKNOWN_PROGRAM,
                             f"robot {robot} has {len(own)} programs ({', '.join(own)}): name one")
            program = own[0]
        if program not in self._programs:
            raise refuse(ErrorCode.UNKNOWN_PROGRAM, unknown_choice("program", program, list(self._programs)))
        if program not in own:
            owner = self._programs[program].robot
            raise refuse(ErrorCode.UNKNOWN_PROGRAM,
                         f"program {program} is {owner}'s; {robot} has: {', '.join(own)}")
        return self._programs[program]

    def finished_run(self, workobject: str):
        """The finished run of ``workobject`` ("" = the latest): BUSY while computing, NO_RUN
        if it failed or there is none (CORRECTIONS_REQUEST and LOCATION_REQUEST)."""
        run_id, latest_wobj, state = self.latest
        if not workobject or workobject == latest_wobj:
            if state == m.RunState.COMPUTING:
                raise refuse(ErrorCode.BUSY,
                             f"corrections of run {run_id} ({latest_wobj}) are being computed")
            if state == m.RunState.FAILED:
                raise refuse(ErrorCode.NO_RUN, f"run {run_id} ({latest_wobj}) failed: {self.failure}")
        run = self.station.finished_run(workobject)  # older runs: from the archive
        if run is not None:
            return run
        raise refuse(ErrorCode.NO_RUN, f"no finished run of {workobject!r}" if workobject
                     else "no finished measurement run yet")

    def corrections(self, req: m.CorrectionsRequest) -> m.Corrections:
        """The CORRECTIONS reply: a program's table of the requested run, all rows or one."""
        program = self._program(req.robot, req.program)
        index = None
        if req.point_no or req.point:
            index = resolve_point(req.point_no, req.point, [p.name for p in program.points],
                                  f"program {program.name}")
        run = self.finished_run(req.workobject)
        table = run.tables.get(program.name)
        if table is None:
            raise refuse(ErrorCode.NO_RUN, f"run {run.run_id} has no corrections for program {program.name}")
        if table.robot != req.robot:
            raise refuse(ErrorCode.UNKNOWN_ROBOT, f"the corrections of {program.name} are for {table.robot}")
        rows = tuple(wire_row(r) for r in table.rows if index is None or r.index == index)
        if index is not None and not rows:
            rows = (m.CorrectionRow(index + 1, program.points[index].name, m.CorrectionStatus.UNAVAILABLE,
                                    (0.0,) * 6, 0.0),)
        return m.Corrections(req.robot, table.frame, run.workobject, run.run_id, rows)
