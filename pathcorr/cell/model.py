"""The cell model: frozen, validated, SI-unit values of everything a cell file describes.

A :class:`Cell` is built by :func:`pathcorr.cell.loader.load_cell` from a TOML file (mm and
degrees there); everything here is in metres, radians and seconds. Poses are 4x4 arrays
named ``T_a_b``. Nothing here does I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pathcorr.errors import CellError, unknown_choice
from pathcorr.geometry import frame_along, make_pose, rot_x, rot_y, rot_z
from pathcorr.kinematics.configuration import Configuration
from pathcorr.kinematics.opw import OpwParameters
from pathcorr.kinematics.robot import Robot
from pathcorr.sensor.laser import SensorSpec
from pathcorr.sensor.sections import Section

ROLES = ("measure", "weld", "clean", "inspect", "seal", "handle")
ON_REJECT = ("nominal", "last_good", "stop")
CORRECTION_FRAMES = ("wobj", "base")
VENDORS = ("kuka", "abb", "generic")
R_FEATURE_SENSOR = np.diag([1.0, -1.0, -1.0])
"""Nominal sensor/tool orientation in the feature frame: x along the seam, z into the surface."""


@dataclass(frozen=True)
class UrdfKinematics:
    """A robot defined by a URDF file (kinematics only) and its tip (flange) frame."""

    path: Path
    tip_frame: str = "tool0"


@dataclass(frozen=True)
class Accuracy:
    """Positioning figures of a robot, 1-sigma, in m."""

    repeatability: float
    absolute: float


@dataclass(frozen=True)
class Limits:
    """Correction limits of a robot program (m, rad; ``rate`` in m of correction per m of path).

    ``dof`` (6,) bounds each DOF's magnitude; ``translation`` bounds the translation norm and
    ``rotation`` the rotation-vector norm of each point's correction.
    """

    translation: float
    rotation: float
    dof: np.ndarray
    rate: float


@dataclass(frozen=True)
class RobotConfig:
    """One robot of the cell: kinematics, placement, tool, accuracy and limits.

    ``T_world_base`` places the base; ``T_flange_tcp`` is the tool (for the measurement robot,
    the sensor TCP: the centre of the measuring range). ``process_tolerance`` (m) is the
    largest predicted 1-sigma error the process accepts; ``on_reject`` says what the robot
    gets for a point that is rejected or too uncertain.
    """

    name: str
    role: str
    kinematics: OpwParameters | UrdfKinematics
    T_world_base: np.ndarray
    T_flange_tcp: np.ndarray
    home: np.ndarray
    accuracy: Accuracy
    limits: Limits
    process_tolerance: float
    on_reject: str
    frame: str
    vendor: str


@dataclass(frozen=True)
class SensorConfig:
    """The laser stripe sensor on the measurement robot.

    ``T_flange_sensor`` is the mounting (sensor frame: laser at the origin, z along the optical
    axis); ``spec`` the optics and noise; trigger latency and jitter (1-sigma) in s.
    """

    robot: str
    T_flange_sensor: np.ndarray
    spec: SensorSpec
    trigger_latency: float
    trigger_jitter: float

    @property
    def T_sensor_tcp(self) -> np.ndarray:
        """The sensor TCP (centre of the measuring range) in the sensor frame."""
        return make_pose(t=np.array([0.0, 0.0, self.spec.standoff_mid]))


@dataclass(frozen=True)
class FeatureConfig:
    """A seam or edge: a 3-D polyline (k, 3) in the work-object frame with a cross-section.

    ``normal`` (3,) is the reference-surface normal in the work-object frame (the feature
    frame's z axis, pointing towards the sensor side).
    """

    name: str
    section: Section
    points: np.ndarray
    normal: np.ndarray

    @property
    def length(self) -> float:
        """Arclength of the polyline in m."""
        return float(np.sum(np.linalg.norm(np.diff(self.points, axis=0), axis=1)))

    def frame_at(self, at: float) -> np.ndarray:
        """Feature frame ``T_wobj_feature`` (4, 4) at arclength ``at`` (m) along the polyline."""
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        if not -1e-9 <= at <= seg.sum() + 1e-9:
            raise CellError(
                f"feature {self.name!r}: position {at * 1e3:.1f} mm is outside 0..{seg.sum() * 1e3:.1f} mm"
            )
        ends = np.cumsum(seg)
        i = min(int(np.searchsorted(ends, at)), len(seg) - 1)
        start = ends[i] - seg[i]
        p = self.points[i] + (at - start) / seg[i] * (self.points[i + 1] - self.points[i])
        return make_pose(frame_along(self.points[i + 1] - self.points[i], self.normal), p)


@dataclass(frozen=True)
class WorkObjectConfig:
    """The work object: nominal placement, tolerances (1-sigma) and features.

    ``placement_sigma`` and ``production_sigma`` are 6-vectors [m, m, m, rad, rad, rad];
    ``correlation_length`` (m) is that of the production deviations along a feature.
    """

    name: str
    T_world_wobj: np.ndarray
    placement_sigma: np.ndarray
    production_sigma: np.ndarray
    correlation_length: float
    features: tuple[FeatureConfig, ...]

    def feature(self, name: str) -> FeatureConfig:
        """The feature called ``name``; :class:`CellError` lists the valid names otherwise."""
        for f in self.features:
            if f.name == name:
                return f
        raise CellError(unknown_choice("feature", name, [f.name for f in self.features]))

    def feature_index(self, name: str) -> int:
        """Index of the feature called ``name`` in :attr:`features`."""
        return self.features.index(self.feature(name))


@dataclass(frozen=True)
class CorrectionPoint:
    """A correction point of the measurement program.

    ``at`` (m) along ``feature``; ``dofs`` trained, with elemental moves ``steps`` (k,) in m or
    rad; ``zone`` (m) fly-by radius and ``speed`` (m/s) of the approach; ``T_wobj_tcp`` the
    nominal sensor-TCP pose x0; ``T_wobj_feature`` the nominal feature frame there.

    The point's *training frame* has the axes of its feature frame (x along the seam, z the
    surface normal) and its origin at the TCP: DOF names, elemental moves and the paper's
    per-point corrections are expressed in it, so an untrained ``x`` is exactly the
    direction along the seam, whatever the seam's direction in the work object.
    """

    name: str
    feature: str
    at: float
    dofs: tuple[str, ...]
    steps: np.ndarray
    zone: float
    speed: float
    T_wobj_tcp: np.ndarray
    T_wobj_feature: np.ndarray
    configuration: Configuration | None = None
    """The robot configuration fixed by the cell file; None: the program's (docs/cells.md)."""

    @property
    def R_wobj_train(self) -> np.ndarray:
        """Axes (3, 3) of the training frame in the work-object frame."""
        return self.T_wobj_feature[:3, :3]


