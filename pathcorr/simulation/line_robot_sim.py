"""The simulated robots of a line, run against a line server (``pathcorr robot-sim --line``).

The measurement robot trains every correction point once and then measures the work objects
one after another (the station protocol, unchanged). A robot of a downstream station, for
each work object in turn: waits until the measurement station has measured it
(STATION_REQUEST), takes the station's re-finds if it is the station's re-find robot (the
robot of its first re-find; REFIND_BEGIN, one REFIND per re-find with the feature point
found, REFIND_END), waits for the station's corrections and asks for those of each of its
programs there, applying and scoring them against that station's truth as
:mod:`pathcorr.simulation.robot_sim` does. A robot of the measurement station asks for its
programs' corrections there. The world of each work object (its truth at every station and the
re-find values) comes from :class:`~pathcorr.simulation.line_world.LineWorld`: the seed and
the work-object id, as the server's sensor draws it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pathcorr.interface import line_messages as lm
from pathcorr.interface import messages as m
from pathcorr.interface.client import Client, RequestFailed
from pathcorr.interface.codec import BUSY_RETRY_S
from pathcorr.interface.errors import ErrorCode
from pathcorr.line.model import Line, Station
from pathcorr.line.refinds import refind_set
from pathcorr.simulation.line_world import LineWorld
from pathcorr.simulation.robot_sim import (
    ProgramReport,
    RobotReport,
    TrainedPoint,
    measurement_run,
    report_json,
    report_text,
    score_program,
    train_points,
)
from pathcorr.simulation.runs import plan_measurement, run_truth
from pathcorr.texttables import table


@dataclass(frozen=True)
class StationVisit:
    """One work object at one station as a robot saw it: the STATION reply (mm, deg), its
    programs' corrections with their effect, or the error that ended the visit."""

    station: str
    workobject: str
    run_id: int
    state: str
    pose_mm_deg: tuple[float, ...]
    sigma_mm_deg: tuple[float, ...]
    unseen: str
    reason: str
    refinds: tuple[tuple[str, str, float], ...]
    programs: tuple[ProgramReport, ...]
    error: str = ""


@dataclass(frozen=True)
class LineRobotReport:
    """What one simulated robot of a line did, work object by work object."""

    robot: str
    station: str
    trainings: tuple[TrainedPoint, ...]
    visits: tuple[StationVisit, ...]
    frames_sent: int
    seconds: float


def wait_for_station(client: Client, station: str, workobject: str, timeout: float) -> lm.Station:
    """Poll STATION_REQUEST until the work object is READY or FAILED at ``station``."""
    deadline = time.monotonic() + timeout
    while True:
        reply = client.station(station, workobject)
        if reply.workobject == workobject and reply.state in (m.RunState.READY, m.RunState.FAILED):
            return reply
        if time.monotonic() >= deadline:
            raise RequestFailed(m.MsgType.STATION_REQUEST, m.ErrorReply(
                ErrorCode.NO_RUN, m.MsgType.STATION_REQUEST,
                f"{workobject} not ready at {station} after {timeout:.0f} s ({reply.state.name})"))
        time.sleep(BUSY_RETRY_S)


def send_refinds(client: Client, line: Line, station: Station, z: np.ndarray, workobject: str) -> None:
    """The station's re-finds of ``workobject``: the found feature points (``z`` (m, 3) m along
    each re-find's rows, as a touch search or the sensor finds them; NaN: not found)."""
    rs = refind_set(line.cell, station)
    client.refind_begin(station.name, workobject)
    for j, r in enumerate(station.refinds):
        k = rs.n_rows[j]
        if not np.all(np.isfinite(z[j, :k])):
            client.refind(None, j + 1, r.name)
            continue
        found = rs.p_wobj[j] + rs.axes[j, :k].T @ z[j, :k]
        client.refind(found * 1e3, j + 1, r.name)
    client.refind_end()


def _visit(reply: lm.Station, programs=(), error: str = "") -> StationVisit:
    rows = tuple((r.refind, r.status.name, r.norm) for r in reply.refinds)
    return StationVisit(reply.station, reply.workobject, reply.run_id, reply.state.name, reply.pose_mm_deg,
                        reply.sigma_mm_deg, ",".join(m.dofs_of_mask(reply.unseen)), reply.reason, rows,
                        tuple(programs), error)


