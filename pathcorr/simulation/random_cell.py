"""Random valid cells for tests: robot family, placement, work object, features, points, limits.

:func:`random_cell_data` draws a cell as the data :func:`pathcorr.cell.loader.parse_cell`
takes (mm and deg, as in a cell file); :func:`random_cell_text` is its TOML text. Drawn:
the measurement robot's family (:data:`pathcorr.simulation.robot_families.FAMILIES`), its
base height and heading; a work object lying flat, upright or inclined, turned about its
normal, within the robot's reach; 2-4 features of the kinds step / lap / fillet / vgroove
with random sections and gentle curvature; 20-120 correction points; a sensor possibly on
an angled bracket; 1-2 application robots of random families, accuracy 0.2-1.0 mm, random
limits, ``on_reject`` and table frame; tolerances of placement and production.

Every cell returned loads, and is checked on the simulator's nominal world before it is
returned: every robot reaches every point of its programs along the path (inverse
kinematics warm-started from its home, the simulator's controller), and the sensor finds
the feature at every correction point and at every elemental move of its training. A draw
that fails a check is redrawn from the same ``rng``: same seed, same cell.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pathcorr.cell.loader import parse_cell
from pathcorr.cell.model import Cell, build_robot
from pathcorr.cell.toml_text import cell_toml
from pathcorr.correction.pipeline import extract_features
from pathcorr.errors import CellError, PathcorrError
from pathcorr.geometry import (
    apply_correction,
    dof_indices,
    inverse,
    kuka_abc_from_rotation,
    rotate_correction,
)
from pathcorr.sensor.laser import simulate_profiles
from pathcorr.simulation.robot_families import FAMILIES, Family

KINDS = ("step", "lap", "fillet", "vgroove")
TILT_DEG = {
    "step": [15.0, 0.0, 0.0],
    "lap": [15.0, 0.0, 0.0],
    "fillet": [-35.0, 0.0, 0.0],
    "vgroove": [0.0, 0.0, 0.0],
}
"""Sensor tilt per feature kind (as in cells/default.toml: see the flank, look into the corner)."""
MAX_ATTEMPTS = 60


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _r(v, nd: int = 3) -> list[float]:
    return [round(float(x), nd) for x in np.atleast_1d(v)]


def _section(kind: str, rng: np.random.Generator) -> dict:
    if kind == "step":
        return {"height_mm": round(float(rng.uniform(1.5, 4.0)), 2)}
    if kind == "lap":
        return {"thickness_mm": round(float(rng.uniform(1.0, 2.5)), 2)}
    if kind == "fillet":
        return {"wall_angle_deg": round(float(rng.uniform(80.0, 100.0)), 1)}
    return {
        "depth_mm": round(float(rng.uniform(3.0, 6.0)), 2),
        "angle_deg": round(float(rng.uniform(50.0, 70.0)), 1),
        "gap_mm": round(float(rng.uniform(0.5, 2.0)), 2),
    }


def _feature_polyline(length: float, offset: float, rng: np.random.Generator, across: bool = False) -> list:
    """A gently curved seam (mm) of arclength about ``length`` (m) along wobj x at y = ``offset``
    (``across``: along wobj y at x = ``offset``)."""
    x = np.linspace(-length / 2, length / 2, 9)
    amp, turn = rng.uniform(0.0, 0.03), np.radians(rng.uniform(-8.0, 8.0))
    y = offset + amp * np.sin(np.pi * (x / length + 0.5)) + np.tan(turn) * x
    if across:
        x, y = y, x
    return [_r([xi * 1e3, yi * 1e3, 0.0]) for xi, yi in zip(x, y, strict=True)]


def _robot(family: Family, role: str, T_world_base: np.ndarray, rng: np.random.Generator, tool: bool) -> dict:
    t = {
        "role": role,
        "home_deg": list(family.seed_deg),
        "process_tolerance_mm": 0.0,
        "kinematics": family.kinematics(),
        "base": {
            "xyz_mm": _r(T_world_base[:3, 3] * 1e3, 1),
            "abc_deg": _r(kuka_abc_from_rotation(T_world_base[:3, :3])),
        },
        "accuracy": {
            "repeatability_mm": round(float(rng.uniform(0.02, 0.08)), 3),
            "absolute_mm": round(float(rng.uniform(0.2, 1.0)), 2),
        },
        "limits": {
            "translation_mm": round(float(rng.uniform(5.0, 12.0)), 1),
            "rotation_deg": round(float(rng.uniform(2.0, 4.0)), 1),
            "rate_mm_per_m": round(float(rng.uniform(30.0, 80.0)), 0),
        },
    }
    t["process_tolerance_mm"] = round(max(0.8, 2.0 * t["accuracy"]["absolute_mm"]) * rng.uniform(1.0, 1.5), 2)
    if tool:
        t["tool"] = {"xyz_mm": [0.0, 0.0, round(float(rng.uniform(200.0, 400.0)), 0)]}
        t["on_reject"] = str(rng.choice(["nominal", "last_good", "stop"], p=[0.45, 0.45, 0.1]))
        t["frame"] = str(rng.choice(["wobj", "base"]))
        t["vendor"] = str(rng.choice(["kuka", "abb", "generic"]))
    return t


def _base_facing(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``T_world_base`` (4, 4) at ``position`` with its x axis pointing horizontally at ``target``."""
    d = target - position
    a = np.arctan2(d[1], d[0])
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = position
    return T