@dataclass(frozen=True)
class PathPoint:
    """A path point of an application program: nominal TCP pose in the work-object frame.

    It sits at ``at`` (m) along ``feature`` (nominal feature frame ``T_wobj_feature``); its
    correction comes from the estimate at that position, or from ``correction_point`` when
    the cell names one.
    """

    name: str
    feature: str
    at: float
    T_wobj_tcp: np.ndarray
    T_wobj_feature: np.ndarray
    correction_point: str | None = None


@dataclass(frozen=True)
class MeasurementProgram:
    """The measurement robot's program: its correction points in path order."""

    robot: str
    points: tuple[CorrectionPoint, ...]

    def index(self, name: str) -> int:
        """Index of the correction point called ``name``."""
        for i, p in enumerate(self.points):
            if p.name == name:
                return i
        raise CellError(unknown_choice("correction point", name, [p.name for p in self.points]))


@dataclass(frozen=True)
class ApplicationProgram:
    """An application robot's program: its path points in path order."""

    name: str
    robot: str
    points: tuple[PathPoint, ...]


@dataclass(frozen=True)
class SimulationConfig:
    """Simulation truth: the seed and explicit truths (``None`` = drawn from the tolerances).

    ``placement`` (6,) is the true work-object pose error as a correction in the wobj frame;
    ``deviations`` maps correction-point names to their true local deviation (6,);
    ``robot_errors`` switches the robots' kinematic errors and repeatability on.
    """

    seed: int
    placement: np.ndarray | None = None
    deviations: dict[str, np.ndarray] | None = None
    robot_errors: bool = True


