"""Cell files: the default cell's facts, unit conversion, series expansion, frames, every
kind of malformed cell (each error naming file, field path and what was expected), URDF
robots, and the ``pathcorr cell`` commands."""

from __future__ import annotations

import os
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from robot_models import urdf_path
from scipy.spatial.transform import Rotation

from pathcorr.cell.loader import default_cell_path, load_cell, parse_cell
from pathcorr.cell.model import UrdfKinematics, build_robot
from pathcorr.cli import main
from pathcorr.errors import CellError
from pathcorr.geometry import make_pose
from pathcorr.kinematics.opw import OpwParameters

FILE = "cells/x.toml"
CELLS_DOC = Path(__file__).resolve().parents[1] / "docs" / "cells.md"
DEFAULT_TEXT = default_cell_path().read_text(encoding="utf-8")
FEATURES_MM = {f["name"]: np.array(f["points_mm"], dtype=float)
               for f in tomllib.loads(DEFAULT_TEXT)["workobject"]["features"]}
"""The default cell's feature polylines (mm) as the file gives them."""
LENGTH_MM = {k: float(np.sum(np.linalg.norm(np.diff(v, axis=0), axis=1)))
             for k, v in FEATURES_MM.items()}
"""Arclength (mm) of each default feature, computed here from the file's polylines."""
DELETE = object()
"""Marker for :func:`edited`: remove the field instead of setting it."""


def default_data() -> dict:
    """A fresh parse of the default cell's TOML text (safe to modify)."""
    return tomllib.loads(DEFAULT_TEXT)


def edited(path: str, value: object) -> dict:
    """The default cell's data with the field at ``path`` (``a.b[0].c``) set or deleted."""
    data = default_data()
    keys = [int(k) if k.isdigit() else k for k in re.findall(r"[^.\[\]]+", path)]
    node = data
    for key in keys[:-1]:
        node = node[key]
    if value is DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return data


def cell_error(data: dict) -> str:
    """The message of the :class:`CellError` that ``parse_cell`` raises for ``data``."""
    with pytest.raises(CellError) as info:
        parse_cell(data, FILE)
    return str(info.value)


def polyline_point(points: np.ndarray, at: float) -> np.ndarray:
    """Point at arclength ``at`` along a polyline (k, 3), by interpolation per coordinate."""
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
    return np.array([np.interp(at, s, points[:, i]) for i in range(3)])


def segment_direction(points: np.ndarray, at: float) -> np.ndarray:
    """Unit direction of the polyline segment holding arclength ``at``."""
    seg = np.diff(points, axis=0)
    ends = np.cumsum(np.linalg.norm(seg, axis=1))
    i = min(int(np.searchsorted(ends, at)), len(seg) - 1)
    return seg[i] / np.linalg.norm(seg[i])


def feature_frame(feature, at: float) -> np.ndarray:
    """Oracle ``T_wobj_feature``: x along the segment, z the normal, origin on the polyline."""
    x = segment_direction(feature.points, at)
    R = np.column_stack([x, np.cross(feature.normal, x), feature.normal])
    return make_pose(R, polyline_point(feature.points, at))


# ------------------------------------------------------------------ the default cell