def _draw(rng: np.random.Generator) -> dict:
    """One draw of a cell's data, unchecked."""
    names = list(FAMILIES)
    meas = FAMILIES[names[rng.integers(len(names))]]
    arm = meas.arm_m
    T_world_base = _base_facing(
        np.array([0.0, 0.0, rng.choice([0.0, 0.3, 0.6])]),
        np.array([np.cos(a := rng.uniform(-np.pi, np.pi)), np.sin(a), 0.0]),
    )
    u = T_world_base[:3, 0]
    shoulder = T_world_base[:3, 3] + meas.a1_mm * 1e-3 * u + np.array([0.0, 0.0, meas.c1_mm * 1e-3])
    pose_kind = str(rng.choice(["flat", "upright", "inclined"]))
    beta = {"flat": 0.0, "upright": 90.0, "inclined": rng.uniform(25.0, 65.0)}[pose_kind]
    z_w = _unit(np.cos(np.radians(beta)) * np.array([0.0, 0.0, 1.0]) - np.sin(np.radians(beta)) * u)
    side = _unit(np.cross(z_w, u)) if beta > 0 else np.cross([0.0, 0.0, 1.0], u)
    up_in_plane = np.cross(z_w, side)
    psi = np.radians(rng.uniform(-40.0, 40.0)) if beta > 0 else rng.uniform(-np.pi, np.pi)
    x_w = np.cos(psi) * side + np.sin(psi) * up_in_plane
    R_world_wobj = np.column_stack([x_w, np.cross(z_w, x_w), z_w])
    # the flange at a comfortable distance from the shoulder, the panel a TCP length beyond it
    reach, elev = rng.uniform(0.5, 0.7) * arm, np.radians(rng.uniform(-35.0, 15.0))
    flange = shoulder + reach * (np.cos(elev) * u + np.sin(elev) * np.array([0.0, 0.0, 1.0]))
    centre = flange - 0.25 * z_w
    length = float(np.clip(rng.uniform(0.35, 0.8) * arm, 0.4, 1.6))
    n_feat = int(rng.integers(2, 5))
    kinds = [KINDS[k] for k in rng.permutation(4)[:n_feat]]
    spacing = rng.uniform(0.1, 0.16)
    features = []
    # with 3 or more features the last runs across the others (the seam direction is then observed)
    n_along = n_feat - 1 if n_feat >= 3 else n_feat
    lengths = [length] * n_along + [max(0.3, (n_along - 1) * spacing + 0.2)] * (n_feat - n_along)
    for k, kind in enumerate(kinds):
        across = k >= n_along
        offset = length / 2 + 0.08 if across else (k - (n_along - 1) / 2) * spacing
        features.append(
            {
                "name": f"{kind}{k + 1}",
                "kind": kind,
                "points_mm": _feature_polyline(lengths[k], offset, rng, across),
                "normal": [0.0, 0.0, 1.0],
                "section": _section(kind, rng),
            }
        )
    n_points = int(rng.integers(20, 121))
    share = rng.dirichlet(np.full(n_feat, 4.0))
    counts = np.maximum(3, np.round(share * n_points)).astype(int)
    series = []
    for f, c, fl in zip(features, counts, lengths, strict=True):
        s = {
            "feature": f["name"],
            "from_mm": 30.0,
            "to_mm": round(fl * 1e3 - 30.0, 1),
            "count": int(c),
            "prefix": f["name"][0].upper() + f["name"][-1],
            "end_zone_mm": 0.0,
            "tilt_deg": TILT_DEG[f["kind"]],
        }
        if f["kind"] == "step" and rng.random() < 0.5:
            s["dofs"] = ["y", "z", "rx"]
        series.append(s)
    bracket = rng.random() < 0.5
    sensor = {
        "robot": "meas",
        "fov_width_mm": round(float(rng.uniform(35.0, 60.0)), 0),
        "standoff_min_mm": 80.0,
        "standoff_max_mm": 140.0,
        "points_per_profile": int(rng.choice([640, 1280])),
        "noise_mm": round(float(rng.uniform(0.01, 0.03)), 3),
        "dropout_fraction": 0.02,
        "outlier_fraction": 0.01,
        "camera_baseline_mm": 40.0,
        "trigger_latency_ms": 1.0,
        "trigger_jitter_ms": round(float(rng.uniform(0.05, 0.2)), 2),
        "mount": {
            "xyz_mm": [
                round(float(rng.uniform(40.0, 80.0)), 0) if bracket else 0.0,
                0.0,
                round(float(rng.uniform(90.0, 130.0)), 0),
            ],
            "abc_deg": [0.0, round(float(rng.uniform(15.0, 30.0)), 1) if bracket else 0.0, 0.0],
        },
    }
    T_world_wobj = np.eye(4)
    T_world_wobj[:3, :3], T_world_wobj[:3, 3] = R_world_wobj, centre
    robots = {"meas": _robot(meas, "measure", T_world_base, rng, tool=False)}
    programs = {
        "measure": {
            "robot": "meas",
            "dofs": ["y", "z"],
            "step_mm": round(float(rng.uniform(3.0, 5.0)), 1),
            "step_deg": 1.0,
            "zone_mm": round(float(rng.uniform(0.0, 40.0)), 0),
            "speed_mm_s": round(float(rng.uniform(150.0, 300.0)), 0),
            "series": series,
        }
    }
    roles = ["weld", "seal", "clean", "inspect"]
    for j in range(int(rng.integers(1, 3))):
        fam = FAMILIES[names[rng.integers(len(names))]]
        horizontal = np.array([-z_w[0], -z_w[1], 0.0])
        away = _unit(horizontal) if np.linalg.norm(horizontal) > 0.2 else -u
        turn = np.radians(rng.uniform(-60.0, 60.0) + (0.0 if j == 0 else 120.0 * rng.choice([-1, 1])))
        c, s_ = np.cos(turn), np.sin(turn)
        direction = np.array([c * away[0] - s_ * away[1], s_ * away[0] + c * away[1], 0.0])
        dist = rng.uniform(0.55, 0.75) * fam.arm_m
        pos = centre + 0.3 * z_w + dist * direction
        pos[2] = 0.0
        name = f"app{j + 1}"
        robots[name] = _robot(fam, roles[j % len(roles)], _base_facing(pos, centre), rng, tool=True)
        chosen = rng.permutation(n_feat)[: int(rng.integers(1, n_feat + 1))]
        prog = {"robot": name, "series": []}
        for k in chosen:
            f = features[k]
            item = {
                "feature": f["name"],
                "from_mm": 30.0,
                "to_mm": round(lengths[k] * 1e3 - 30.0, 1),
                "count": int(rng.integers(5, 41)),
                "prefix": f"A{j + 1}{f['name'][0].upper()}{k + 1}",
            }
            if f["kind"] == "fillet":
                item["tool_abc_deg"] = [0.0, 0.0, -35.0]
            prog["series"].append(item)
        programs[f"{roles[j % len(roles)]}{j + 1}"] = prog
    robots["meas"]["accuracy"]["repeatability_mm"] = round(float(rng.uniform(0.02, 0.06)), 3)
    return {
        "cell": {
            "name": f"random-{meas.name}-{pose_kind}",
            "description": f"generated: {meas.name} measuring a {pose_kind} work object, "
            f"{sum(counts)} points on {', '.join(kinds)}",
        },
        "robots": robots,
        "sensor": sensor,
        "workobject": {
            "name": "panel",
            "placement_sigma_mm": _r(rng.uniform(0.5, 3.0, 3), 2),
            "placement_sigma_deg": _r(rng.uniform(0.05, 0.3, 3), 3),
            "production_sigma_mm": _r(np.full(3, rng.uniform(0.2, 1.2)), 2),
            "production_sigma_deg": _r(np.full(3, rng.uniform(0.02, 0.1)), 3),
            "correlation_length_mm": round(float(rng.uniform(60.0, 250.0)), 0),
            "pose": {"xyz_mm": _r(centre * 1e3, 1), "abc_deg": _r(kuka_abc_from_rotation(R_world_wobj))},
            "features": features,
        },
        "programs": programs,
        "simulation": {"seed": int(rng.integers(0, 2**31)), "robot_errors": True},
    }


