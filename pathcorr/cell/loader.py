"""Load and validate a cell file (TOML, mm and degrees) into a :class:`pathcorr.cell.model.Cell`.

The file format is documented in ``docs/cells.md``; ``cells/default.toml`` is the embedded
default. Every error names the file and the field path: ``cells/x.toml:
robots.weld1.tool.xyz_mm: expected 3 numbers, got 2``.
"""

from __future__ import annotations

import tomllib
from dataclasses import replace
from importlib import resources
from pathlib import Path

import numpy as np

from estimation.consistency import ON_MISMATCH
from pathcorr.cell.configuration import read_configuration
from pathcorr.cell.model import (
    CORRECTION_FRAMES,
    ON_REJECT,
    ROLES,
    VENDORS,
    Accuracy,
    ApplicationProgram,
    Cell,
    CorrectionPoint,
    EstimationConfig,
    FeatureConfig,
    InterfaceConfig,
    Limits,
    MeasurementProgram,
    PathPoint,
    RobotConfig,
    SensorConfig,
    SimulationConfig,
    UrdfKinematics,
    WorkObjectConfig,
    nominal_tcp_on_feature,
)
from pathcorr.cell.schema import Table, show
from pathcorr.errors import CellError, PathcorrError
from pathcorr.geometry import DOF_NAMES, make_pose, rotation_from_kuka_abc
from pathcorr.kinematics.opw import OpwParameters
from pathcorr.sensor.laser import SensorSpec
from pathcorr.sensor.sections import SECTION_KINDS, build_section, section_params

DEFAULT_CELL = "default.toml"


def default_cell_path() -> Path:
    """Path of the embedded default cell: installed with the package, or in a source checkout."""
    try:
        return Path(str(resources.files("pathcorr._cells") / DEFAULT_CELL))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / "cells" / DEFAULT_CELL


def load_cell(path: str | Path | None = None) -> Cell:
    """Read and validate the cell file at ``path`` (the embedded default when ``None``)."""
    path = default_cell_path() if path is None else Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CellError(f"{path}: cannot read the cell file ({exc.strerror})") from exc
    return parse_cell_text(text, str(path))