def measurement_robot(client: Client, line: Line, workobjects: list[str], wait: float) -> LineRobotReport:
    """Train once, then one measurement run per work object, each waited for."""
    start, cell = time.monotonic(), line.cell
    first = line.stations[0]
    client.hello(cell.sensor.robot)
    client.select(cell.name, "measure")
    plan = plan_measurement(cell)
    trained, trigger = train_points(client, cell, plan)
    visits = []
    for wo in workobjects:
        _, trigger = measurement_run(client, cell, plan, wo, trigger, wait)
        visits.append(_visit(client.station(first.name, wo)))
    return LineRobotReport(cell.sensor.robot, first.name, tuple(trained), tuple(visits), client.attempts,
                           time.monotonic() - start)


def station_robot(client: Client, line: Line, station: Station, robot: str, world: LineWorld,
                  workobjects: list[str], wait: float) -> LineRobotReport:
    """A robot of ``station`` working through ``workobjects`` (module docstring)."""
    start, cell = time.monotonic(), line.cell
    k = line.stations.index(station)
    programs = [a for a in cell.applications if a.name in station.programs and a.robot == robot]
    takes_refinds = bool(station.refinds) and station.refinds[0].robot == robot
    client.hello(robot)
    visits = []
    for wo in workobjects:
        try:
            measured = wait_for_station(client, line.stations[0].name, wo, wait)
            if measured.state != m.RunState.READY:
                visits.append(_visit(measured, error=f"not measured: {measured.reason}"))
                continue
            if takes_refinds:
                send_refinds(client, line, station, world.refinds(station, wo), wo)
            here = wait_for_station(client, station.name, wo, wait) if k else measured
            needed = run_truth(cell, world.truth(wo).stations[k]).applications
            reports = []
            for p in programs:
                client.select(station.name, p.name)
                reports.append(score_program(cell, p, client.corrections(robot, p.name, wo), needed[p.name]))
            visits.append(_visit(here, reports))
        except RequestFailed as exc:  # this work object fails alone: the robot follows on_reject
            visits.append(StationVisit(station.name, wo, 0, "FAILED", (0.0,) * 6, (0.0,) * 6, "", "", (), (),
                                       str(exc)))
    return LineRobotReport(robot, station.name, (), tuple(visits), client.attempts, time.monotonic() - start)


def line_report_text(report: LineRobotReport) -> str:
    """The report as text: per work object the station's state and pose, then the programs."""
    parts = [f"robot {report.robot} at station {report.station}: {len(report.visits)} work object(s); "
             f"{report.frames_sent} frames sent in {report.seconds:.2f} s"]
    if report.trainings:
        parts.append(f"trained {len(report.trainings)} points: "
                     f"{sum(t.status != 'FAILED' for t in report.trainings)} ok or ill-posed")
    for v in report.visits:
        parts += ["", f"{v.workobject} at {v.station}: {v.state} (run {v.run_id})"
                      + (f" - {v.error}" if v.error else "") + (f" - {v.reason}" if v.reason else "")]
        if v.state == "READY":
            parts.append(table(["", "dX [mm]", "dY [mm]", "dZ [mm]", "dRX [deg]", "dRY [deg]", "dRZ [deg]"],
                               [["pose correction", *v.pose_mm_deg], ["1-sigma", *v.sigma_mm_deg]]))
            if v.unseen:
                parts.append(f"unseen DOFs (from the fixture prior): {v.unseen}")
        if v.refinds:
            parts.append(table(["re-find", "status", "norm"], [list(r) for r in v.refinds]))
        if v.programs:
            parts.append(report_text(RobotReport(report.robot, v.station, v.workobject, v.run_id, v.state, (),
                                                 v.programs, report.frames_sent, report.seconds)))
    return "\n".join(parts)


def line_report_json(report: LineRobotReport) -> dict:
    """The report as JSON-ready values (NaN as null; mm, deg as in the field names)."""
    return report_json(report)  # any report dataclass: asdict, NaN -> None