def test_default_cell_robots(default_cell):
    assert [r.name for r in default_cell.robots] == ["meas", "weld1", "clean1", "inspect1"]
    assert [r.role for r in default_cell.robots].count("measure") == 1
    assert default_cell.measurement_robot.name == "meas"
    assert default_cell.sensor.robot == default_cell.measurement.robot == "meas"
    assert all(isinstance(r.kinematics, OpwParameters) for r in default_cell.robots)
    weld = default_cell.robot("weld1")
    # [robots.weld1.base] xyz_mm = [2500, 0, 0], abc_deg = [180, 0, 0]; tool 400 mm along z.
    np.testing.assert_allclose(weld.T_world_base, make_pose(
        Rotation.from_euler("ZYX", [180.0, 0.0, 0.0], degrees=True).as_matrix(), [2.5, 0.0, 0.0]
    ), atol=1e-15)
    np.testing.assert_allclose(weld.T_flange_tcp, make_pose(t=[0.0, 0.0, 0.4]))
    assert weld.process_tolerance == pytest.approx(0.7e-3)
    assert weld.limits.translation == pytest.approx(14e-3)
    assert weld.limits.rotation == pytest.approx(np.radians(2.0))
    assert weld.limits.rate == pytest.approx(30e-3)
    np.testing.assert_allclose(weld.limits.dof[:3], [14e-3, 12e-3, 12e-3])
    assert (weld.on_reject, weld.frame, weld.vendor) == ("stop", "wobj", "kuka")
    # Defaults where the file says nothing: meas has no on_reject, frame, vendor.
    meas = default_cell.robot("meas")
    assert (meas.on_reject, meas.frame, meas.vendor) == ("nominal", "wobj", "kuka")
    np.testing.assert_allclose(meas.kinematics.upper, np.radians([185, 35, 154, 350, 130, 350]))
    assert meas.kinematics.c2 == pytest.approx(0.680)


def test_measurement_tcp_is_sensor_mount_plus_half_range(default_cell):
    sensor = default_cell.sensor
    assert sensor.spec.standoff_min == pytest.approx(0.080)
    assert sensor.spec.standoff_max == pytest.approx(0.140)
    np.testing.assert_allclose(sensor.T_flange_sensor, make_pose(t=[0.0, 0.0, 0.115]))
    np.testing.assert_allclose(
        default_cell.measurement_robot.T_flange_tcp,
        sensor.T_flange_sensor @ sensor.T_sensor_tcp,
        atol=1e-15,
    )
    # 115 mm mount + (80 + 140) / 2 mm standoff.
    np.testing.assert_allclose(default_cell.measurement_robot.T_flange_tcp,
                               make_pose(t=[0.0, 0.0, 0.225]), atol=1e-15)
    assert sensor.trigger_latency == pytest.approx(1e-3)
    assert sensor.trigger_jitter == pytest.approx(1e-4)
    assert sensor.spec.n_points == 1280


def test_sensor_tcp_follows_a_turned_mount():
    """The TCP lies half the measuring range along the mounted sensor's own z axis."""
    data = edited("sensor.mount", {"xyz_mm": [10.0, -20.0, 115.0], "abc_deg": [30.0, 25.0, -10.0]})
    cell = parse_cell(data, FILE)
    R = Rotation.from_euler("ZYX", [30.0, 25.0, -10.0], degrees=True).as_matrix()
    expected = make_pose(R, np.array([0.010, -0.020, 0.115]) + 0.110 * R[:, 2])
    np.testing.assert_allclose(cell.measurement_robot.T_flange_tcp, expected, atol=1e-15)


def test_default_features(default_cell):
    wobj = default_cell.workobject
    assert [(f.name, f.section.kind) for f in wobj.features] == [
        ("sill", "step"), ("roof", "lap"), ("pillar", "fillet")
    ]
    for f in wobj.features:
        np.testing.assert_allclose(f.points, FEATURES_MM[f.name] * 1e-3, rtol=1e-15)
        assert f.length == pytest.approx(LENGTH_MM[f.name] * 1e-3, rel=1e-12)
        np.testing.assert_allclose(f.normal, [0.0, 0.0, 1.0])
    assert wobj.feature("sill").section.params["height"] == pytest.approx(2e-3)
    assert wobj.feature("roof").section.params["thickness"] == pytest.approx(1.5e-3)
    np.testing.assert_allclose(wobj.T_world_wobj, make_pose(
        Rotation.from_euler("ZYX", [90.0, 0.0, 0.0], degrees=True).as_matrix(), [1.25, -0.6, 0.45]
    ), atol=1e-15)
    np.testing.assert_allclose(wobj.placement_sigma, [1e-3] * 3 + [np.radians(0.15)] * 3)
    np.testing.assert_allclose(wobj.production_sigma, [0.4e-3] * 3 + [np.radians(0.05)] * 3)
    assert wobj.correlation_length == pytest.approx(0.1)


