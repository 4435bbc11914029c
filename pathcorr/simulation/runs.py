"""Simulated training and measurement runs through the true robot and sensor models.

What a run gives the pipeline (:class:`RawRun`) is what a real cell gives: per correction
point the profile taken at the trigger and the pose the controller reported there. What
only the simulator knows is kept apart in :class:`RunTruth`.

The robot model: the controller knows only the nominal kinematics; it solves IK of the
commanded TCP pose with it and reports the nominal FK of its encoder angles. The TCP
truly lands at the true kinematics' FK of those angles, plus repeatability noise (an
isotropic translation with 1-sigma ``repeatability / sqrt(3)`` per axis, so the RMS 3-D
deviation of repeated visits is the repeatability figure). The trigger latches the
reported pose at the trigger; the profile is taken ``latency + jitter`` later, where the
moving robot already is elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pathcorr.cell.model import Cell, RobotConfig, build_robot
from pathcorr.correction.pipeline import RawRun
from pathcorr.errors import KinematicsError
from pathcorr.geometry import apply_correction, dof_indices, inverse, rotate_correction
from pathcorr.kinematics.configuration import (
    Configuration,
    configuration_of,
    ik_in_configuration,
    ik_near_home,
    walk_configured,
)
from pathcorr.kinematics.robot import Robot
from pathcorr.sensor.laser import simulate_profile, simulate_profiles
from pathcorr.simulation.motion import FlyByPath
from pathcorr.simulation.truth import Truth


@dataclass(frozen=True)
class RunTruth:
    """What a perfect system would correct at each correction point.

    ``full`` (N, 6) is the needed correction in wobj axes; ``trained`` (N, 6) the same in
    each point's training frame with its untrained DOFs zeroed; ``applications`` maps
    program names to needed corrections (M, 6) in wobj axes.
    """

    full: np.ndarray
    trained: np.ndarray
    applications: dict[str, np.ndarray]


@dataclass
class Mover:
    """A robot moving in the cell: nominal model for the controller, true model for the world.

    Keeps the last joint solution as the warm start of the next IK (mutable on purpose:
    that is the controller's state).
    """

    config: RobotConfig
    nominal: Robot
    true: Robot
    T_world_wobj: np.ndarray
    q: np.ndarray

    @classmethod
    def create(cls, cell: Cell, config: RobotConfig, truth: Truth) -> Mover:
        """A mover for ``config`` at its home configuration."""
        return cls(config, build_robot(config), truth.robots[config.name],
                   cell.workobject.T_world_wobj, config.home.copy())

    def flange_pose(self, T_wobj_tcp: np.ndarray) -> np.ndarray:
        """``T_base_flange`` (..., 4, 4) of TCP poses in the nominal wobj frame."""
        return (inverse(self.config.T_world_base) @ self.T_world_wobj @ T_wobj_tcp
                @ inverse(self.config.T_flange_tcp))

    def joints_for(self, T_wobj_tcp: np.ndarray, configuration: Configuration | None = None,
                   what: str = "pose") -> np.ndarray:
        """Nominal IK (nq,) of a TCP pose in the nominal wobj frame, warm-started.

        With ``configuration`` the solution in that configuration (nearest the last joints).
        """
        T_base_flange = self.flange_pose(T_wobj_tcp)
        if configuration is None:
            self.q = self.nominal.ik(T_base_flange, self.q)
        else:
            self.q = ik_in_configuration(self.nominal, T_base_flange, configuration, self.q, what)
        return self.q

    def reported(self, q: np.ndarray) -> np.ndarray:
        """The TCP pose (4, 4) in the wobj frame the controller reports for joints ``q``."""
        return self._to_wobj(self.nominal.fk(q))

    def actual(self, q: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """The true TCP pose (4, 4) in the nominal wobj frame for joints ``q``.

        With ``rng`` a repeatability deviation is added (``None``: no noise).
        """
        T = self._to_wobj(self.true.fk(q))
        if rng is not None:
            T[:3, 3] += self.config.accuracy.repeatability / np.sqrt(3.0) * rng.standard_normal(3)
        return T

    def _to_wobj(self, T_base_flange: np.ndarray) -> np.ndarray:
        return (
            inverse(self.T_world_wobj) @ self.config.T_world_base @ T_base_flange
            @ self.config.T_flange_tcp
        )


def _sensor_feature(cell: Cell, T_wobj_feature: np.ndarray, T_wobj_tcp_true: np.ndarray) -> np.ndarray:
    """``T_sensor_feature`` (..., 4, 4) from feature frames and true sensor-TCP poses (wobj)."""
    return inverse(T_wobj_tcp_true @ inverse(cell.sensor.T_sensor_tcp)) @ T_wobj_feature


def _profiles(cell: Cell, T_sensor_feature: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Profiles (N, n, 2) of all correction points, simulated in one batch per feature."""
    out = np.empty((len(T_sensor_feature), cell.sensor.spec.n_points, 2))
    names = np.array([p.feature for p in cell.measurement.points])
    for feature in cell.workobject.features:
        idx = np.flatnonzero(names == feature.name)
        if len(idx):
            out[idx] = simulate_profiles(T_sensor_feature[idx], feature.section, cell.sensor.spec, rng)
    return out


def training_measure(cell: Cell, truth: Truth, i: int, rng: np.random.Generator,
                     configuration: Configuration | None = None, q_seed: np.ndarray | None = None):
    """A ``measure(offset) -> profile`` callable for training correction point ``i``.

    The work object stands at its nominal pose; the robot moves to ``x0 + offset``
    (offset in the point's training frame, rotation about the TCP) in ``configuration``'s
    branch, each joint on the turn nearest ``q_seed`` (default for both: the point's in the
    measurement program's motion plan, so that training and run use the same joints), and
    the sensor takes a profile at the true pose (with repeatability noise when the cell has
    robot errors).
    """
    point = cell.measurement.points[i]
    if configuration is None or q_seed is None:
        plan = plan_measurement(cell)
        configuration, q_seed = plan.configurations[i], plan.q[i]
    if not np.all(np.isfinite(q_seed)):  # the plan did not reach it: let the IK from home say why
        q_seed = cell.measurement_robot.home
    branch = None if configuration is None else configuration.branch()  # turns may cross +-180 deg
    mover = Mover.create(cell, cell.measurement_robot, truth)
    section = cell.workobject.feature(point.feature).section
    what = f"training of point {point.name!r}"
    mover.q = np.asarray(q_seed, dtype=float).copy()
    q_point = mover.joints_for(point.T_wobj_tcp, branch, what).copy()
    noise = cell.simulation.robot_errors

    def measure(offset: np.ndarray) -> np.ndarray:
        T_cmd = apply_correction(point.T_wobj_tcp, rotate_correction(point.R_wobj_train, offset))
        mover.q = q_point
        true_tcp = mover.actual(mover.joints_for(T_cmd, branch, what), rng if noise else None)
        return simulate_profile(_sensor_feature(cell, point.T_wobj_feature, true_tcp), section,
                                cell.sensor.spec, rng)

    return measure


MOTION_MODES = ("flyby", "stop")
_DS = 1e-4  # m, path step for the joint rate along the path at a trigger


@dataclass(frozen=True)
class MeasurementPlan:
    """What the controller does in every measurement run of a program (truth-independent).

    ``q`` (N, nq) joints at the triggers (nominal IK of the path), ``reported`` (N, 4, 4)
    the TCP poses it reports there, ``dq_ds`` (N, nq) the joint rate per metre of path at
    each trigger (to place the capture ``speed * dt`` later), ``trigger_time`` (N,) s,
    ``motion_time`` s and ``configurations`` (N,) the robot configuration at each trigger
    (what the controller reports with the point). ``unreachable`` (N,) says why the controller
    could not reach a point ("" = reached); such a point has NaN joints, its nominal pose as
    ``reported`` and no profile.
    """

    mode: str
    q: np.ndarray
    reported: np.ndarray
    dq_ds: np.ndarray
    speed: np.ndarray
    trigger_time: np.ndarray
    motion_time: float
    configurations: tuple[Configuration | None, ...] = ()
    unreachable: tuple[str, ...] = ()


def plan_measurement(cell: Cell, mode: str = "flyby",
                     configurations: list[Configuration | None] | None = None) -> MeasurementPlan:
    """Plan the measurement program's motion once: ``mode`` is ``"flyby"`` or ``"stop"``.

    Every point is reached in its configuration: ``configurations[i]`` if given (a robot
    program that forces one), else the cell file's, else the previous point's flags (the
    first point: those of its IK from home), see
    :func:`pathcorr.kinematics.configuration.walk_configured`.
    """
    if mode not in MOTION_MODES:
        raise ValueError(f"unknown motion mode {mode!r}; valid choices: {', '.join(MOTION_MODES)}")
    points = cell.measurement.points
    x0 = np.stack([p.T_wobj_tcp for p in points])
    speed = np.array([p.speed for p in points])
    zones = np.array([p.zone for p in points]) if mode == "flyby" else np.zeros(len(points))
    path = FlyByPath(x0, zones, speed)
    config = cell.measurement_robot
    nominal = build_robot(config)
    mover = Mover(config, nominal, nominal, cell.workobject.T_world_wobj, config.home.copy())
    wanted = [p.configuration for p in points] if configurations is None else list(configurations)
    at = np.stack([mover.flange_pose(path.pose_near(i, 0.0)) for i in range(len(points))])
    q, confs, failed = walk_configured(nominal, at, wanted, config.home, [p.name for p in points])
    unreachable = [f"unreachable: {why}" if why else "" for why in failed]
    dq = []
    for i, c in enumerate(confs):
        dq.append(np.zeros(nominal.nq))
        if unreachable[i]:
            continue
        try:
            mover.q = q[i]
            ahead = mover.joints_for(path.pose_near(i, _DS), c.branch(), f"point {points[i].name!r}")
        except KinematicsError as exc:  # at the edge of the reach: this point only
            q[i], unreachable[i] = np.nan, f"unreachable: {exc}"
            continue
        # forward: the profile is taken after the trigger, on the way out of the point (a
        # central difference would mix the way in from another feature into it)
        dq[i] = (ahead - q[i]) / _DS
    unreachable = tuple(unreachable)
    reported = np.stack([p.T_wobj_tcp.copy() if why else mover.reported(qi)
                         for p, qi, why in zip(points, q, unreachable, strict=True)])
    if mode == "flyby":
        times, total = path.trigger_times(), path.flyby_time()
        return MeasurementPlan(mode, q, reported, np.array(dq), speed, times, total, confs, unreachable)
    return MeasurementPlan(mode, q, reported, np.zeros_like(q), speed, path.stop_and_go_times(),
                           path.stop_and_go_time(), confs, unreachable)


def simulate_measurement_run(
    cell: Cell, truth: Truth, rng: np.random.Generator, mode: str = "flyby",
    plan: MeasurementPlan | None = None,
) -> tuple[RawRun, RunTruth]:
    """One measurement run of ``cell`` in ``truth`` (``plan`` from :func:`plan_measurement`).

    The trigger latches the reported pose; the profile is taken ``latency + jitter`` later,
    ``speed * dt`` further along the path (in stop-and-go mode the robot stands still).
    """
    plan = plan_measurement(cell, mode) if plan is None else plan
    n = len(plan.q)
    mover = Mover.create(cell, cell.measurement_robot, truth)
    dt = cell.sensor.trigger_latency + cell.sensor.trigger_jitter * rng.standard_normal(n)
    q_capture = plan.q + plan.dq_ds * (plan.speed * dt)[:, None]
    noise = cell.simulation.robot_errors
    points = cell.measurement.points
    reached = np.all(np.isfinite(q_capture), axis=1)
    true_tcp = np.stack([mover.actual(q, rng if noise else None) if ok else p.T_wobj_tcp.copy()
                         for q, ok, p in zip(q_capture, reached, points, strict=True)])
    T_nom = np.stack([p.T_wobj_feature for p in points])
    dev = np.stack([truth.deviation(p.feature, p.at) for p in points])
    profiles = _profiles(cell, _sensor_feature(cell, truth.T_wobj_feature(T_nom, dev), true_tcp), rng)
    profiles[~reached] = np.nan  # the robot never got there: no profile
    raw = RawRun(profiles, plan.reported.copy(), plan.trigger_time.copy(), plan.motion_time)
    return raw, run_truth(cell, truth)


def run_truth(cell: Cell, truth: Truth) -> RunTruth:
    """The needed corrections at the correction points and at every application point."""
    points = cell.measurement.points
    full = truth.needed_corrections(points)
    trained = np.zeros_like(full)
    for i, p in enumerate(points):
        idx = dof_indices(p.dofs)
        trained[i, idx] = rotate_correction(p.R_wobj_train.T, full[i])[idx]
    apps = {prog.name: truth.needed_corrections(prog.points) for prog in cell.applications}
    return RunTruth(full, trained, apps)


def without_noise(cell: Cell) -> Cell:
    """The same cell with every noise source and tolerance set to zero (for tests/studies)."""
    spec = replace(cell.sensor.spec, noise_sigma=0.0, dropout_fraction=0.0, outlier_fraction=0.0)
    sensor = replace(cell.sensor, spec=spec, trigger_jitter=0.0, trigger_latency=0.0)
    wobj = replace(cell.workobject, placement_sigma=np.zeros(6), production_sigma=np.zeros(6))
    sim = replace(cell.simulation, robot_errors=False, placement=None, deviations=None)
    return replace(cell, sensor=sensor, workobject=wobj, simulation=sim)


def home_configurations(cell: Cell) -> list[tuple[Configuration, np.ndarray]]:
    """Per point the configuration and joints (nq,) of its IK solved from home on its own, as a
    training point by point would reach it (what the motion plan avoids: the branch may differ
    from the program's)."""
    robot = build_robot(cell.measurement_robot)
    mover = Mover(cell.measurement_robot, robot, robot, cell.workobject.T_world_wobj,
                  cell.measurement_robot.home.copy())
    out = []
    for p in cell.measurement.points:
        q = ik_near_home(robot, mover.flange_pose(p.T_wobj_tcp), cell.measurement_robot.home, p.name)
        out.append((configuration_of(robot, q), q))
    return out
