"""One point's failure costs that point (issue 15, item 3).

Truths: the simulator's needed corrections (a failed point is filled by the estimate within
its predicted sigma); a second route to "no measurement at this point" (its profile lost,
a feature not found) that must give the very same estimate and tables as an absurd reported
pose; the cell's geometry (a point moved 3 m away cannot be reached; a sensor 80 mm out of
its measuring range sees no feature).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_interface_session import SessionLink, Wire, start_measuring, train_directly

from pathcorr.cell.loader import default_cell_path, load_cell
from pathcorr.cli import main
from pathcorr.correction.isolation import gate_offsets, reported_gates
from pathcorr.correction.point_noise import cell_feature_noise
from pathcorr.correction.pointwise import EXTRAPOLATION_LIMIT
from pathcorr.correction.station import Station
from pathcorr.errors import KinematicsError
from pathcorr.geometry import pose_to_kuka
from pathcorr.interface import messages as m
from pathcorr.interface.client import Client
from pathcorr.interface.hub import Hub
from pathcorr.interface.session import Session
from pathcorr.simulation.controller import measure, train_station
from pathcorr.simulation.job import run_job
from pathcorr.simulation.job_report import run_json, run_text
from pathcorr.simulation.robot_sim import measurement_robot
from pathcorr.simulation.runs import plan_measurement, run_truth
from pathcorr.simulation.sensor_source import SimulatedSensor

OUT_OF_RANGE, FAR = 5, 10
"""The point whose sensor stands out of its measuring range, and the unreachable point."""


def broken_cell(cell):
    """The default cell with point 5 80 mm back along the sensor axis and point 10 3 m up."""
    points = list(cell.measurement.points)
    T = points[OUT_OF_RANGE].T_wobj_tcp.copy()
    T[:3, 3] -= 0.08 * T[:3, 2]
    points[OUT_OF_RANGE] = replace(points[OUT_OF_RANGE], T_wobj_tcp=T)
    T = points[FAR].T_wobj_tcp.copy()
    T[:3, 3] += [0.0, 0.0, 3.0]
    points[FAR] = replace(points[FAR], T_wobj_tcp=T)
    return replace(cell, measurement=replace(cell.measurement, points=tuple(points)))


@pytest.fixture(scope="module")
def broken_job(default_cell):
    return run_job(broken_cell(default_cell))


@pytest.mark.slow
def test_failed_trainings_cost_their_points_only(broken_job, default_cell):
    job, points = broken_job, broken_job.cell.measurement.points
    failed = dict(job.failures())
    assert set(failed) == {points[OUT_OF_RANGE].name, points[FAR].name}
    for i, what in ((OUT_OF_RANGE, "feature not found"), (FAR, "has no joint solution")):
        reason = failed[points[i].name]
        assert job.trainings[i] is None and not job.corrections.features.ok[i]
        assert all(s in reason for s in (repr(points[i].name), repr(points[i].feature), "'measure'",
                                         "training failed", what))
    others = [i for i in range(len(points)) if i not in (OUT_OF_RANGE, FAR)]
    assert all(job.trainings[i] is not None for i in others)
    assert np.all(job.corrections.features.ok[others])
    # filled from the neighbours: within 4 predicted sigma of the simulator's truth (at the
    # feature point: the truth of the unbroken cell, the same world by the same seed)
    truth = run_truth(default_cell, SimulatedSensor(default_cell, job.seed).truth).trained
    for i in (OUT_OF_RANGE, FAR):
        err = np.linalg.norm((job.joint[i] - truth[i])[:3])
        assert np.isfinite(job.joint_variance[i]) and err < 4 * np.sqrt(job.joint_variance[i])
        assert job.joint_variance[i] > np.median(job.joint_variance[others])  # honestly less sure
    for table in job.run.tables.values():
        assert "rejected" not in table.statuses and "unavailable" not in table.statuses
    text = run_text(job)
    assert "failed points (2;" in text and failed[points[FAR].name] in text
    assert run_json(job)["points"][FAR]["training"] is None


def test_an_unreachable_point_is_planned_as_unreachable_alone(default_cell):
    cell = broken_cell(default_cell)
    plan = plan_measurement(cell)
    # 3 m up: out of reach, said by the analytic IK of the point's configuration
    assert f"point {cell.measurement.points[FAR].name!r}" in plan.unreachable[FAR]
    assert "has no joint solution" in plan.unreachable[FAR]
    assert [i for i, why in enumerate(plan.unreachable) if why] == [FAR]
    assert np.all(np.isnan(plan.q[FAR])) and np.all(np.isfinite(np.delete(plan.q, FAR, axis=0)))
    np.testing.assert_array_equal(plan.reported[FAR], cell.measurement.points[FAR].T_wobj_tcp)


def test_the_gate_passes_plausible_poses_and_fails_absurd_ones(default_cell):
    n = len(default_cell.measurement.points)
    gate_t, gate_r = reported_gates(default_cell)
    assert np.all(gate_t > 0.03) and np.all(gate_t < 1.0)  # 30 mm is plausible, 1 m is not
    off = np.zeros((n, 6))
    off[1, 0], off[2, 3], off[3, 1], off[4] = 1e3, 1.0, 0.03, np.nan
    reasons = gate_offsets(default_cell, off)
    assert sorted(reasons) == [1, 2, 4]
    assert "reported pose 1000000 mm from nominal" in reasons[1] and "'S02'" in reasons[1]
    assert "deg from nominal" in reasons[2] and "not finite" in reasons[4]


class LosesOneProfile:
    """A sensor source that loses the run profile of one point (feature not found there)."""

    def __init__(self, sensor: SimulatedSensor, point: int) -> None:
        self.sensor, self.point = sensor, point

    def training_profile(self, point, offset):
        return self.sensor.training_profile(point, offset)

    def run_profiles(self, triggers):
        profiles = self.sensor.run_profiles(triggers).copy()
        profiles[self.point] = np.nan
        return profiles


def _wire_run(cell, station: Station, bad: int | None) -> tuple[Hub, object]:
    hub = Hub(station)
    wire = Wire(Session(hub, "meas"))
    start_measuring(wire, cell, "WO-1")
    plan = plan_measurement(cell)
    for i, T in enumerate(plan.reported):
        pose = pose_to_kuka(T)
        if i == bad:
            pose[0] += 1e6  # X + 1e6 mm: finite, so the wire accepts it
        wire.ok(m.MeasurePoint(i + 1, "", tuple(pose), 100 + i))
    wire.ok(m.RunEnd())
    return hub, station.last_run()


@pytest.mark.slow
def test_one_absurd_reported_pose_over_the_wire_costs_that_point_only(default_cell):
    cell, bad, seed = default_cell, 7, 5
    absurd = Station(cell, SimulatedSensor(cell, seed))
    train_directly(absurd)
    _, got = _wire_run(cell, absurd, bad)
    lost = Station(cell, LosesOneProfile(SimulatedSensor(cell, seed), bad))
    train_directly(lost)
    _, want = _wire_run(cell, lost, None)
    name = cell.measurement.points[bad].name
    assert not got.corrections.features.ok[bad]
    assert f"{name!r}" in got.corrections.features.reason[bad]
    assert "reported pose 1000000 mm from nominal" in got.corrections.features.reason[bad]
    assert np.sum(~got.corrections.features.ok) == np.sum(~want.corrections.features.ok) == 1
    # the same as the point having no measurement at all: estimate and every table row
    np.testing.assert_allclose(got.estimate.corrections, want.estimate.corrections, atol=1e-9)
    for program, table in got.tables.items():
        assert table.statuses == want.tables[program].statuses
        np.testing.assert_allclose(table.corrections, want.tables[program].corrections, atol=1e-9)
    weld = got.tables["weld"].statuses
    assert "rejected" not in weld and weld.count("ok") >= len(weld) - 4


def test_a_point_failed_in_the_run_is_named_and_the_run_goes_on(default_cell):
    cell, bad = default_cell, 12
    sensor = SimulatedSensor(cell, 3)
    station = train_station(cell, sensor)
    station.run_begin("WO-1")
    for i, T in enumerate(sensor.plan.reported):
        if i == bad:
            why = station.point_failed(i, KinematicsError("robot 'meas': IK did not converge"))
        else:
            station.measure_point(i, T, trigger=i + 1)
    result = station.run_end()
    name = cell.measurement.points[bad].name
    assert f"point {name!r}" in why and "'measure'" in why and "IK did not converge" in why
    assert result.corrections.features.reason[bad] == why and not result.corrections.features.ok[bad]
    assert np.all(np.delete(result.corrections.features.ok, bad))
    assert np.all(np.isfinite(result.estimate.corrections[bad]))
    # a later run measures it again
    again = measure(station, sensor, "WO-2")
    assert again.corrections.features.ok[bad]


FIRST_SERIES = '[[programs.measure.series]]\nfeature = "sill"\n'
BEHIND = ('[[programs.measure.points]]\nname = "BK"\nfeature = "pillar"\nat_mm = 120.0\ndofs = ["y", "z"]\n'
          'tilt_deg = [50.0, 0.0, 0.0]\n')
"""A pillar (T-joint fillet) point seen from the wall's back: no feature at its nominal."""
UNREACHABLE = ('[[programs.measure.points]]\nname = "X1"\nfeature = "sill"\nat_mm = 600.0\n'
               'tilt_deg = [70.0, 0.0, 0.0]\n')