def _set_homes(data: dict, cell: Cell) -> None:
    """Home of each robot: its IK at the first point of its first program, from the family seed
    with joint 1 turned toward that point (the configuration the robot then keeps)."""
    firsts = {cell.measurement.robot: cell.measurement.points[0].T_wobj_tcp}
    for p in cell.applications:
        firsts.setdefault(p.robot, p.points[0].T_wobj_tcp)
    for config in cell.robots:
        T = (
            inverse(config.T_world_base)
            @ cell.workobject.T_world_wobj
            @ firsts[config.name]
            @ inverse(config.T_flange_tcp)
        )
        k = config.kinematics
        q0 = config.home.copy()
        q0[0] = float(k.signs[0]) * np.arctan2(T[1, 3], T[0, 3])
        q = build_robot(config).ik(T, q0)
        data["robots"][config.name]["home_deg"] = _r(np.degrees(q), 2)


def check_cell(cell: Cell) -> None:
    """Raise :class:`CellError` naming the point unless every robot reaches every point of its
    programs along the path from its home, and the sensor sees every correction point's
    feature at the nominal pose and at each elemental move of the training."""
    rng = np.random.default_rng(0)
    wobj = cell.workobject
    for config in cell.robots:
        robot, q = build_robot(config), config.home.copy()
        paths = [p.points for p in cell.applications if p.robot == config.name]
        if config.name == cell.measurement.robot:
            paths.insert(0, cell.measurement.points)
        for points in paths:
            for p in points:
                T = (
                    inverse(config.T_world_base)
                    @ wobj.T_world_wobj
                    @ p.T_wobj_tcp
                    @ inverse(config.T_flange_tcp)
                )
                try:
                    q = robot.ik(T, q)
                except PathcorrError as exc:
                    raise CellError(
                        f"{cell.name}: robot {config.name} cannot reach point {p.name}: {exc}"
                    ) from exc
    T_tcp_sensor = inverse(cell.sensor.T_sensor_tcp)
    for p in cell.measurement.points:
        moves = [np.zeros(6)]
        for j, k in enumerate(dof_indices(p.dofs)):
            for sign in (-1.0, 1.0):
                d = np.zeros(6)
                d[k] = 2.0 * sign * p.steps[j]  # twice the move: margin for the robots' errors
                moves.append(d)
        poses = np.array(
            [
                inverse(apply_correction(p.T_wobj_tcp, rotate_correction(p.R_wobj_train, d)) @ T_tcp_sensor)
                @ p.T_wobj_feature
                for d in moves
            ]
        )
        profiles = simulate_profiles(poses, wobj.feature(p.feature).section, cell.sensor.spec, rng)
        probe = replace(cell, measurement=replace(cell.measurement, points=(p,) * len(moves)))
        found = extract_features(probe, profiles)
        if not np.all(found.ok):
            bad = int(np.flatnonzero(~found.ok)[0])
            raise CellError(
                f"{cell.name}: sensor does not see feature {p.feature} at point {p.name} "
                f"(move {_r(moves[bad])}): {found.reason[bad]}"
            )


def random_cell_data(rng: np.random.Generator) -> dict:
    """A random valid cell's data (mm, deg; the dict ``parse_cell`` takes); see the module doc."""
    last = None
    for _ in range(MAX_ATTEMPTS):
        data = _draw(rng)
        try:
            cell = parse_cell(data, "<random cell>")
            _set_homes(data, cell)
            check_cell(parse_cell(data, "<random cell>"))
        except PathcorrError as exc:
            last = exc
            continue
        return data
    raise CellError(f"no valid random cell in {MAX_ATTEMPTS} draws; last: {last}")


def random_cell_text(rng: np.random.Generator) -> str:
    """TOML text of :func:`random_cell_data` (a cell file)."""
    return cell_toml(random_cell_data(rng), header="A random cell drawn by pathcorr.simulation.random_cell.")


def random_cell(rng: np.random.Generator) -> Cell:
    """The loaded :class:`Cell` of :func:`random_cell_data`."""
    return parse_cell(random_cell_data(rng), "<random cell>")