def expanded(program: dict) -> list[tuple[str, dict, float, bool]]:
    """Oracle for point expansion: (name, its table, at in m, first or last of a series);
    explicit ``points`` first, then each ``series`` as prefix + 2-digit index at evenly
    spaced positions from_mm..to_mm."""
    out = [(p["name"], p, p["at_mm"] * 1e-3, False) for p in program.get("points", [])]
    for s in program.get("series", []):
        ats = np.linspace(s["from_mm"], s["to_mm"], s["count"]) * 1e-3
        out += [(f"{s['prefix']}{i:02d}", s, a, i in (1, s["count"]))
                for i, a in enumerate(ats, start=1)]
    return out


def setting(program: dict, entry: dict, key: str, default: object) -> object:
    """A per-point setting: the point's or series' own value, else the program's, else default."""
    return entry.get(key, program.get(key, default))


def test_default_correction_points_expand_series(default_cell):
    program = default_data()["programs"]["measure"]
    points = default_cell.measurement.points
    assert len(points) == 42
    assert [p.name for p in points][:3] == ["S01", "S02", "S03"]
    assert [p.name for p in points][-1] == "B06"
    oracle = expanded(program)
    assert [p.name for p in points] == [name for name, *_ in oracle]
    for p, (_, entry, at, is_end) in zip(points, oracle, strict=True):
        assert p.at == pytest.approx(at, abs=1e-12)
        assert p.dofs == tuple(setting(program, entry, "dofs", ["y", "z"]))
        steps = [setting(program, entry, "step_mm", 4.0) * 1e-3 if d in "xyz"
                 else np.radians(setting(program, entry, "step_deg", 1.0)) for d in p.dofs]
        np.testing.assert_allclose(p.steps, steps, rtol=1e-12)
        zone_mm = setting(program, entry, "zone_mm", 0.0)
        if is_end:  # a series may stop exactly at its ends
            zone_mm = entry.get("end_zone_mm", zone_mm)
        assert p.zone == pytest.approx(zone_mm * 1e-3)
        assert p.speed == pytest.approx(setting(program, entry, "speed_mm_s", 200.0) * 1e-3)
    assert default_cell.measurement.index("R01") == 20


def test_correction_points_look_into_the_surface_on_the_feature(default_cell):
    """Untilted, the sensor TCP's z axis is opposite to the normal; the tilt turns it away."""
    program = default_data()["programs"]["measure"]
    wobj = default_cell.workobject
    tilted = 0
    for p, (_, entry, *_) in zip(default_cell.measurement.points, expanded(program), strict=True):
        f = wobj.feature(p.feature)
        np.testing.assert_allclose(p.T_wobj_feature, feature_frame(f, p.at), atol=1e-12)
        T = p.T_wobj_tcp
        np.testing.assert_allclose(T[:3, 3], polyline_point(f.points, p.at), atol=1e-12)
        tilt = Rotation.from_euler(
            "ZYX", setting(program, entry, "tilt_deg", [0.0, 0.0, 0.0])[::-1], degrees=True)
        R_untilted = T[:3, :3] @ tilt.as_matrix().T
        np.testing.assert_allclose(R_untilted[:, 2], -f.normal, atol=1e-12)
        np.testing.assert_allclose(R_untilted[:, 0], segment_direction(f.points, p.at), atol=1e-12)
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
        # Still into the surface: z against the normal by the tilt angle.
        assert -T[:3, 2] @ f.normal == pytest.approx(np.cos(tilt.magnitude()), abs=1e-12)
        assert -T[:3, 2] @ f.normal > 0.5
        tilted += tilt.magnitude() > 0.0
    assert tilted > 0  # the default cell exercises the tilt