"""A sill point the measurement robot's wrist cannot reach."""


def cell_text_with(*points: str) -> str:
    """The default cell file with ``points`` first in the measurement program."""
    text = default_cell_path().read_text(encoding="utf-8")
    assert FIRST_SERIES in text
    return text.replace(FIRST_SERIES, "".join(points) + FIRST_SERIES, 1)


def test_a_point_seen_from_behind_does_not_set_its_features_noise(default_cell, tmp_path):
    path = tmp_path / "behind.toml"
    path.write_text(cell_text_with(BEHIND), encoding="utf-8")
    cell = load_cell(path)
    got, want = cell_feature_noise(cell), cell_feature_noise(default_cell)
    pillar = [i for i, p in enumerate(cell.measurement.points) if p.feature == "pillar" and p.name != "BK"]
    b01 = default_cell.measurement.index("B01")
    ratio = np.sqrt(np.diagonal(got[pillar[0]])[:2] / np.diagonal(want[b01])[:2])
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio  # the other pillar points' view, not BK's


@pytest.mark.slow
def test_pathcorr_run_exits_0_and_names_the_failed_points(tmp_path, capsys):
    path = tmp_path / "broken.toml"
    path.write_text(cell_text_with(BEHIND, UNREACHABLE), encoding="utf-8")
    assert main(["run", "--cell", str(path), "--no-archive"]) == 0
    out = capsys.readouterr().out
    assert "failed points (2;" in out
    assert ("BK: point 'BK' (feature 'pillar', program 'measure'): training failed: feature not found "
            "at the nominal") in out
    assert "X1: point 'X1' (feature 'sill', program 'measure'): training failed: " in out
    assert "robot 'meas' has no joint solution" in out
    robots = out[out.index("application robots"):]
    assert "rejected" not in robots and "flagged" not in robots  # the others correct as usual


