"""A point run in another robot configuration than it was trained in is flagged, never sent ok."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pathcorr.cell.loader import load_cell, parse_cell
from pathcorr.cell.model import build_robot
from pathcorr.correction.configuration_check import CONFIG_CHANGED, changed_points
from pathcorr.correction.isolation import mark_failed
from pathcorr.errors import CellError
from pathcorr.kinematics.configuration import Configuration, configuration_of
from pathcorr.simulation.controller import measure, train_station
from pathcorr.simulation.runs import Mover, plan_measurement
from pathcorr.simulation.sensor_source import SimulatedSensor

FLIPPED = (4, 17, 30)


@pytest.fixture(scope="module")
def trained():
    cell = load_cell()
    sensor = SimulatedSensor(cell)
    return cell, sensor, train_station(cell, sensor)


def _relying_rows(station, points):
    """(status, relies on a flipped point) of every application row."""
    out = []
    for plan in station.planning().programs:
        table = station.runs[-1].tables[plan.program.name]
        relies = np.isin(plan.relies_on, list(points)).any(axis=1)
        out += list(zip(table.statuses, relies, strict=True))
    return out


def test_the_plan_keeps_one_configuration_and_training_uses_it(trained):
    cell, sensor, station = trained
    plan = sensor.plan
    flags = {c.flags for c in plan.configurations}
    assert len(flags) == 1  # never flips along the path
    nominal = build_robot(cell.measurement_robot)
    for i, c in enumerate(plan.configurations):
        assert configuration_of(nominal, plan.q[i]) == c
        assert station.trained_configurations[i] == c
        # the simulated training reaches x0 with the plan's joints (the trigger pose of a
        # fly-by path is within a fraction of a mm of x0; another branch is radians away)
        mover = Mover.create(cell, cell.measurement_robot, sensor.truth)
        q = mover.joints_for(cell.measurement.points[i].T_wobj_tcp, c)
        assert np.abs(q - plan.q[i]).max() < 1e-2


def test_no_change_flags_nothing(trained):
    cell, sensor, station = trained
    result = measure(station, sensor, "same")
    assert CONFIG_CHANGED not in result.corrections.features.reason


def test_forced_wrist_flip_is_flagged_at_exactly_those_points_and_no_row_on_them_is_ok(trained):
    cell, sensor, station = trained
    plan = sensor.plan
    before = measure(station, sensor, "before")
    wanted = [Configuration(c.shoulder, c.elbow, -c.wrist) if i in FLIPPED else c
              for i, c in enumerate(plan.configurations)]
    sensor.plan = plan_measurement(cell, "flyby", wanted)
    try:
        assert [i for i, c in enumerate(sensor.plan.configurations) if c != plan.configurations[i]] \
            == list(FLIPPED)
        # the robot really moves differently there: joints 4 and 6 by about 180 deg
        assert np.all(np.abs(sensor.plan.q[list(FLIPPED), 3] - plan.q[list(FLIPPED), 3]) > 2.5)
        result = measure(station, sensor, "flipped")
    finally:
        sensor.plan = plan
    f = result.corrections.features
    flagged = [i for i, r in enumerate(f.reason) if r == CONFIG_CHANGED]
    assert flagged == list(FLIPPED)
    assert not np.any(f.ok[list(FLIPPED)])
    others = np.setdiff1d(np.arange(len(f.ok)), FLIPPED)
    assert np.array_equal(f.ok[others], before.corrections.features.ok[others])
    assert not np.any(result.estimate.problem.valid[list(FLIPPED)])
    assert np.all(np.isfinite(result.estimate.corrections[list(FLIPPED)]))  # filled from neighbours
    rows = _relying_rows(station, FLIPPED)
    relying = [s for s, r in rows if r]
    assert relying  # the flipped points carry application rows ...
    assert "ok" not in relying  # ... none of which goes out as ok
    assert any(s == "ok" for s, r in rows if not r)


CONFIG_CELL = """
[programs.measure]
config = { shoulder = "front", elbow = "up", wrist = "flip" }
"""


def _with_measure_config(text: str):
    import tomllib

    from pathcorr.cell.loader import default_cell_path
    data = tomllib.loads(default_cell_path().read_text())
    extra = tomllib.loads(text)["programs"]["measure"]
    data["programs"]["measure"].update({k: v for k, v in extra.items() if k != "series"})
    for k, v in extra.get("series", {}).items():
        data["programs"]["measure"]["series"][int(k)].update(v)
    return parse_cell(data, "test.toml", default_cell_path().parent)


def test_cell_file_configuration_per_program_and_series_is_kept_by_the_plan():
    cell = _with_measure_config(CONFIG_CELL)
    assert all(p.configuration == Configuration("front", "up", "flip") for p in cell.measurement.points)
    plan = plan_measurement(cell)
    assert {c.flags for c in plan.configurations} == {(1, 1, -1)}
    cell = _with_measure_config("[programs.measure.series.1]\nconfig = { kuka_status = 6 }\n")
    roof = [i for i, p in enumerate(cell.measurement.points) if p.feature == "roof"]
    assert all(cell.measurement.points[i].configuration.kuka_status() == 6 for i in roof)
    assert cell.measurement.points[0].configuration is None
    plan = plan_measurement(cell)
    assert {plan.configurations[i].wrist for i in roof} == {-1}
    assert plan.configurations[0].wrist == 1


@pytest.mark.parametrize("text, match", [
    ('[programs.measure]\nconfig = { shoulder = "front", elbow = "sideways", wrist = "flip" }\n',
     "programs.measure.config.elbow: expected one of up, down"),
    ('[programs.measure]\nconfig = { kuka_status = 9 }\n', "kuka_status: expected an integer <= 7"),
    ('[programs.measure]\nconfig = { abb_confdata = [0, 0] }\n', "abb_confdata: expected 4 integers"),
    ('[programs.measure]\nconfig = { wrist = "flip", shoulder = "front", elbow = "up", extra = 1 }\n',
     "config.extra: unknown key"),
])
def test_bad_configuration_fields_are_named(text, match):
    with pytest.raises(CellError, match=match):
        _with_measure_config(text)


def test_abb_confdata_in_a_cell_fixes_turns():
    cell = _with_measure_config("[programs.measure]\nconfig = { abb_confdata = [0, 0, 0, 1] }\n")
    assert cell.measurement.points[0].configuration == replace(
        Configuration("front", "up", "flip"), turns=(0, 0, 0, 0, 0, 0))


def test_changed_points_compare_only_what_both_sides_reported():
    a = Configuration("front", "up", "noflip", (0, 0, 0, 0, 0, 0))
    flip = Configuration("front", "up", "flip")
    turned = replace(a, turns=(0, 0, 0, 1, 0, 0))
    got = changed_points([a, a, a, None, a, a], [a, flip, None, flip, turned, a.branch()])
    # a full turn of joint 4 is the same arm geometry (the same kinematic errors): not a change
    assert got.tolist() == [False, True, False, False, False, False]


def test_mark_failed_keeps_the_other_points():

    from pathcorr.correction.pipeline import Features
    f = Features(np.arange(9.0).reshape(3, 3), np.array([True, True, False]), ("", "", "no edge"),
                 np.full(3, 1e-5))
    out = mark_failed(f, {0: CONFIG_CHANGED})
    assert out.reason == (CONFIG_CHANGED, "", "no edge")
    assert out.ok.tolist() == [False, True, False]
    assert np.all(np.isnan(out.values[0])) and np.array_equal(out.values[1], f.values[1])


UPRIGHT = Path(__file__).resolve().parent / "data" / "upright-irb2400.toml"


def test_upright_cell_is_flip_prone_from_home_but_trained_in_the_plans_branch():
    from pathcorr.simulation.runs import home_configurations

    cell = load_cell(UPRIGHT)
    plan = plan_measurement(cell)
    home = home_configurations(cell)
    other = sum(c.flags != p.flags for (c, _), p in zip(home, plan.configurations, strict=True))
    assert other >= 30  # per-point IK from home would train these in another branch
    assert len({c.flags for c in plan.configurations}) == 1


@pytest.mark.slow
def test_upright_cell_joint_estimate_is_honest_with_one_configuration():
    from pathcorr.simulation.montecarlo import monte_carlo
    mc = monte_carlo(load_cell(UPRIGHT), runs=2, seed=1, with_bound=False)
    ratio = mc.rms(mc.joint) / mc.rms_of_variance(mc.predicted)
    assert 0.6 < ratio < 1.5


# ---------------------------------------------------------------- over the robot interface


def _wire_session(cell):
    from test_interface_session import Wire

    from pathcorr.correction.station import Station
    from pathcorr.interface.hub import Hub
    from pathcorr.interface.session import Session

    hub = Hub(Station(cell, SimulatedSensor(cell, 5)))
    return hub, Wire(Session(hub, "meas"))


def test_configuration_reported_over_the_wire_flags_a_flip_and_old_clients_still_work():
    """Training reports each point's configuration (TRAIN_BEGIN.config), the run reports
    point 2 with its wrist flipped (MEASURE_POINT.config): that point alone is flagged
    config-changed; a point reported without config (an older client) is not compared."""
    from pathcorr.correction.training import training_offsets
    from pathcorr.geometry import apply_correction, correction_to_mm_deg, pose_to_kuka, rotate_correction
    from pathcorr.interface import messages as m

    cell = load_cell()
    hub, wire = _wire_session(cell)
    plan = plan_measurement(cell)
    wire.ok(m.Hello("meas"))
    wire.ok(m.Select(cell.name, "measure"))
    for no, p in enumerate(cell.measurement.points, 1):
        wire.ok(m.TrainBegin(no, "", plan.configurations[no - 1].wire))
        for offset in training_offsets(p.dofs, dict(zip(p.dofs, p.steps, strict=True))):
            dx = rotate_correction(p.R_wobj_train, offset)
            wire.ok(m.MeasureAt(tuple(correction_to_mm_deg(dx)),
                                tuple(pose_to_kuka(apply_correction(p.T_wobj_tcp, dx))), no))
        wire.ok(m.TrainEnd())
    assert hub.station.trained_configurations[2] == plan.configurations[2]
    wire.ok(m.RunBegin("WO-CONF"))
    c = plan.configurations[2]
    flipped = Configuration(c.shoulder, c.elbow, -c.wrist, c.turns).wire
    for i, T in enumerate(plan.reported):
        config = flipped if i == 2 else ("" if i == 3 else plan.configurations[i].wire)
        wire.ok(m.MeasurePoint(i + 1, "", tuple(pose_to_kuka(T)), 100 + i, config))
    wire.ok(m.RunEnd())
    result = hub.station.last_run()
    reasons = result.corrections.features.reason
    assert CONFIG_CHANGED in reasons[2] and not result.corrections.features.ok[2]
    assert all(CONFIG_CHANGED not in r for k, r in enumerate(reasons) if k != 2)


def test_a_configuration_that_is_not_of_the_wire_form_is_bad_field_naming_the_words():
    from pathcorr.interface import messages as m
    from pathcorr.interface.errors import ErrorCode

    cell = load_cell()
    _, wire = _wire_session(cell)
    wire.ok(m.Hello("meas"))
    wire.ok(m.Select(cell.name, "measure"))
    reply = wire.send(m.TrainBegin(1, "", "front/sideways/noflip"))
    assert reply.code == ErrorCode.BAD_FIELD and "TRAIN_BEGIN.config" in reply.text, reply.text
    assert "front|back/up|down/noflip|flip" in reply.text


@pytest.mark.parametrize("config", [Configuration(1, 1, 1), Configuration(-1, -1, -1, (0, 0, 0, -1, 0, 1))])
def test_wire_form_round_trips_and_an_unreported_config_is_the_old_layout(config):
    from pathcorr.interface import codec
    from pathcorr.interface import messages as m

    assert Configuration.from_wire(config.wire) == config
    pose = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    msg = m.MeasurePoint(1, "S01", pose, 7, config.wire)
    assert codec.decode(codec.encode(msg, 3)).message == msg
    old = codec.encode(m.MeasurePoint(1, "S01", pose, 7), 3)
    assert len(codec.encode(msg, 3)) == len(old) + 1 + len(config.wire)  # old layout + one name field
    assert codec.decode(old).message.config == ""
