"""A robot's session on a line server: every station message unchanged, plus the line's.

A :class:`LineSession` is a :class:`~pathcorr.interface.session.Session` on the measurement
station's hub (a measurement robot, or any robot of the measurement station, speaks to a line
server exactly as to a station server) that also decodes the line extension
(:mod:`pathcorr.interface.line_messages`) and belongs to one station at a time: SELECT names
the cell (or the measurement station) and ``measure`` or one of that station's programs, or a
downstream station and one of its programs; CORRECTIONS_REQUEST answers from the selected
station (none selected: the measurement station). A program that runs at another station is
refused there, never answered with the measurement station's table (which would be wrong by
the new placement).
"""

from __future__ import annotations

import numpy as np

from pathcorr.errors import unknown_choice
from pathcorr.geometry import correction_to_mm_deg
from pathcorr.interface import line_messages as lm
from pathcorr.interface import messages as m
from pathcorr.interface.errors import ErrorCode
from pathcorr.interface.hub import MEASURE_PROGRAM, refuse
from pathcorr.interface.line_hub import LineHub, ascii_text
from pathcorr.interface.session import _HANDLERS, Session

ZEROS = (0.0,) * 6
REFIND_STATUS = {"ok": lm.RefindStatus.FOUND, "failed": lm.RefindStatus.NOT_FOUND,
                 "outlier": lm.RefindStatus.OUTLIER}
"""The station estimate's re-find status -> the protocol's."""


def _pose(theta: np.ndarray, cov: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]]:
    sigma = np.sqrt(np.maximum(np.diagonal(cov), 0.0))
    return (tuple(float(v) for v in correction_to_mm_deg(theta)),
            tuple(float(v) for v in correction_to_mm_deg(sigma)))


def station_reply(hub: LineHub, req: lm.StationRequest) -> lm.Station:
    """The STATION reply: the work object's state at the station, its pose with 1-sigma and,
    downstream, what became of each re-find."""
    st = hub.station(req.station, "STATION_REQUEST")
    S = m.RunState
    if st.measures:
        run_id, latest, state = hub.measurement.latest
        wo = req.workobject or latest
        got = hub.measured.get(wo)
        if wo and wo == latest and state == S.COMPUTING:
            return lm.Station(st.name, wo, run_id, S.COMPUTING, ZEROS, ZEROS, 0, "", ())
        if got is None:
            return lm.Station(st.name, wo, 0, S.NONE, ZEROS, ZEROS, 0, "", ())
        if got.result is None:
            return lm.Station(st.name, wo, got.run_id, S.FAILED, ZEROS, ZEROS, 0, ascii_text(got.reason), ())
        est = got.result.estimate
        return lm.Station(st.name, wo, got.run_id, S.FAILED if got.reason else S.READY,
                          *_pose(est.theta, est.T_cov), 0, ascii_text(got.reason), ())
    wo = req.workobject or hub.latest.get(st.name, "")
    got = hub.measured.get(wo)
    run_id = got.run_id if got is not None else 0
    if (st.name, wo) in hub.computing:
        return lm.Station(st.name, wo, run_id, S.COMPUTING, ZEROS, ZEROS, 0, "", ())
    done = hub.results[st.name].get(wo)
    if done is None:
        if got is not None and got.reason:
            return lm.Station(st.name, wo, run_id, S.FAILED, ZEROS, ZEROS, 0,
                              ascii_text(f"not measured: {got.reason}"), ())
        return lm.Station(st.name, wo, 0, S.NONE, ZEROS, ZEROS, 0, "", ())
    est = done.estimate
    if est is None:
        return lm.Station(st.name, wo, done.run_id, S.FAILED, ZEROS, ZEROS, 0, ascii_text(done.reason), ())
    rows = tuple(lm.RefindRow(j + 1, r.name, REFIND_STATUS[s], float(np.nan_to_num(est.predictive_norm[j])),
                              float(np.nan_to_num(est.detectable[j]) * 1e3))
                 for j, (r, s) in enumerate(zip(st.refinds, est.status, strict=True)))
    return lm.Station(st.name, wo, done.run_id, S.READY, *_pose(est.theta, est.T_cov),
                      m.dof_mask(est.unobservable), ascii_text(done.reason), rows)


class LineSession(Session):
    """One robot's session on a line server (module docstring)."""

    messages = lm.ALL_MESSAGES

    def __init__(self, line: LineHub, peer: str = "") -> None:
        super().__init__(line.measurement, peer)
        self.line = line
        self.station = line.line.stations[0]
        """The station the session belongs to (SELECT; default the measurement station)."""

    def end(self) -> None:
        super().end()
        self.line.release(self)
        self.station = self.line.line.stations[0]

    def _hello(self, msg: m.Hello) -> m.HelloReply:
        self.line.release(self)
        self.station = self.line.line.stations[0]
        return super()._hello(msg)

    def _abort(self, msg: m.Abort) -> m.Ack:
        self.line.abort(self)
        return m.Ack(msg.TYPE)

    def _select(self, msg: m.Select) -> m.Ack:
        line = self.line.line
        first = line.stations[0]
        names = [self.line.cell.name] + [s.name for s in line.stations]
        if msg.cell not in names:
            raise refuse(ErrorCode.UNKNOWN_PROGRAM, unknown_choice("cell or station", msg.cell, names))
        st = first if msg.cell == self.line.cell.name else line.station(msg.cell)
        programs = ([MEASURE_PROGRAM] if st.measures else []) + list(st.programs)
        if msg.program not in programs:
            raise refuse(ErrorCode.UNKNOWN_PROGRAM,
                         f"at {st.name}: " + unknown_choice("program", msg.program, programs))
        self.cell, self.program, self.station = msg.cell, msg.program, st
        return m.Ack(msg.TYPE)

    def _corrections(self, msg: m.CorrectionsRequest) -> m.Corrections:
        if not self.station.measures:
            return self.line.corrections(self.station, msg)
        program = self.line.program(self.station, msg.robot, msg.program)  # one of this station's
        return self.hub.corrections(m.CorrectionsRequest(msg.robot, program.name, msg.workobject,
                                                         msg.point_no, msg.point))

    def _refind_begin(self, msg: lm.RefindBegin) -> m.Ack:
        self.line.refind_begin(self, msg.station, msg.workobject)
        return m.Ack(msg.TYPE)

    def _refind(self, msg: lm.Refind) -> m.Ack:
        self.line.refind(self, msg)
        return m.Ack(msg.TYPE)

    def _refind_end(self, msg: lm.RefindEnd) -> m.Ack:
        self.line.refind_end(self)
        return m.Ack(msg.TYPE)

    def _station_request(self, msg: lm.StationRequest) -> lm.Station:
        return station_reply(self.line, msg)


LineSession.handlers = {
    **_HANDLERS,
    m.MsgType.HELLO: LineSession._hello,
    m.MsgType.SELECT: LineSession._select,
    m.MsgType.ABORT: LineSession._abort,
    m.MsgType.CORRECTIONS_REQUEST: LineSession._corrections,
    m.MsgType.REFIND_BEGIN: LineSession._refind_begin,
    m.MsgType.REFIND: LineSession._refind,
    m.MsgType.REFIND_END: LineSession._refind_end,
    m.MsgType.STATION_REQUEST: LineSession._station_request,
}