class BlindAtOnePoint(LosesOneProfile):
    """A sensor source that never sees the feature while training one point (occluded)."""

    def training_profile(self, point, offset):
        profile = self.sensor.training_profile(point, offset)
        return np.full_like(profile, np.nan) if point == self.point else profile

    def run_profiles(self, triggers):
        return self.sensor.run_profiles(triggers)


@pytest.mark.slow
def test_a_training_failed_over_the_wire_costs_that_point_only(default_cell):
    cell, blind = default_cell, 20
    hub = Hub(Station(cell, BlindAtOnePoint(SimulatedSensor(cell, 9), blind)))
    report = measurement_robot(Client(SessionLink(Session(hub, "meas"))), cell, "WO-1")
    name = cell.measurement.points[blind].name
    statuses = [t.status for t in report.trainings]
    assert statuses.count("FAILED") == 1 and statuses[blind] == "FAILED"
    assert report.run_state == "READY"
    run = hub.station.last_run()
    reason = run.corrections.features.reason[blind]
    assert reason.startswith(f"point {name!r} (feature {cell.measurement.points[blind].feature!r}, "
                             "program 'measure'): training failed: feature not found")
    assert np.flatnonzero(~run.corrections.features.ok).tolist() == [blind]
    assert np.all(np.isfinite(run.estimate.corrections[blind]))


class ShiftedSensor:
    """The simulator as a sensor, with point ``point``'s run profile moved ``dy`` (m) along
    the laser line: its feature change stands for a displacement of ``dy`` across the seam."""

    def __init__(self, sensor: SimulatedSensor, point: int, dy: float) -> None:
        self.sensor, self.point, self.dy = sensor, point, dy
        self.plan = sensor.plan

    def training_profile(self, point: int, offset: np.ndarray) -> np.ndarray:
        return self.sensor.training_profile(point, offset)

    def run_profiles(self, triggers: np.ndarray) -> np.ndarray:
        profiles = self.sensor.run_profiles(triggers).copy()
        profiles[self.point, :, 0] += self.dy
        return profiles


@pytest.mark.parametrize(("steps", "failed"), [(2.0, False), (5.0, True)])
def test_a_point_far_beyond_its_training_is_failed_and_named(default_cell, steps, failed):
    cell, bad = default_cell, 12
    point = cell.measurement.points[bad]
    step = max(s for d, s in zip(point.dofs, point.steps, strict=True) if d in ("y", "z"))
    sensor = ShiftedSensor(SimulatedSensor(cell, 3), bad, steps * step)
    station = train_station(cell, sensor)
    result = measure(station, sensor, "WO-1")
    reason = result.corrections.features.reason[bad]
    assert (not result.corrections.features.ok[bad]) == failed, reason
    if failed:  # named, with its excursion; the rest of the run is measured and estimated
        assert f"point {point.name!r}" in reason and "far beyond the trained range" in reason
        assert "elemental steps (limit 3)" in reason
        assert np.all(np.delete(result.corrections.features.ok, bad))
        assert np.all(np.isfinite(result.estimate.corrections[bad]))
    else:  # within the limit: measured, flagged beyond-training by its excursion
        assert result.corrections.beyond_training[bad]
        assert 1.0 < result.corrections.range_ratio[bad] <= EXTRAPOLATION_LIMIT
