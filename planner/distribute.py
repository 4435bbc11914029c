"""One measurement run's estimate -> a correction table per application program.

:func:`plan_cell` prepares everything that depends only on the cell, once: per application
program the robot model, the nominal joint solution of every path point (IK along the
path from the robot's home), the TCP Jacobians there, the compiled limits QP and the
kinematic NLP. :func:`distribute` then does, per run and program:

1. the correction and its covariance at each path point, work-object axes: from
   ``estimate.predict`` at the point's feature point ``T_wobj_feature[:3, 3]``, or from the
   estimate at the point's named ``correction_point``; a TCP offset ``l = p_tcp - p_ref``
   from that point adds the lever arm ``t + r x l`` (covariance propagated alike);
2. the predicted error: the estimate's translation covariance plus the robot's accuracy
   prior, isotropic with 1-sigma ``a / sqrt(3)`` per axis where ``a`` is the robot's
   repeatability if it is the measurement robot (``cell.sensor.robot``) and its absolute
   accuracy otherwise (``a`` is a 3-D RMS, as :meth:`pathcorr.kinematics.robot.Robot.perturbed`
   draws it); ``sigma`` = square root of the largest eigenvalue;
3. the table frame's axes (``"base"``: ``R_base_wobj = (T_world_base^-1 T_world_wobj)[:3, :3]``);
4. limits (:mod:`planner.limits`), kinematic feasibility (:mod:`planner.feasibility`) and
   the safety rule (:mod:`planner.safety`).
"""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pathcorr.cell.model import ApplicationProgram, Cell, PathPoint, RobotConfig, build_robot
from pathcorr.errors import PlanningError
from pathcorr.geometry import inverse, rotate_correction, skew

from .feasibility import Feasibility
from .hold import HoldCheck, between_bodies
from .limits import LimitsProblem, binding, limit_metric
from .prediction import PredictionCache
from .safety import MOVED, apply_on_reject, judge, rows
from .segment_qp import SegmentSolvers
from .table import CorrectionTable

COMPILE_SIZES = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32)
"""Segment QP sizes compiled by :func:`plan_cell` (larger ones on first use)."""