def test_default_application_programs(default_cell):
    apps = default_cell.applications
    assert len(apps) == 3
    assert [(a.name, a.robot) for a in apps] == [
        ("weld", "weld1"), ("clean", "clean1"), ("inspect", "inspect1")
    ]
    wobj = default_cell.workobject
    for a in apps:
        program = default_data()["programs"][a.name]
        oracle = expanded(program)
        assert [p.name for p in a.points] == [name for name, *_ in oracle]
        for p, (_, entry, at, _) in zip(a.points, oracle, strict=True):
            f = wobj.feature(p.feature)
            assert p.at == pytest.approx(at, abs=1e-12)
            np.testing.assert_allclose(p.T_wobj_feature, feature_frame(f, p.at), atol=1e-12)
            abc = setting(program, entry, "tool_abc_deg", [0.0, 0.0, 0.0])
            R_tool = Rotation.from_euler("ZYX", abc, degrees=True).as_matrix()
            R_untilted = p.T_wobj_tcp[:3, :3] @ R_tool.T
            np.testing.assert_allclose(R_untilted[:, 2], -f.normal, atol=1e-12)
            np.testing.assert_allclose(p.T_wobj_tcp[:3, 3], polyline_point(f.points, p.at),
                                       atol=1e-12)
            assert p.correction_point is None


def test_default_simulation_and_interface(default_cell):
    sim = default_cell.simulation
    assert (sim.seed, sim.placement, sim.deviations, sim.robot_errors) == (
        20261213, None, None, True)
    i = default_cell.interface
    assert (i.transport, i.host, i.port, i.max_packet_bytes, i.idle_timeout) == (
        "tcp", "127.0.0.1", 47110, 65536, 30.0)
    assert default_cell.source == str(default_cell_path())


# ------------------------------------------------------------------ optional fields


def test_explicit_points_tilt_offset_and_truths():
    data = default_data()
    data["programs"]["measure"]["points"] = [{
        "name": "X1", "feature": "roof", "at_mm": 700.0, "dofs": ["z", "rz"],
        "step_mm": 2.0, "step_deg": 0.5, "zone_mm": 3.0, "tilt_deg": [10.0, 0.0, 0.0],
    }]
    data["programs"]["weld"]["tool_abc_deg"] = [20.0, 10.0, 5.0]
    data["programs"]["weld"]["points"] = [{
        "name": "W1", "feature": "sill", "at_mm": 300.0, "offset_mm": [0.0, 0.0, 5.0],
        "correction_point": "S05",
    }]
    data["simulation"]["placement"] = {"xyz_mm": [1.0, -2.0, 0.5], "rot_deg": [0.1, 0.0, -0.2]}
    data["simulation"]["deviations"] = [{"point": "S03", "xyz_mm": [0.0, 0.3, -0.2]}]
    cell = parse_cell(data, FILE)

    x1 = cell.measurement.points[0]
    assert (x1.name, x1.dofs, x1.zone) == ("X1", ("z", "rz"), pytest.approx(3e-3))
    np.testing.assert_allclose(x1.steps, [2e-3, np.radians(0.5)])
    roof = cell.workobject.feature("roof")
    # Tilt about the TCP's own x axis, the TCP looking down the normal before the tilt.
    R_tcp = np.diag([1.0, -1.0, -1.0]) @ Rotation.from_euler("x", 10.0, degrees=True).as_matrix()
    np.testing.assert_allclose(x1.T_wobj_tcp, feature_frame(roof, 0.7) @ make_pose(R_tcp),
                               atol=1e-12)
    assert np.degrees(np.arccos(-x1.T_wobj_tcp[:3, 2] @ roof.normal)) == pytest.approx(10.0)

    weld = cell.applications[0]
    w1 = weld.points[0]
    assert (w1.name, w1.correction_point) == ("W1", "S05")
    sill = cell.workobject.feature("sill")
    # Tool orientation: KUKA A, B, C relative to the untilted TCP; offset in the feature frame.
    R_tool = np.diag([1.0, -1.0, -1.0]) @ Rotation.from_euler(
        "ZYX", [20.0, 10.0, 5.0], degrees=True).as_matrix()
    np.testing.assert_allclose(
        w1.T_wobj_tcp, feature_frame(sill, 0.3) @ make_pose(t=[0.0, 0.0, 0.005]) @ make_pose(R_tool),
        atol=1e-12,
    )
    # The series after the explicit point carry the program-level tool_abc_deg.
    p2 = weld.points[1]
    np.testing.assert_allclose(p2.T_wobj_tcp, feature_frame(sill, p2.at) @ make_pose(R_tool),
                               atol=1e-12)

    np.testing.assert_allclose(cell.simulation.placement,
                               [1e-3, -2e-3, 0.5e-3, np.radians(0.1), 0.0, np.radians(-0.2)])
    assert set(cell.simulation.deviations) == {"S03"}
    np.testing.assert_allclose(cell.simulation.deviations["S03"], [0.0, 0.3e-3, -0.2e-3, 0, 0, 0])


