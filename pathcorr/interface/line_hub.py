"""What all robot sessions of a line server share: the measurement station and each station's work.

A :class:`LineHub` holds the measurement station's :class:`~pathcorr.interface.hub.Hub` (its
trainings and runs, served to the measurement robot exactly as a station server does), what
became of every work object it measured (:class:`Measured`), each downstream station's open
re-find step and its finished results (:class:`StationResult`). The work-object id is the
key down the line: a downstream station's REFIND_BEGIN names a work object the measurement
station measured; its re-finds and that measurement give the station's tables
(:func:`pathcorr.line.station_run.solve_station`, the computation the in-process line job
runs), computed in the background; its robots fetch them with CORRECTIONS_REQUEST.

A work object never measured, or whose measurement run failed or was refused, is
NOT_MEASURED at every downstream station; its re-finds are never combined with another work
object's shape. An open re-find step outlives its session as a run does (REFIND_BEGIN of the
same station and work object from any session continues it). The hub keeps the last
``[interface] runs_in_memory`` work objects per station. Wire units (mm, deg) are converted
here, as in :mod:`pathcorr.interface.hub`.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from estimation.line import LineSettings, StationEstimate
from pathcorr.cell.model import ApplicationProgram
from pathcorr.correction.pipeline import RunResult
from pathcorr.correction.station import Station
from pathcorr.errors import unknown_choice
from pathcorr.interface import messages as m
from pathcorr.interface.errors import ErrorCode
from pathcorr.interface.hub import Background, Hub, Owner, refuse, resolve_point, run_inline, wire_row
from pathcorr.line.model import Line
from pathcorr.line.model import Station as LineStation
from pathcorr.line.refinds import refind_set
from pathcorr.line.station_run import carried, solve_station, upstream_refusal

log = logging.getLogger(__name__)

MAX_REFIND_OFFSET = 0.05
"""m: a found point farther than this from its nominal is refused (BAD_FIELD: a wrong frame or
unit, not a placement error)."""


class MeasurementHub(Hub):
    """The measurement station's hub on a line: it tells the line of every finished or failed
    run (``on_done(run_id, workobject, result or exception)``), and a sensor source with a
    ``begin(workobject)`` (the simulated line's) hears which work object a new run measures."""

    def __init__(self, station: Station, max_payload: int, background: Background,
                 on_done: Callable[[int, str, object], None]) -> None:
        super().__init__(station, max_payload, background)
        self._on_done = on_done

    def run_begin(self, session: Owner, workobject: str) -> None:
        continued = self.run is not None and self.run.workobject == workobject
        super().run_begin(session, workobject)
        begin = getattr(self.station.sensor, "begin", None)
        if not continued and begin is not None:
            begin(workobject)

    def _run_done(self, result: object) -> None:
        run_id, workobject, _ = self.latest
        super()._run_done(result)
        self._on_done(run_id, workobject, result)


@dataclass(frozen=True)
class Measured:
    """What the measurement station made of one work object: ``result`` (None: the run failed)
    and why it is not usable down the line (``reason``, "" when it is)."""

    run_id: int
    workobject: str
    result: RunResult | None
    reason: str


@dataclass(frozen=True)
class StationResult:
    """One work object at one downstream station: READY (``estimate``, ``tables``; ``reason``
    says why they are refused, if the station stopped) or FAILED (``reason``)."""

    station: str
    workobject: str
    run_id: int
    state: m.RunState
    estimate: StationEstimate | None
    tables: dict
    reason: str


@dataclass
class _OpenRefinds:
    station: LineStation
    workobject: str
    owner: Owner | None
    z: np.ndarray
    reported: set[int]


def ascii_text(text: str) -> str:
    """``text`` as a wire ``text`` field: printable ASCII, at most 80 characters."""
    return "".join(c if " " <= c <= "~" else "?" for c in text)[:80]


class LineHub:
    """What every session of one line server shares (module docstring)."""

    def __init__(self, line: Line, station: Station, max_payload: int = 1024,
                 background: Background = run_inline, settings: LineSettings | None = None,
                 recorder=None) -> None:
        """``recorder``: archives every station visit before its corrections are served
        (:class:`pathcorr.archive.line_recorder.LineArchive`; None: nothing archived)."""
        self.line = line
        self.recorder = recorder
        self.cell = line.cell
        self.measurement = MeasurementHub(station, max_payload, background, self._measured)
        self.max_payload = self.measurement.max_payload
        self.background = background
        self.settings = settings or LineSettings()
        self.keep = self.cell.interface.runs_in_memory
        self.measured: OrderedDict[str, Measured] = OrderedDict()
        self.results: dict[str, OrderedDict[str, StationResult]] = {s.name: OrderedDict()
                                                                    for s in line.downstream}
        self.open: dict[str, _OpenRefinds] = {}
        self.computing: set[tuple[str, str]] = set()
        self.latest: dict[str, str] = {}
        """Per downstream station the work object of its latest REFIND_END."""
        self.refind_sets = {s.name: refind_set(self.cell, s) for s in line.downstream}

    # ------------------------------------------------------------ stations, work objects
    def station(self, name: str, what: str) -> LineStation:
        """The station called ``name`` (UNKNOWN_STATION naming the valid ones)."""
        for s in self.line.stations:
            if s.name == name:
                return s
        raise refuse(ErrorCode.UNKNOWN_STATION,
                     f"{what}: " + unknown_choice("station", name, [s.name for s in self.line.stations]))

    def downstream(self, name: str, what: str) -> LineStation:
        """The downstream station ``name`` (the measurement station has no re-finds)."""
        st = self.station(name, what)
        if st.measures:
            downstream = ", ".join(s.name for s in self.line.downstream)
            raise refuse(ErrorCode.UNKNOWN_STATION,
                         f"{what}: {name} measures, it has no re-finds; downstream: {downstream}")
        return st

    def _measured(self, run_id: int, workobject: str, result: object) -> None:
        if isinstance(result, BaseException):
            got = Measured(run_id, workobject, None, f"its measurement run {run_id} failed")
        else:
            reason = upstream_refusal(result)
            got = Measured(result.run_id, workobject, result,
                           f"run {result.run_id}: {reason}" if reason else "")
        self.measured[workobject] = got
        self.measured.move_to_end(workobject)
        while len(self.measured) > self.keep:
            self.measured.popitem(last=False)
        for results in self.results.values():  # measured again: the stations' results of it are stale
            results.pop(workobject, None)

    def usable(self, workobject: str, what: str) -> Measured:
        """The measurement of ``workobject`` if it can be carried (NOT_MEASURED, or BUSY while
        its corrections are computed)."""
        run_id, latest, state = self.measurement.latest
        if workobject == latest and state == m.RunState.COMPUTING:
            raise refuse(ErrorCode.BUSY, f"{what}: {workobject} is being computed (run {run_id})")
        got = self.measured.get(workobject)
        if got is None:
            run = self.measurement.run
            more = "its run is still open" if run is not None and run.workobject == workobject else \
                "never measured here (or forgotten)"
            raise refuse(ErrorCode.NOT_MEASURED, f"{what}: {workobject}: {more}")
        if got.reason:
            raise refuse(ErrorCode.NOT_MEASURED, f"{what}: {workobject}: {got.reason}")
        return got

    # ------------------------------------------------------------ sessions
    def release(self, session: Owner) -> None:
        """``session`` ends or says HELLO: its training dropped, its run and re-finds kept open."""
        self.measurement.release(session)
        for step in self.open.values():
            if step.owner is session:
                step.owner = None
                log.info("%s: re-finds of %r at %s kept open (%d of %d reported)", session.peer,
                         step.workobject, step.station.name, len(step.reported), len(step.station.refinds))

    def abort(self, session: Owner) -> None:
        """ABORT: drop what ``session`` has open."""
        self.measurement.abort(session)
        for name in [n for n, step in self.open.items() if step.owner is session]:
            log.info("%s: re-finds of %r at %s dropped by ABORT", session.peer, self.open[name].workobject,
                     name)
            del self.open[name]

    # ------------------------------------------------------------ re-finds
    def refind_begin(self, session: Owner, station: str, workobject: str) -> None:
        """REFIND_BEGIN: continue the station's open re-finds of ``workobject``, or open them."""
        st = self.downstream(station, "REFIND_BEGIN")
        if not workobject:
            raise refuse(ErrorCode.BAD_FIELD, "REFIND_BEGIN: the work-object id must not be empty")
        if (st.name, workobject) in self.computing:
            raise refuse(ErrorCode.BUSY, f"REFIND_BEGIN: {workobject} at {st.name} is being computed")
        self.usable(workobject, "REFIND_BEGIN")
        step = self.open.get(st.name)
        if step is not None and step.owner is not None and step.owner is not session:
            log.warning("%s: re-finds at %s taken over from %s", session.peer, st.name, step.owner.peer)
            step.owner.state = m.SessionState.READY
        if step is not None and step.workobject == workobject:
            step.owner = session
            return
        if step is not None:
            log.warning("%s: re-finds of %r at %s dropped for %r", session.peer, step.workobject, st.name,
                        workobject)
        z = np.full((len(st.refinds), 3), np.nan)
        self.open[st.name] = _OpenRefinds(st, workobject, session, z, set())

    def _own(self, session: Owner, what: str) -> _OpenRefinds:
        for step in self.open.values():
            if step.owner is session:
                return step
        raise refuse(ErrorCode.OUT_OF_ORDER, f"{what}: this session has no open re-finds")

    def refind(self, session: Owner, msg) -> None:
        """REFIND: one re-find's found point (mm, work-object frame), or that it found nothing."""
        step = self._own(session, "REFIND")
        st = step.station
        names = [r.name for r in st.refinds]
        j = resolve_point(msg.refind_no, msg.refind, names, f"station {st.name} re-find")
        if msg.status not in (0, 1):
            raise refuse(ErrorCode.BAD_FIELD, f"REFIND.status: a robot sends FOUND or NOT_FOUND, not "
                                              f"{msg.status.name}")
        rs = self.refind_sets[st.name]
        step.z[j] = np.nan
        if msg.status == 0:
            offset = np.array(msg.point_mm, dtype=float) * 1e-3 - rs.p_wobj[j]
            away = float(np.linalg.norm(offset))
            if not away <= MAX_REFIND_OFFSET:
                raise refuse(ErrorCode.BAD_FIELD, f"REFIND {names[j]}: found {away * 1e3:.0f} mm from "
                                                  f"nominal (> {MAX_REFIND_OFFSET * 1e3:.0f}): frame, unit?")
            k = rs.n_rows[j]
            step.z[j, :k] = rs.axes[j, :k] @ offset
        step.reported.add(j)

    def refind_end(self, session: Owner) -> None:
        """REFIND_END: every re-find reported? Then the station's tables, in the background."""
        step = self._own(session, "REFIND_END")
        st = step.station
        missing = [r.name for j, r in enumerate(st.refinds) if j not in step.reported]
        if missing:
            raise refuse(ErrorCode.OUT_OF_ORDER, f"REFIND_END: not reported: {', '.join(missing)}")
        measured = self.usable(step.workobject, "REFIND_END")  # it may have been measured again
        del self.open[st.name]
        key, z, rs = (st.name, step.workobject), step.z.copy(), self.refind_sets[st.name]
        self.computing.add(key)
        self.latest[st.name] = step.workobject
        plan, wo = self.measurement.station.planning, step.workobject

        def work() -> tuple[StationEstimate, dict, float]:
            start = time.perf_counter()
            shape = carried(self.line, st, measured.result)
            est, tables = solve_station(st, shape, rs, z, plan(), self.settings)
            tables = {p: tables[p] for p in st.programs}  # the station's programs only
            if self.recorder is not None:  # archived before it is served
                self.recorder.record_visit(st, wo, measured.run_id, z, est, tables)
            return est, tables, time.perf_counter() - start

        self.background(work, lambda result: self._station_done(st, wo, measured.run_id, result))

    def _station_done(self, st: LineStation, workobject: str, run_id: int, result: object) -> None:
        self.computing.discard((st.name, workobject))
        if isinstance(result, BaseException):
            log.error("%s: %r failed: %s: %s", st.name, workobject, type(result).__name__, result)
            done = StationResult(st.name, workobject, run_id, m.RunState.FAILED, None, {},
                                 f"{type(result).__name__}: {result}")
        else:
            est, tables, seconds = result
            done = StationResult(st.name, workobject, run_id, m.RunState.READY, est, tables,
                                 est.reason if est.stopped else "")
            flagged = [f"{r.name} {s}" for r, s in zip(st.refinds, est.status, strict=True) if s != "ok"]
            log.info("%s: %r re-found (%s); corrections ready in %.3f s", st.name, workobject,
                     ", ".join(flagged) or "every re-find ok", seconds)
        results = self.results[st.name]
        results[workobject] = done
        results.move_to_end(workobject)
        while len(results) > self.keep:
            results.popitem(last=False)

    # ------------------------------------------------------------ corrections
    def program(self, st: LineStation, robot: str, program: str) -> ApplicationProgram:
        """The station's ``program`` of ``robot`` ("" = its only one there)."""
        apps = {a.name: a for a in self.cell.applications}
        robots = self.line.station_robots(st)
        if robot not in robots:
            elsewhere = [s.name for s in self.line.stations if robot in self.line.station_robots(s)]
            where = f"; it works at {', '.join(elsewhere)} (SELECT that station)" if elsewhere else ""
            raise refuse(ErrorCode.UNKNOWN_ROBOT,
                         f"at {st.name}: " + unknown_choice("robot", robot, list(robots)) + where)
        own = [p for p in st.programs if apps[p].robot == robot]
        if not program:
            if len(own) != 1:
                raise refuse(ErrorCode.UNKNOWN_PROGRAM, f"{robot} has {len(own)} programs at {st.name} "
                                                        f"({', '.join(own)}): name one")
            program = own[0]
        if program not in st.programs:
            elsewhere = [s.name for s in self.line.stations if program in s.programs]
            where = f"; it runs at {', '.join(elsewhere)} (SELECT that station)" if elsewhere else ""
            raise refuse(ErrorCode.UNKNOWN_PROGRAM,
                         unknown_choice("program", program, list(st.programs)) + where)
        if program not in own:
            raise refuse(ErrorCode.UNKNOWN_PROGRAM, f"program {program} is {apps[program].robot}'s")
        return apps[program]

    def result(self, st: LineStation, workobject: str, what: str) -> StationResult:
        """The station's finished result for ``workobject`` ("" = its latest)."""
        wo = workobject or self.latest.get(st.name, "")
        if (st.name, wo) in self.computing:
            raise refuse(ErrorCode.BUSY, f"{what}: {wo} at {st.name} is being computed")
        done = self.results[st.name].get(wo)
        if done is None:
            got = self.measured.get(wo)
            if got is not None and got.reason:
                raise refuse(ErrorCode.NOT_MEASURED, f"{what}: {wo}: {got.reason}")
            raise refuse(ErrorCode.NO_RUN, f"{what}: {wo} not re-found at {st.name}" if wo else
                         f"{what}: nothing re-found at {st.name} yet")
        if done.state == m.RunState.FAILED:
            raise refuse(ErrorCode.NO_RUN, f"{what}: {wo} at {st.name} failed: {done.reason}")
        return done

    def corrections(self, st: LineStation, req: m.CorrectionsRequest) -> m.Corrections:
        """The CORRECTIONS reply at a downstream station: its table of a program, all rows or one."""
        program = self.program(st, req.robot, req.program)
        index = None
        if req.point_no or req.point:
            index = resolve_point(req.point_no, req.point, [p.name for p in program.points],
                                  f"program {program.name}")
        done = self.result(st, req.workobject, "CORRECTIONS_REQUEST")
        table = done.tables[program.name]
        rows = tuple(wire_row(r) for r in table.rows if index is None or r.index == index)
        return m.Corrections(req.robot, table.frame, done.workobject, done.run_id, rows)