def parse_cell_text(text: str, source: str) -> Cell:
    """Validate a cell file's ``text`` as read from ``source`` (relative paths, e.g. a URDF, from
    its folder): an archived cell is parsed as its file was loaded."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CellError(f"{source}: not valid TOML: {exc}") from exc
    return parse_cell(data, source, base_dir=Path(source).parent)


def _pose(t: Table) -> np.ndarray:
    """A pose from ``xyz_mm`` and ``abc_deg`` (KUKA Z-Y-X Euler) fields of table ``t``."""
    xyz = t.vector("xyz_mm", 3, default=[0.0, 0.0, 0.0])
    abc = t.vector("abc_deg", 3, default=[0.0, 0.0, 0.0])
    t.done()
    return make_pose(rotation_from_kuka_abc(np.degrees(abc)), xyz)


def _sigma6(t: Table, prefix: str) -> np.ndarray:
    """A 1-sigma 6-vector from ``<prefix>_mm`` (3,) and ``<prefix>_deg`` (3,)."""
    return np.concatenate([
        t.vector(f"{prefix}_mm", 3, minimum=0.0), t.vector(f"{prefix}_deg", 3, minimum=0.0)
    ])


def _kinematics(t: Table, base_dir: Path) -> OpwParameters | UrdfKinematics:
    kind = t.text("type", choices=("opw", "urdf"))
    if kind == "urdf":
        urdf = Path(t.text("urdf"))
        urdf = urdf if urdf.is_absolute() else base_dir / urdf
        if not urdf.is_file():
            raise t.error("urdf", "a readable URDF file", str(urdf))
        out = UrdfKinematics(urdf, t.text("tip_frame", default="tool0"))
        t.done()
        return out
    lengths = {k: t.number(f"{k}_mm") for k in ("a1", "a2", "b", "c1", "c2", "c3", "c4")}
    for k in ("c2", "c3"):
        if lengths[k] <= 0:
            raise t.error(f"{k}_mm", "a positive length", lengths[k] * 1e3)
    signs = t.vector("signs", 6)
    if not np.all(np.isin(signs, (-1.0, 1.0))):
        raise t.error("signs", "6 values of +1 or -1", signs.tolist())
    lower, upper = t.vector("lower_deg", 6), t.vector("upper_deg", 6)
    if np.any(lower >= upper):
        raise t.error("lower_deg", "each lower limit below its upper_deg limit", np.degrees(lower).tolist())
    out = OpwParameters(
        **lengths, offsets=t.vector("offsets_deg", 6), signs=signs, lower=lower, upper=upper
    )
    t.done()
    return out


def _robot(name: str, t: Table, base_dir: Path) -> RobotConfig:
    acc = t.table("accuracy")
    accuracy = Accuracy(
        acc.number("repeatability_mm", positive=True), acc.number("absolute_mm", positive=True)
    )
    acc.done()
    lim = t.table("limits")
    limits = Limits(
        translation=lim.number("translation_mm", positive=True),
        rotation=lim.number("rotation_deg", positive=True),
        dof=np.concatenate([
            lim.vector("dof_mm", 3, default=[1e9] * 3, minimum=0.0),
            lim.vector("dof_deg", 3, default=[1e9] * 3, minimum=0.0),
        ]),
        rate=lim.number("rate_mm_per_m", positive=True) * 1e-3,
    )
    lim.done()
    kin = _kinematics(t.table("kinematics"), base_dir)
    home = t.vector("home_deg", 6)
    if isinstance(kin, OpwParameters) and np.any((home < kin.lower) | (home > kin.upper)):
        got = np.degrees(home).round(3).tolist()
        raise t.error("home_deg", "joint values within lower_deg..upper_deg", got)
    robot = RobotConfig(
        name=name,
        role=t.text("role", choices=ROLES),
        kinematics=kin,
        T_world_base=_pose(t.table("base", default={})),
        T_flange_tcp=_pose(t.table("tool", default={})),
        home=home,
        accuracy=accuracy,
        limits=limits,
        process_tolerance=t.number("process_tolerance_mm", positive=True),
        on_reject=t.text("on_reject", default="nominal", choices=ON_REJECT),
        frame=t.text("frame", default="wobj", choices=CORRECTION_FRAMES),
        vendor=t.text("vendor", default="kuka", choices=VENDORS),
    )
    t.done()
    return robot


def _sensor(t: Table, robots: tuple[RobotConfig, ...]) -> SensorConfig:
    robot = t.text("robot", choices=[r.name for r in robots if r.role == "measure"])
    standoff_min = t.number("standoff_min_mm", positive=True)
    standoff_max = t.number("standoff_max_mm", positive=True)
    if standoff_max <= standoff_min:
        raise t.error("standoff_max_mm", "a value above standoff_min_mm", standoff_max * 1e3)
    spec = SensorSpec(
        fov_width=t.number("fov_width_mm", positive=True),
        standoff_min=standoff_min,
        standoff_max=standoff_max,
        n_points=t.integer("points_per_profile", minimum=16),
        noise_sigma=t.number("noise_mm", minimum=0.0),
        dropout_fraction=t.number("dropout_fraction", default=0.0, minimum=0.0, maximum=0.9),
        outlier_fraction=t.number("outlier_fraction", default=0.0, minimum=0.0, maximum=0.5),
        camera_baseline=t.number("camera_baseline_mm", default=0.0),
    )
    sensor = SensorConfig(
        robot=robot,
        T_flange_sensor=_pose(t.table("mount")),
        spec=spec,
        trigger_latency=t.number("trigger_latency_ms", minimum=0.0),
        trigger_jitter=t.number("trigger_jitter_ms", minimum=0.0),
    )
    t.done()
    return sensor


def _feature(t: Table) -> FeatureConfig:
    name = t.text("name")
    kind = t.text("kind", choices=SECTION_KINDS)
    sec = t.table("section", default={})
    valid = {_section_key(name): name for name in section_params(kind)}
    params = {}
    for key in list(sec.data):
        if key not in valid:
            raise CellError(
                f"{sec.where(key)}: unknown parameter for a {kind} section; valid: "
                + ", ".join(sorted(valid))
            )
        params[valid[key]] = sec.number(key)
    sec.done()
    try:
        section = build_section(kind, params)
    except PathcorrError as exc:
        raise CellError(f"{t.where('section')}: {exc}") from exc
    points = t.matrix("points_mm", 3, min_rows=2)
    if np.any(np.linalg.norm(np.diff(points, axis=0), axis=1) < 1e-6):
        raise t.error("points_mm", "distinct consecutive points")
    normal = t.vector("normal", 3)
    if np.linalg.norm(normal) < 1e-9:
        raise t.error("normal", "a non-zero vector", normal.tolist())
    t.done()
    normal = normal / np.linalg.norm(normal)
    tangents = np.diff(points, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    if np.any(np.abs(tangents @ normal) > 0.99):
        raise CellError(f"{t.where('normal')}: must not be parallel to the feature's segments")
    return FeatureConfig(name, section, points, normal)


def _section_key(name: str) -> str:
    """The cell-file key of a section parameter: lengths in mm, angles in degrees."""
    if name == "side":
        return name
    return name + ("_deg" if "angle" in name else "_mm")


def _workobject(t: Table) -> WorkObjectConfig:
    features = tuple(_feature(f) for f in t.tables("features"))
    if not features:
        raise t.error("features", "at least one [[workobject.features]]")
    names = [f.name for f in features]
    if len(set(names)) != len(names):
        raise t.error("features", "unique feature names", names)
    wobj = WorkObjectConfig(
        name=t.text("name"),
        T_world_wobj=_pose(t.table("pose")),
        placement_sigma=_sigma6(t, "placement_sigma"),
        production_sigma=_sigma6(t, "production_sigma"),
        correlation_length=t.number("correlation_length_mm", positive=True),
        features=features,
    )
    t.done()
    return wobj


Entry = tuple[str, str, float, Table, bool]


def _positions(t: Table, wobj: WorkObjectConfig) -> tuple[list[Entry], list[Table]]:
    """Expand a program's ``points`` and ``series`` into (name, feature, at, table, is_end).

    ``is_end`` marks the first and last point of a series. Also returns the tables read,
    so the caller can check them for unknown keys.
    """
    out = []
    point_tables, series_tables = t.tables("points", default=[]), t.tables("series", default=[])
    for p in point_tables:
        feature = p.text("feature", choices=[f.name for f in wobj.features])
        at = p.number("at_mm", minimum=0.0)
        length = wobj.feature(feature).length
        if at > length + 1e-9:
            raise p.error("at_mm", f"a position within the feature's {length * 1e3:.1f} mm", at * 1e3)
        out.append((p.text("name"), feature, at, p, False))
    for s in series_tables:
        feature = s.text("feature", choices=[f.name for f in wobj.features])
        length = wobj.feature(feature).length
        start = s.number("from_mm", default=0.0, minimum=0.0)
        stop = s.number("to_mm", default=length * 1e3, minimum=0.0)
        if stop > length + 1e-9 or stop < start:
            raise s.error("to_mm", f"a value from from_mm ({show(start * 1e3)} mm) to the feature's "
                          f"length ({show(length * 1e3)} mm)", stop * 1e3)
        count = s.integer("count", minimum=1)
        prefix = s.text("prefix")
        ats = np.linspace(start, stop, count) if count > 1 else np.array([start])
        out.extend((f"{prefix}{i + 1:02d}", feature, float(a), s, i in (0, count - 1))
                   for i, a in enumerate(ats))
    names = [o[0] for o in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise CellError(f"{t.where('points')}: duplicate point names {', '.join(dup)}")
    if not out:
        raise t.error("points", "at least one point (points or series)")
    return out, point_tables + series_tables


def _measurement(t: Table, wobj: WorkObjectConfig, robots: tuple[RobotConfig, ...]) -> MeasurementProgram:
    robot = t.text("robot", choices=[r.name for r in robots if r.role == "measure"])
    defaults = {
        "dofs": t.strings("dofs", default=["y", "z"]),
        "step_mm": t.number("step_mm", default=4.0, positive=True),
        "step_deg": t.number("step_deg", default=1.0, positive=True),
        "zone_mm": t.number("zone_mm", default=0.0, minimum=0.0),
        "speed_mm_s": t.number("speed_mm_s", default=200.0, positive=True),
        "tilt_deg": t.vector("tilt_deg", 3, default=[0.0, 0.0, 0.0]),
    }
    program_config = read_configuration(t)
    points = []
    entries, tables = _positions(t, wobj)
    for name, feature, at, p, is_end in entries:
        dofs = p.strings("dofs", default=list(defaults["dofs"]))
        if not dofs or list(dofs) != [d for d in DOF_NAMES if d in dofs] or len(set(dofs)) != len(dofs):
            raise p.error("dofs", f"a non-empty subset of {', '.join(DOF_NAMES)} in that order", list(dofs))
        step_t = p.number("step_mm", default=defaults["step_mm"] * 1e3, positive=True)
        step_r = p.number("step_deg", default=np.degrees(defaults["step_deg"]), positive=True)
        steps = np.array([step_t if d in ("x", "y", "z") else step_r for d in dofs])
        tilt = p.vector("tilt_deg", 3, default=np.degrees(defaults["tilt_deg"]).tolist())
        T_feature = wobj.feature(feature).frame_at(at)
        zone = p.number("zone_mm", default=defaults["zone_mm"] * 1e3, minimum=0.0)
        if is_end:  # a series may stop exactly where it joins another feature
            zone = p.number("end_zone_mm", default=zone * 1e3, minimum=0.0)
        points.append(CorrectionPoint(
            name, feature, at, tuple(dofs), steps,
            zone=zone,
            speed=p.number("speed_mm_s", default=defaults["speed_mm_s"] * 1e3, positive=True),
            T_wobj_tcp=nominal_tcp_on_feature(T_feature, tilt),
            T_wobj_feature=T_feature,
            configuration=read_configuration(p, default=program_config),
        ))
    for table in tables:
        table.done()
    t.done()
    return MeasurementProgram(robot, tuple(points))


def _application(name: str, t: Table, cell_parts: dict) -> ApplicationProgram:
    robots, wobj, meas = cell_parts["robots"], cell_parts["wobj"], cell_parts["meas"]
    robot = t.text("robot", choices=[r.name for r in robots if r.role != "measure"] + [meas.robot])
    tool_abc = t.vector("tool_abc_deg", 3, default=[0.0, 0.0, 0.0])
    points = []
    entries, tables = _positions(t, wobj)
    for pname, feature, at, p, _ in entries:
        cp = p.text("correction_point", default="") or None
        if cp is not None and cp not in {q.name for q in meas.points}:
            raise p.error("correction_point", "one of " + ", ".join(q.name for q in meas.points), cp)
        abc = p.vector("tool_abc_deg", 3, default=np.degrees(tool_abc).tolist())
        offset = p.vector("offset_mm", 3, default=[0.0, 0.0, 0.0])
        T_feature = wobj.feature(feature).frame_at(at)
        T = nominal_tcp_on_feature(T_feature, abc[::-1], offset)
        points.append(PathPoint(pname, feature, at, T, T_feature, cp))
    for table in tables:
        table.done()
    t.done()
    return ApplicationProgram(name, robot, tuple(points))


def _simulation(t: Table, meas: MeasurementProgram) -> SimulationConfig:
    placement = None
    if t.has("placement"):
        pl = t.table("placement")
        placement = np.concatenate([pl.vector("xyz_mm", 3), pl.vector("rot_deg", 3)])
        pl.done()
    deviations = None
    if t.has("deviations"):
        deviations = {}
        names = [p.name for p in meas.points]
        for d in t.tables("deviations"):
            point = d.text("point", choices=names)
            deviations[point] = np.concatenate(
                [d.vector("xyz_mm", 3), d.vector("rot_deg", 3, default=[0.0] * 3)]
            )
            d.done()
    sim = SimulationConfig(
        seed=t.integer("seed", default=0, minimum=0),
        placement=placement,
        deviations=deviations,
        robot_errors=t.flag("robot_errors", default=True),
    )
    t.done()
    return sim


def _interface(t: Table) -> InterfaceConfig:
    transport = t.text("transport", default="tcp", choices=("tcp", "serial"))
    if transport == "serial" and not t.raw("serial_device", default=""):
        raise t.error("serial_device", "a device path (e.g. /dev/ttyUSB0) for transport = \"serial\"")
    out = InterfaceConfig(
        transport=transport,
        host=t.text("host", default="127.0.0.1"),
        port=t.integer("port", default=47110, minimum=0, maximum=65535),
        serial_device=t.text("serial_device", default=""),
        baudrate=t.integer("baudrate", default=115200, minimum=300),
        max_packet_bytes=t.integer("max_packet_bytes", default=65536, minimum=266),
        idle_timeout=t.number("idle_timeout_s", default=30.0, positive=True),
        allow=t.strings("allow", default=[]),
        runs_in_memory=t.integer("runs_in_memory", default=8, minimum=1),
        prune_profiles_after_days=t.number("prune_profiles_after_days", default=0.0, minimum=0.0),
    )
    t.done()
    return out


def _estimation(t: Table) -> EstimationConfig:
    out = EstimationConfig(
        consistency_p=t.number("consistency_p", default=1e-3, positive=True, maximum=0.5),
        on_mismatch=t.text("on_mismatch", default="flag", choices=ON_MISMATCH),
    )
    t.done()
    return out


def _with_sensor_tcp(robot: RobotConfig, sensor: SensorConfig, top: Table) -> RobotConfig:
    """The measurement robot's TCP is the sensor TCP: derived, never typed twice."""
    if robot.name != sensor.robot:
        return robot
    if "tool" in top.data["robots"][robot.name]:
        raise CellError(
            f"{top.where('robots.' + robot.name + '.tool')}: the measurement robot's TCP is the "
            "sensor TCP (sensor.mount + half the measuring range); remove this table"
        )
    return replace(robot, T_flange_tcp=sensor.T_flange_sensor @ sensor.T_sensor_tcp)