def test_series_single_point_and_default_range():
    data = default_data()
    data["programs"]["measure"]["series"][2] = {"feature": "pillar", "count": 1, "prefix": "P"}
    data["programs"]["clean"]["series"][0] = {"feature": "sill", "count": 5, "prefix": "C"}
    cell = parse_cell(data, FILE)
    assert [(p.name, p.at) for p in cell.measurement.points if p.feature == "pillar"] == [
        ("P01", 0.0)]
    np.testing.assert_allclose([p.at for p in cell.applications[1].points],
                               np.linspace(0.0, LENGTH_MM["sill"] * 1e-3, 5))


# ------------------------------------------------------------------ malformed cells

MALFORMED: list[tuple[str, str, object, str, str]] = [
    # (id, field edited, new value, field named in the error, expected message after it)
    ("missing field", "robots.weld1.process_tolerance_mm", DELETE, "",
     "missing required field"),
    ("missing table", "sensor.mount", DELETE, "", "missing required field"),
    ("wrong type", "sensor.fov_width_mm", "40", "", "expected a finite number, got '40'"),
    ("bool is no number", "robots.weld1.accuracy.absolute_mm", True, "",
     "expected a finite number, got True"),
    ("not a table", "robots.weld1.tool", 5, "", "expected a table, got int"),
    ("vector length", "robots.weld1.tool.xyz_mm", [0.0, 400.0], "", "expected 3 numbers, got 2"),
    ("polyline row", "workobject.features[0].points_mm[1]", [1200.0, 0.0], "",
     "expected 3 numbers, got [1200.0, 0.0]"),
    ("unknown top-level key", "extras", {}, "",
     "unknown key; valid keys here: cell, estimation, interface, programs, robots, sensor, simulation, "
     "workobject"),
    ("unknown nested key", "robots.weld1.accuracy.repeat_mm", 0.1, "",
     "unknown key; valid keys here: absolute_mm, repeatability_mm"),
    ("unknown key in a series", "programs.measure.series[0].prefx", "S", "",
     "unknown key; did you mean 'prefix'? valid keys here: "),
    ("unknown robot in program", "programs.weld.robot", "weld9", "",
     "expected one of weld1, clean1, inspect1, meas, got 'weld9'"),
    ("unknown sensor robot", "sensor.robot", "nobody", "",
     "expected one of meas, got 'nobody'"),
    ("unknown feature", "programs.measure.series[0].feature", "door", "",
     "expected one of sill, roof, pillar, got 'door'"),
    ("unknown role", "robots.weld1.role", "paint", "",
     "expected one of measure, weld, clean, inspect, seal, handle, got 'paint'"),
    ("no measurement robot", "robots.meas.role", "weld", "robots",
     'expected at least one robot with role = "measure"'),
    ("negative tolerance", "robots.weld1.process_tolerance_mm", -0.7, "",
     "expected a positive number, got -0.7"),
    ("negative sigma", "workobject.placement_sigma_mm", [1.0, -1.0, 1.0], "",
     "expected numbers >= 0, got [1.0, -1.0, 1.0]"),
    ("unreadable URDF", "robots.weld1.kinematics", {"type": "urdf", "urdf": "missing.urdf"},
     "robots.weld1.kinematics.urdf", "expected a readable URDF file, got 'missing.urdf'"),
    ("urdf without path", "robots.weld1.kinematics.type", "urdf", "robots.weld1.kinematics.urdf",
     "missing required field"),
    ("bad OPW signs", "robots.weld1.kinematics.signs", [-1, 1, 1, -1, 1, 0], "",
     "expected 6 values of +1 or -1, got [-1.0, 1.0, 1.0, -1.0, 1.0, 0.0]"),
    ("OPW length", "robots.weld1.kinematics.c2_mm", 0.0, "", "expected a positive length, got 0.0"),
    ("lower >= upper", "robots.meas.kinematics.lower_deg[1]", 35.0, "robots.meas.kinematics.lower_deg",
     "expected each lower limit below its upper_deg limit, got [-185.0, 35.0"),
    ("unknown section kind", "workobject.features[0].kind", "butt", "",
     "expected one of step, lap, fillet, vgroove, got 'butt'"),
    ("unknown section parameter", "workobject.features[0].section", {"depth_mm": 1.0},
     "workobject.features[0].section.depth_mm",
     "unknown parameter for a step section; valid: extent_mm, height_mm, side"),
    ("section parameter without unit", "workobject.features[0].section", {"height": 2.0},
     "workobject.features[0].section.height",
     "unknown parameter for a step section; valid: extent_mm, height_mm, side"),
    ("section out of its domain", "workobject.features[1].section",
     {"thickness_mm": 1.5, "overlap_mm": 40.0}, "workobject.features[1].section",
     "lap section: overlap"),
    ("duplicate feature", "workobject.features[1].name", "sill", "workobject.features",
     "expected unique feature names, got ['sill', 'sill', 'pillar']"),
    ("normal along the seam", "workobject.features[0].normal", [1.0, 0.0, 0.0], "",
     "must not be parallel to the feature's segments"),
    ("tool on measurement robot", "robots.meas.tool", {"xyz_mm": [0.0, 0.0, 100.0]}, "",
     "the measurement robot's TCP is the sensor TCP"),
    ("duplicate point names", "programs.measure.points",
     [{"name": "S01", "feature": "sill", "at_mm": 100.0}], "", "duplicate point names S01"),
    ("at_mm beyond the feature", "programs.measure.points",
     [{"name": "P1", "feature": "sill", "at_mm": LENGTH_MM["sill"] + 50.0}],
     "programs.measure.points[0].at_mm",
     f"expected a position within the feature's {LENGTH_MM['sill']:.1f} mm, got "),
    ("to_mm beyond the feature", "programs.weld.series[0].to_mm", LENGTH_MM["sill"] + 1.0, "",
     "expected a value from from_mm (30.0 mm) to the feature's length ("
     f"{round(LENGTH_MM['sill'], 5)} mm), got "),
    ("count zero", "programs.measure.series[0].count", 0, "", "expected an integer >= 1, got 0"),
    ("count not integer", "programs.measure.series[0].count", 2.5, "",
     "expected an integer, got 2.5"),
    ("DOFs out of order", "programs.measure.series[0].dofs", ["z", "y"], "",
     "expected a non-empty subset of x, y, z, rx, ry, rz in that order, got ['z', 'y']"),
    ("unknown DOF", "programs.measure.series[0].dofs", ["y", "q"], "",
     "expected a non-empty subset of x, y, z, rx, ry, rz in that order, got ['y', 'q']"),
    ("no DOF", "programs.measure.series[0].dofs", [], "",
     "expected a non-empty subset of x, y, z, rx, ry, rz in that order, got []"),
    ("unknown correction point", "programs.weld.series[0].correction_point", "ZZ", "",
     "expected one of S01, S02, S03"),
    ("unknown deviation point", "simulation.deviations", [{"point": "X1", "xyz_mm": [0, 0, 0]}],
     "simulation.deviations[0].point", "expected one of S01, S02"),
    ("fraction out of range", "sensor.dropout_fraction", 0.95, "",
     "expected a number <= 0.9, got 0.95"),
    ("unknown transport", "interface.transport", "udp", "", "expected one of tcp, serial, got 'udp'"),
    ("unknown mismatch action", "estimation", {"on_mismatch": "ignore"}, "estimation.on_mismatch",
     "expected one of flag, inflate, refuse, got 'ignore'"),
    ("consistency p out of range", "estimation", {"consistency_p": 0.9}, "estimation.consistency_p",
     "expected a number <= 0.5, got 0.9"),
]


