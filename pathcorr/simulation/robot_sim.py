"""The simulated robot controller: a cell's robot programs, run against a pathcorr server.

The robot is the master (paper sec. 2). The measurement robot trains every correction
point (TRAIN_BEGIN; MEASURE_AT at the nominal pose x0 and at each elemental move, reporting
the pose x0 + offset; TRAIN_END), then performs one measurement run with fly-by motion
(RUN_BEGIN; MEASURE_POINT with the pose its controller latched at each trigger; RUN_END)
and waits until the run's corrections are computed. An application robot asks for the
corrections of each of its programs, applies them to its nominal path points as its
controller would (OK, CLIPPED and PREDICTED rows; the others per its ``on_reject``), and
scores the corrected path against the simulator's truth, which only the simulation knows.

Wire units are mm and degrees, poses ``X, Y, Z, A, B, C`` in the work-object frame.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from pathcorr.cell.model import ApplicationProgram, Cell
from pathcorr.correction.training import training_offsets
from pathcorr.errors import CellError
from pathcorr.geometry import (
    apply_correction,
    correction_between,
    correction_from_mm_deg,
    correction_to_mm_deg,
    inverse,
    pose_to_kuka,
    rotate_correction,
)
from pathcorr.interface import messages as m
from pathcorr.interface.client import Client, RequestFailed
from pathcorr.interface.codec import BUSY_RETRY_S
from pathcorr.interface.errors import ErrorCode
from pathcorr.interface.location import shift_pose, usable
from pathcorr.simulation.located_sensor import LOCATE_SUFFIX, shifted_plan
from pathcorr.simulation.runs import plan_measurement, run_truth
from pathcorr.simulation.truth import Truth
from pathcorr.stats import rms
from pathcorr.texttables import table

APPLIED = (m.CorrectionStatus.OK, m.CorrectionStatus.CLIPPED, m.CorrectionStatus.PREDICTED)
"""Row states a robot applies; it treats the others as rejected (docs/protocol.md)."""


@dataclass(frozen=True)
class TrainedPoint:
    """TRAIN_RESULT of one correction point."""

    point: str
    status: str
    trained: str
    ill_posed: str
    rank: int
    rcond: float
    samples: int


@dataclass(frozen=True)
class AppliedRow:
    """One received correction row and what it did: errors against the truth, mm and deg.

    ``correction_mm_deg`` as received (in the reply's frame); ``applied`` False means the
    robot followed ``on_reject`` (nominal pose; errors are NaN if it stops).
    """

    point: str
    status: str
    correction_mm_deg: tuple[float, ...]
    sigma_mm: float
    applied: bool
    before_mm: float
    after_mm: float
    before_deg: float
    after_deg: float


@dataclass(frozen=True)
class ProgramReport:
    """The corrections one application program received and their effect."""

    program: str
    frame: str
    workobject: str
    run_id: int
    rows: tuple[AppliedRow, ...]


@dataclass(frozen=True)
class RobotReport:
    """What one simulated robot did: its trainings and run, or its programs' corrections."""

    robot: str
    role: str
    workobject: str
    run_id: int
    run_state: str
    trainings: tuple[TrainedPoint, ...]
    programs: tuple[ProgramReport, ...]
    frames_sent: int
    seconds: float


def wait_for_run(client: Client, workobject: str, timeout: float) -> m.Status:
    """Poll STATUS until the latest run (of ``workobject``, if given) is READY or FAILED."""
    deadline = time.monotonic() + timeout
    while True:
        status = client.status()
        done = status.run_state in (m.RunState.READY, m.RunState.FAILED)
        if done and (not workobject or status.workobject == workobject):
            return status
        if time.monotonic() >= deadline:
            raise RequestFailed(m.MsgType.STATUS_REQUEST, m.ErrorReply(
                ErrorCode.NO_RUN, m.MsgType.STATUS_REQUEST, f"no finished run after {timeout:.0f} s"))
        time.sleep(BUSY_RETRY_S)


def measurement_robot(client: Client, cell: Cell, workobject: str, wait: float = 60.0,
                      located: bool = False) -> RobotReport:
    """Train every correction point, perform one fly-by measurement run, wait for it.

    ``located``: first measure ``<workobject>/locate`` at the taught poses, fetch its LOCATION
    and measure ``workobject`` with the program's frame shifted by it (at the taught poses if
    the location is UNUSABLE); the report is of the second run.
    """
    start, robot = time.monotonic(), cell.sensor.robot
    client.hello(robot)
    client.select(cell.name, "measure")
    plan = plan_measurement(cell)  # the controller reports the configuration it moves in
    trained, trigger = train_points(client, cell, plan)
    if located:
        first, trigger = measurement_run(client, cell, plan, workobject + LOCATE_SUFFIX, trigger, wait)
        if first.run_state == m.RunState.READY:
            loc = client.location(workobject + LOCATE_SUFFIX)
            if usable(loc):
                plan = shifted_plan(cell, shift_pose(loc))
    status, _ = measurement_run(client, cell, plan, workobject, trigger, wait)
    return RobotReport(robot, "measure", workobject, status.run_id, status.run_state.name, tuple(trained), (),
                       client.attempts, time.monotonic() - start)


def train_points(client: Client, cell: Cell, plan) -> tuple[list[TrainedPoint], int]:
    """Train every correction point (SELECTed ``measure``): the results and the last trigger."""
    trigger, trained = 0, []
    config = [c.wire if c is not None else "" for c in plan.configurations]
    for no, p in enumerate(cell.measurement.points, 1):
        client.train_begin(no, p.name, config[no - 1])
        for offset in training_offsets(p.dofs, dict(zip(p.dofs, p.steps, strict=True))):
            dx_wobj = rotate_correction(p.R_wobj_train, offset)
            trigger += 1
            pose = pose_to_kuka(apply_correction(p.T_wobj_tcp, dx_wobj))
            client.measure_at(correction_to_mm_deg(dx_wobj), pose, trigger)
        r = client.train_end()
        trained.append(TrainedPoint(p.name, r.status.name, ",".join(m.dofs_of_mask(r.trained_dofs)),
                                    ",".join(m.dofs_of_mask(r.ill_posed_dofs)), r.rank, r.rcond, r.samples))
    return trained, trigger


def measurement_run(client: Client, cell: Cell, plan, workobject: str, trigger: int,
                    wait: float) -> tuple[m.Status, int]:
    """One fly-by measurement run of ``workobject`` (triggers after ``trigger``), waited for:
    the final STATUS and the last trigger."""
    config = [c.wire if c is not None else "" for c in plan.configurations]
    client.run_begin(workobject)
    for no, (p, T_wobj_tcp) in enumerate(zip(cell.measurement.points, plan.reported, strict=True), 1):
        trigger += 1
        client.measure_point(pose_to_kuka(T_wobj_tcp), trigger, no, p.name, config[no - 1])
    client.run_end()
    return wait_for_run(client, workobject, wait), trigger


def score_program(cell: Cell, program: ApplicationProgram, reply: m.Corrections,
                  needed_wobj: np.ndarray) -> ProgramReport:
    """Apply a CORRECTIONS reply to the program's nominal points and score it.

    ``needed_wobj`` (M, 6) are the truly needed corrections (m, rad, wobj axes); a row's
    error is the rotation-and-translation between the truly needed and the corrected pose.
    """
    config = cell.robot(program.robot)
    if reply.frame == "base":
        R_wobj_frame = (inverse(cell.workobject.T_world_wobj) @ config.T_world_base)[:3, :3]
    elif reply.frame == "wobj":
        R_wobj_frame = np.eye(3)
    else:
        raise CellError(f"corrections of {program.name} in frame {reply.frame!r}; known: base, wobj")
    rows = []
    for row in reply.rows:
        i = row.point_no - 1
        T_nominal = program.points[i].T_wobj_tcp
        applied = row.status in APPLIED
        dx = rotate_correction(R_wobj_frame, correction_from_mm_deg(np.array(row.correction_mm_deg)))
        before = correction_between(apply_correction(T_nominal, needed_wobj[i]), T_nominal)
        after = correction_between(apply_correction(T_nominal, needed_wobj[i]),
                                   apply_correction(T_nominal, dx if applied else np.zeros(6)))
        if not applied and config.on_reject == "stop":
            after = np.full(6, np.nan)
        mm = [float(np.linalg.norm(e[:3]) * 1e3) for e in (before, after)]
        deg = [float(np.degrees(np.linalg.norm(e[3:]))) for e in (before, after)]
        rows.append(AppliedRow(row.point, row.status.name, row.correction_mm_deg, row.sigma_mm, applied,
                               mm[0], mm[1], deg[0], deg[1]))
    return ProgramReport(program.name, reply.frame, reply.workobject, reply.run_id, tuple(rows))


def application_robot(client: Client, cell: Cell, robot: str, truth: Truth, workobject: str = "",
                      wait: float = 0.0) -> RobotReport:
    """Ask for the corrections of each of ``robot``'s programs and score them against ``truth``."""
    start = time.monotonic()
    programs = [a for a in cell.applications if a.robot == robot]
    if not programs:
        raise CellError(f"robot {robot!r} has no application program; programs: "
                        f"{', '.join(f'{a.name} ({a.robot})' for a in cell.applications)}")
    client.hello(robot)
    if wait > 0:
        wait_for_run(client, workobject, wait)
    needed = run_truth(cell, truth).applications
    reports = tuple(score_program(cell, p, client.corrections(robot, p.name, workobject), needed[p.name])
                    for p in programs)
    return RobotReport(robot, cell.robot(robot).role, reports[0].workobject, reports[0].run_id, "READY", (),
                       reports, client.attempts, time.monotonic() - start)


def _max(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(v.max()) if len(v) else float("nan")


def report_text(report: RobotReport) -> str:
    """The report as tables with units in the headers."""
    head = (f"robot {report.robot} ({report.role}): run {report.run_id} of {report.workobject!r} "
            f"{report.run_state}; {report.frames_sent} frames sent in {report.seconds:.2f} s")
    parts = [head]
    if report.trainings:
        parts += ["", table(["point", "status", "trained", "ill-posed", "rank", "rcond", "samples"],
                            [list(asdict(t).values()) for t in report.trainings])]
    for p in report.programs:
        counts = {}
        for r in p.rows:
            counts[r.status] = counts.get(r.status, 0) + 1
        b_mm, a_mm = (np.array([getattr(r, k) for r in p.rows]) for k in ("before_mm", "after_mm"))
        b_deg, a_deg = (np.array([getattr(r, k) for r in p.rows]) for k in ("before_deg", "after_deg"))
        parts += ["", f"program {p.program}: {len(p.rows)} rows in frame {p.frame} "
                      f"({', '.join(f'{k} {v}' for k, v in sorted(counts.items()))})",
                  table(["error vs truth", "rms [mm]", "max [mm]", "rms [deg]", "max [deg]"],
                        [["uncorrected", rms(b_mm), _max(b_mm), rms(b_deg), _max(b_deg)],
                         ["corrected", rms(a_mm), _max(a_mm), rms(a_deg), _max(a_deg)]]),
                  "",
                  table(["point", "status", "dX [mm]", "dY [mm]", "dZ [mm]", "dRX [deg]", "dRY [deg]",
                         "dRZ [deg]", "sigma [mm]", "before [mm]", "after [mm]"],
                        [[r.point, r.status, *r.correction_mm_deg, r.sigma_mm, r.before_mm, r.after_mm]
                         for r in p.rows])]
    return "\n".join(parts)


def _plain(value: object) -> object:
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def report_json(report: RobotReport) -> dict:
    """The report as JSON-ready values (NaN as null; mm, deg as in the field names)."""
    return _plain(asdict(report))