@dataclass(frozen=True)
class InterfaceConfig:
    """The robot interface: transport and its safe defaults.

    ``runs_in_memory``: finished runs a server keeps in memory (older ones are served from
    the archive); ``prune_profiles_after_days``: a serving station drops archived runs'
    profiles after this many days (0: never; :mod:`pathcorr.archive.retention`).
    """

    transport: str = "tcp"
    host: str = "127.0.0.1"
    port: int = 47110
    serial_device: str = ""
    baudrate: int = 115200
    max_packet_bytes: int = 65536
    idle_timeout: float = 30.0
    allow: tuple[str, ...] = ()
    runs_in_memory: int = 8
    prune_profiles_after_days: float = 0.0


@dataclass(frozen=True)
class EstimationConfig:
    """The cell file's ``[estimation]`` table: the run-level consistency check
    (:mod:`estimation.consistency`).

    ``consistency_p``: a run whose residuals have a p-value below it is a model mismatch;
    ``on_mismatch``: what such a run does: ``"flag"`` (report it), ``"inflate"`` (every
    covariance scaled by the squared residual scale) or ``"refuse"`` (all table rows rejected).
    """

    consistency_p: float = 1e-3
    on_mismatch: str = "flag"


@dataclass(frozen=True)
class Cell:
    """A whole robot cell as loaded from its file (``source``)."""

    name: str
    description: str
    source: str
    robots: tuple[RobotConfig, ...]
    sensor: SensorConfig
    workobject: WorkObjectConfig
    measurement: MeasurementProgram
    applications: tuple[ApplicationProgram, ...]
    simulation: SimulationConfig
    interface: InterfaceConfig = field(default_factory=InterfaceConfig)
    estimation: EstimationConfig = field(default_factory=EstimationConfig)

    def robot(self, name: str) -> RobotConfig:
        """The robot called ``name``; :class:`CellError` lists the valid names otherwise."""
        for r in self.robots:
            if r.name == name:
                return r
        raise CellError(unknown_choice("robot", name, [r.name for r in self.robots]))

    @property
    def measurement_robot(self) -> RobotConfig:
        """The robot that carries the sensor."""
        return self.robot(self.sensor.robot)


def nominal_tcp_on_feature(
    T_wobj_feature: np.ndarray, tilt: np.ndarray, offset: np.ndarray | None = None
) -> np.ndarray:
    """Nominal TCP pose ``T_wobj_tcp`` looking at a feature point.

    The TCP's x axis runs along the seam and its z axis into the surface
    (:data:`R_FEATURE_SENSOR`), then turned by ``tilt`` (3,) rad, applied as
    ``Rx(tilt[0])`` about the TCP x axis followed by the y and z turns (KUKA C, B, A order);
    ``offset`` (3,) m moves the TCP in the feature frame.
    """
    R = R_FEATURE_SENSOR @ rot_z(tilt[2]) @ rot_y(tilt[1]) @ rot_x(tilt[0])
    t = np.zeros(3) if offset is None else np.asarray(offset, dtype=float)
    return T_wobj_feature @ make_pose(R, t)


def build_robot(config: RobotConfig) -> Robot:
    """The nominal kinematic model (:class:`pathcorr.kinematics.robot.Robot`) of a robot of the cell."""
    if isinstance(config.kinematics, UrdfKinematics):
        return Robot.from_urdf(config.kinematics.path, config.kinematics.tip_frame, name=config.name)
    return Robot.from_opw(config.kinematics, name=config.name)