@pytest.mark.parametrize(
    ("field", "value", "named", "expected"), [m[1:] for m in MALFORMED], ids=[m[0] for m in MALFORMED]
)
def test_malformed_cell_names_file_field_and_expectation(field, value, named, expected):
    named = named or field
    message = cell_error(edited(field, value))
    assert message.startswith(f"{FILE}: {named}: {expected}"), message


def test_standoff_max_not_above_min_is_a_cell_error():
    message = cell_error(edited("sensor.standoff_max_mm", 70.0))
    assert message.startswith(f"{FILE}: sensor.standoff_max_mm: expected ")


def test_sensor_must_sit_on_the_measurement_program_robot():
    data = edited("sensor.robot", "clean1")
    del data["robots"]["clean1"]["tool"]
    assert cell_error(data).startswith(f"{FILE}: sensor.robot: expected ")


def test_port_above_65535_is_a_cell_error():
    assert cell_error(edited("interface.port", 70000)).startswith(f"{FILE}: interface.port: expected ")


def test_home_outside_joint_limits_is_a_cell_error():
    message = cell_error(edited("robots.weld1.home_deg", [0.0, -90.0, 100.0, 0.0, 80.0, 400.0]))
    assert message.startswith(f"{FILE}: robots.weld1.home_deg: expected ")