def parse_cell(data: dict, file: str, base_dir: Path | None = None) -> Cell:
    """Validate parsed TOML ``data`` (from ``file``) into a :class:`Cell`."""
    base_dir = Path(".") if base_dir is None else base_dir
    top = Table(data, file, "")
    head = top.table("cell")
    robots = tuple(_robot(n, rt, base_dir) for n, rt in top.table("robots").children())
    if not any(r.role == "measure" for r in robots):
        raise top.error("robots", "at least one robot with role = \"measure\"")
    sensor = _sensor(top.table("sensor"), robots)
    robots = tuple(_with_sensor_tcp(r, sensor, top) for r in robots)
    wobj = _workobject(top.table("workobject"))
    programs = top.table("programs")
    meas = _measurement(programs.table("measure"), wobj, robots)
    if meas.robot != sensor.robot:
        raise CellError(
            f"{programs.where('measure.robot')}: expected the robot carrying the sensor "
            f"({sensor.robot!r}), got {meas.robot!r}"
        )
    parts = {"robots": robots, "wobj": wobj, "meas": meas}
    apps = tuple(_application(n, pt, parts) for n, pt in programs.children() if n != "measure")
    programs.done()
    cell = Cell(
        name=head.text("name"),
        description=head.text("description", default=""),
        source=file,
        robots=robots,
        sensor=sensor,
        workobject=wobj,
        measurement=meas,
        applications=apps,
        simulation=_simulation(top.table("simulation", default={}), meas),
        interface=_interface(top.table("interface", default={})),
        estimation=_estimation(top.table("estimation", default={})),
    )
    head.done()
    top.done()
    return cell