class RunEstimate(Protocol):
    """What :func:`distribute` reads from an estimate (:class:`estimation.Estimate`).

    ``corrections`` (N, 6) and ``cov`` (N, 6, 6) at the cell's correction points, work
    object axes (m, rad); ``outlier`` (N,) bool; ``problem.valid`` (N,) bool (measured in
    this run); ``predict(feature (Q,), arclength (Q,), p_wobj (Q, 3)) -> (mean, cov)``.
    """

    corrections: np.ndarray
    cov: np.ndarray
    outlier: np.ndarray
    problem: object

    def predict(self, feature: np.ndarray, arclength: np.ndarray,
                p_wobj: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class ProgramPlan:
    """Everything about one application program that does not change between runs.

    Attributes:
        program, robot: from the cell.
        R_frame_wobj: (3, 3) axes of the table frame in work-object axes.
        T_frame_tcp: (n, 4, 4) nominal TCP poses in the table frame.
        feature, arclength, p_feature: (n,) int, (n,) m, (n, 3) m: where each point asks
            the estimate (work object).
        correction_point: (n,) int, the named correction point's index or -1.
        lever: (n, 6, 6) maps the correction at the reference point to the TCP.
        relies_on: (n, 2) int, the correction points each point's correction comes from
            (-1 = none; a point with none is always predicted).
        names: path point names in order.
        accuracy: m, 1-sigma per axis of the robot's accuracy prior.
        limits: the limits QP; feasibility: the kinematic model.
        between: (n, 3, 3) m^2 covariance of the needed translation over work objects,
            table frame (:func:`planner.hold.between_bodies`; the ``last_good`` rule);
            None: no row is ever held (:meth:`hold_check` refuses).
    """

    program: ApplicationProgram
    robot: RobotConfig
    R_frame_wobj: np.ndarray
    T_frame_tcp: np.ndarray
    feature: np.ndarray
    arclength: np.ndarray
    p_feature: np.ndarray
    correction_point: np.ndarray
    lever: np.ndarray
    relies_on: np.ndarray
    names: tuple[str, ...]
    accuracy: float
    limits: LimitsProblem
    feasibility: Feasibility
    between: np.ndarray | None = None
    prediction: PredictionCache | None = None
    """The prediction at the points without a named correction point, what does not change
    between runs kept (:mod:`planner.prediction`); None: ask the estimate."""

    def hold_check(self) -> HoldCheck:
        """What a row held under ``on_reject = "last_good"`` is checked against."""
        if self.between is None:
            raise PlanningError(f"program {self.program.name!r}: no between-body covariance to hold with")
        return HoldCheck(self.between, self.limits.rate_bound, self.robot.process_tolerance)


@dataclass(frozen=True)
class CellPlan:
    """The prepared planning of a cell: one :class:`ProgramPlan` per application program."""

    cell: Cell
    programs: tuple[ProgramPlan, ...]
    solvers: SegmentSolvers
    plan_time: float


def _relies_on(cell: Cell, point: PathPoint, cp_index: int) -> list[int]:
    """Correction points (2,) whose measurement a path point's correction comes from: the
    named one, else its neighbours on the feature (-1 = none)."""
    if cp_index >= 0:
        return [cp_index, cp_index]
    on_feature = sorted((cp.at, k) for k, cp in enumerate(cell.measurement.points)
                        if cp.feature == point.feature)
    left = [k for at, k in on_feature if at <= point.at][-1:] or [-1]
    right = [k for at, k in on_feature if at >= point.at][:1] or [-1]
    return left + right


def _program_plan(cell: Cell, program: ApplicationProgram, solvers: SegmentSolvers) -> ProgramPlan:
    robot = cell.robot(program.robot)
    T_base_wobj = inverse(robot.T_world_base) @ cell.workobject.T_world_wobj
    R_frame_wobj = T_base_wobj[:3, :3] if robot.frame == "base" else np.eye(3)
    points = program.points
    T_wobj_tcp = np.array([p.T_wobj_tcp for p in points])
    cp_index = np.array([cell.measurement.index(p.correction_point) if p.correction_point else -1
                         for p in points])
    p_feature = np.array([p.T_wobj_feature[:3, 3] for p in points])
    p_ref = np.where(cp_index[:, None] >= 0,
                     np.array([cell.measurement.points[k].T_wobj_feature[:3, 3] for k in cp_index]),
                     p_feature)
    lever = np.broadcast_to(np.eye(6), (len(points), 6, 6)).copy()
    lever[:, :3, 3:] = -skew(T_wobj_tcp[:, :3, 3] - p_ref)
    accuracy = (robot.accuracy.repeatability if robot.name == cell.sensor.robot
                else robot.accuracy.absolute) / np.sqrt(3.0)
    T_frame_wobj = T_base_wobj if robot.frame == "base" else np.eye(4)
    distance = np.linalg.norm(np.diff(T_wobj_tcp[:, :3, 3], axis=0), axis=1)
    features = np.array([cell.workobject.feature_index(p.feature) for p in points], dtype=np.int64)
    arclength = np.array([p.at for p in points], dtype=float)
    feasibility = Feasibility(build_robot(robot), T_base_wobj @ T_wobj_tcp, robot.T_flange_tcp,
                              robot.home, R_frame_wobj @ T_base_wobj[:3, :3].T, robot.limits,
                              tuple(p.name for p in points))
    return ProgramPlan(
        program=program, robot=robot, R_frame_wobj=R_frame_wobj,
        T_frame_tcp=T_frame_wobj @ T_wobj_tcp,
        feature=features, arclength=arclength, p_feature=p_feature,
        correction_point=cp_index, lever=lever,
        relies_on=np.array([_relies_on(cell, p, k) for p, k in zip(points, cp_index, strict=True)]),
        names=tuple(p.name for p in points), accuracy=float(accuracy),
        limits=LimitsProblem(robot.limits, distance, solvers), feasibility=feasibility,
        between=between_bodies(cell.workobject, points, R_frame_wobj),
        prediction=PredictionCache(features[cp_index < 0], arclength[cp_index < 0], p_feature[cp_index < 0]))


def plan_cell(cell: Cell, backend: str = "cvxpy",
              compile_sizes: tuple[int, ...] = COMPILE_SIZES) -> CellPlan:
    """Prepare the planning of every application program of ``cell`` (once per cell).

    ``backend`` solves the segment QPs (:data:`planner.segment_qp.BACKENDS`); the sizes in
    ``compile_sizes`` are compiled now. Raises :class:`pathcorr.errors.PlanningError` when a
    nominal path point is unreachable or singular.
    """
    start = time.perf_counter()
    solvers = SegmentSolvers(backend)
    solvers.compile(list(compile_sizes))
    programs = tuple(_program_plan(cell, p, solvers) for p in cell.applications)
    return CellPlan(cell, programs, solvers, time.perf_counter() - start)


def point_estimates(plan: ProgramPlan, estimate: RunEstimate) -> tuple[np.ndarray, np.ndarray]:
    """Correction (n, 6) and covariance (n, 6, 6) at the program's TCPs, table frame axes."""
    n = plan.feature.size
    mean, cov = np.empty((n, 6)), np.empty((n, 6, 6))
    named = plan.correction_point >= 0
    if np.any(~named):
        mean[~named], cov[~named] = (
            plan.prediction.predict(estimate) if plan.prediction is not None
            else estimate.predict(plan.feature[~named], plan.arclength[~named], plan.p_feature[~named]))
    mean[named] = np.asarray(estimate.corrections)[plan.correction_point[named]]
    cov[named] = np.asarray(estimate.cov)[plan.correction_point[named]]
    R = np.zeros((6, 6))
    R[:3, :3] = R[3:, 3:] = plan.R_frame_wobj
    A = R @ plan.lever
    mean = rotate_correction(plan.R_frame_wobj, np.einsum("nij,nj->ni", plan.lever, mean))
    return mean, A @ cov @ np.swapaxes(A, 1, 2)


def _feasible(plan: ProgramPlan, x: np.ndarray, cov: np.ndarray, linked: np.ndarray,
              todo: np.ndarray, labels: list[str], failed: np.ndarray) -> None:
    """Kinematics: NLP for the points in ``todo``, in path order; updates ``x``, ``labels``,
    ``failed`` and ``linked`` in place. A point the NLP moves may push its successor off
    the rate limit; that one is solved next (against the moved point)."""
    feas, bound = plan.feasibility, plan.limits.rate_bound
    queue = list(np.flatnonzero(todo))
    heapq.heapify(queue)
    seen = set()
    while queue:
        i = int(heapq.heappop(queue))
        if i in seen:
            continue
        seen.add(i)
        before = (x[i - 1, :3], bound[i - 1]) if i > 0 and linked[i - 1] else None
        after = (x[i + 1, :3], bound[i]) if i + 1 < x.shape[0] and linked[i] else None
        result = feas.solve(i, x[i], limit_metric(cov[i:i + 1], plan.robot.limits)[0], before, after)
        if not result.feasible:
            failed[i], labels[i] = True, result.limit
            linked[max(i - 1, 0):i + 1] = False
        elif not result.reached:
            x[i], labels[i] = result.correction, result.limit
            if after is not None and np.linalg.norm(x[i + 1, :3] - x[i, :3]) > bound[i]:
                heapq.heappush(queue, i + 1)


def distribute_program(plan: ProgramPlan, estimate: RunEstimate, measured: np.ndarray,
                       last: CorrectionTable | None = None) -> CorrectionTable:
    """The correction table of one program for one run (see the module docstring)."""
    start = time.perf_counter()
    c, cov = point_estimates(plan, estimate)
    finite = np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(cov), axis=(1, 2))
    c[~finite], cov[~finite] = 0.0, np.eye(6)
    lam = np.linalg.eigvalsh(cov[:, :3, :3] + plan.accuracy**2 * np.eye(3))[:, -1]
    sigma = np.sqrt(np.maximum(lam, 0.0))
    tolerance = plan.robot.process_tolerance
    takes_part = finite & (sigma <= tolerance)
    linked = takes_part[:-1] & takes_part[1:]
    c_part = np.where(takes_part[:, None], c, 0.0)
    limited = plan.limits.solve(c_part, cov, linked)
    x, failed = limited.correction, limited.failed.copy()
    labels = binding(x, plan.robot.limits, np.abs(x - c_part).max(axis=1) > MOVED)
    for i, label in zip(np.flatnonzero(failed), binding(c_part[failed], plan.robot.limits,
                                                        np.ones(int(failed.sum()), bool)), strict=True):
        labels[i] = label  # the limit the estimate is beyond
    todo = plan.feasibility.needs_nlp(x) & takes_part & ~failed
    if np.any(todo):
        _feasible(plan, x, cov, linked, todo, labels, failed)
    known = np.append(measured, False)  # index -1: no correction point to rely on
    predicted = ~np.all(known[plan.relies_on], axis=1)
    status, labels, amount = judge(c, x, sigma, finite, failed, predicted, labels, tolerance,
                                   plan.robot.limits, plan.limits.rate_bound)
    out = apply_on_reject(rows(plan.names, status, x, sigma, labels, amount), plan.robot.on_reject, last,
                          plan.hold_check())
    return CorrectionTable(plan.robot.name, plan.program.name, plan.robot.frame, plan.robot.vendor,
                           tuple(out), time.perf_counter() - start, plan.T_frame_tcp)


def distribute(plan: CellPlan, estimate: RunEstimate,
               on_reject_last: dict[str, CorrectionTable] | None = None) -> dict[str, CorrectionTable]:
    """One table per application program (keyed by program name) for one run's ``estimate``.

    ``on_reject_last``: the previous run's tables (this function's last result), read by
    programs whose robot has ``on_reject = "last_good"``.
    """
    measured = np.asarray(estimate.problem.valid, dtype=bool) & ~np.asarray(estimate.outlier, dtype=bool)
    last = on_reject_last or {}
    return {p.program.name: distribute_program(p, estimate, measured, last.get(p.program.name))
            for p in plan.programs}