# ------------------------------------------------------------------ files


def test_load_cell_bad_toml_syntax(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text(DEFAULT_TEXT.replace('name = "biw-side-panel"', 'name = "biw-side-panel'))
    with pytest.raises(CellError, match=rf"^{re.escape(str(path))}: not valid TOML: .*line 8"):
        load_cell(path)


def test_load_cell_missing_file(tmp_path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(CellError) as info:
        load_cell(path)
    assert str(info.value) == f"{path}: cannot read the cell file (No such file or directory)"


def test_load_cell_reports_its_path_in_errors(tmp_path):
    path = tmp_path / "cell.toml"
    path.write_text(DEFAULT_TEXT.replace("c3_mm = 1200.0", "c3_mm = [1200.0]"))
    with pytest.raises(CellError) as info:
        load_cell(path)
    assert str(info.value) == (
        f"{path}: robots.weld1.kinematics.c3_mm: expected a finite number, got [1200.0]"
    )


def _with_urdf(robot: str, urdf: str) -> str:
    """The default cell text with ``robot``'s kinematics replaced by a URDF reference."""
    start = DEFAULT_TEXT.index(f"[robots.{robot}.kinematics]")
    end = DEFAULT_TEXT.index(f"[robots.{robot}.base]")
    block = f'[robots.{robot}.kinematics]\ntype = "urdf"\nurdf = "{urdf}"\ntip_frame = "tool0"\n'
    return DEFAULT_TEXT[:start] + block + DEFAULT_TEXT[end:]


def test_urdf_robot_cell_loads(tmp_path):
    urdf = urdf_path("kuka_kr16_2")  # the project's own KR 16-2 model (tests/robot_models.py)
    absolute = tmp_path / "absolute.toml"
    absolute.write_text(_with_urdf("clean1", str(urdf)))
    cell = load_cell(absolute)
    kin = cell.robot("clean1").kinematics
    assert isinstance(kin, UrdfKinematics)
    assert (kin.path, kin.tip_frame) == (urdf, "tool0")
    robot = build_robot(cell.robot("clean1"))
    assert robot.nq == 6
    # KR 16-2 tool0 at q = 0 (FACTS.md): (1.768, 0, 0.640) m.
    np.testing.assert_allclose(robot.fk(np.zeros(6))[:3, 3], [1.768, 0.0, 0.640], atol=1e-3)

    # A relative path is resolved against the cell file's directory.
    sub = tmp_path / "cells"
    sub.mkdir()
    relative = sub / "relative.toml"
    relative.write_text(_with_urdf("clean1", os.path.relpath(urdf, sub)))
    assert load_cell(relative).robot("clean1").kinematics.path.resolve() == urdf.resolve()


# ------------------------------------------------------------------ CLI


def test_cli_cell_check(tmp_path, capsys):
    assert main(["cell", "check", str(default_cell_path())]) == 0
    out = capsys.readouterr().out
    assert out.strip() == f"{default_cell_path()}: ok (4 robots, 42 correction points)"

    bad = tmp_path / "bad.toml"
    text = DEFAULT_TEXT.replace("[robots.weld1.tool]               # welding torch\n"
                                "xyz_mm = [0.0, 0.0, 400.0]",
                                "[robots.weld1.tool]\nxyz_mm = [0.0, 400.0]")
    assert text != DEFAULT_TEXT
    bad.write_text(text)
    assert main(["cell", "check", str(bad)]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.strip() == (
        f"pathcorr: error: {bad}: robots.weld1.tool.xyz_mm: expected 3 numbers, got 2"
    )


def test_cli_cell_show(capsys):
    assert main(["cell", "show"]) == 0
    out = capsys.readouterr().out
    for name in ("meas", "weld1", "clean1", "inspect1"):
        assert re.search(rf"^\s*{name}\s", out, re.M), name
    rows: dict[str, list[str]] = {}
    lines = out.splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("feature"))
    assert "length [mm]" in lines[header]
    for line in lines[header + 2:header + 5]:
        cols = line.split()
        rows[cols[0]] = cols[1:]
    counts = {name: sum(s["feature"] == name for s in default_data()["programs"]["measure"]["series"])
              for name in LENGTH_MM}
    assert set(rows) == set(LENGTH_MM)
    for (name, kind), n in zip((("sill", "step"), ("roof", "lap"), ("pillar", "fillet")),
                               (20, 16, 6), strict=True):
        assert rows[name][:3] == [kind, f"{LENGTH_MM[name]:.3f}", str(n)]
        assert counts[name] == 1


def test_cli_cell_show_bad_path(tmp_path, capsys):
    path = tmp_path / "none.toml"
    assert main(["cell", "show", str(path)]) == 1
    assert "cannot read the cell file" in capsys.readouterr().err


# ------------------------------------------------------------------ docs/cells.md


def _doc_toml_blocks() -> list[str]:
    return re.findall(r"```toml\n(.*?)```", CELLS_DOC.read_text(encoding="utf-8"), re.S)


def test_minimal_cell_of_the_reference_loads(tmp_path):
    (block,) = _doc_toml_blocks()
    path = tmp_path / "minimal.toml"
    path.write_text(block)
    cell = load_cell(path)
    assert [p.name for p in cell.measurement.points] == [f"E{i:02d}" for i in range(1, 11)]
    assert cell.applications[0].points[0].correction_point == "E05"
    np.testing.assert_allclose(cell.measurement_robot.T_flange_tcp[:3, 3], [0.0, 0.0, 0.225])


def _keys(node: object) -> set[str]:
    """Every key of a parsed TOML document (tables, arrays of tables, inline tables)."""
    out: set[str] = set()
    if isinstance(node, dict):
        for k, v in node.items():
            out.add(k)
            out |= _keys(v)
    elif isinstance(node, list):
        for v in node:
            out |= _keys(v)
    return out


def test_reference_documents_every_key_of_the_default_cell():
    doc = CELLS_DOC.read_text(encoding="utf-8")
    names = {"meas", "weld1", "clean1", "inspect1", "weld", "clean", "inspect"}  # user's names
    forms = ("`{}`", "[{}]", "[{}.", ".{}]", "[[{}")
    missing = sorted(k for k in _keys(default_data()) - names
                     if not any(form.format(k) in doc for form in forms))
    assert missing == []
