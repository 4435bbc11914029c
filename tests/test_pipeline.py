"""Training and per-point corrections end to end on the simulator (paper sec. 3-4)."""

import json
from dataclasses import replace

import numpy as np
import pytest

from pathcorr.archive.profiles import PROFILE_STEP
from pathcorr.cell.loader import load_cell
from pathcorr.cli import main
from pathcorr.correction.training import train_point
from pathcorr.features import extract
from pathcorr.geometry import inverse, make_pose, rot_x
from pathcorr.sensor.laser import SensorSpec, simulate_profile
from pathcorr.sensor.sections import build_section
from pathcorr.simulation.job import run_job
from pathcorr.simulation.runs import without_noise


@pytest.fixture(scope="module")
def cell():
    return load_cell()


def test_eq8_beats_eq7_and_both_beat_no_correction(default_job):
    s = default_job.scores()
    assert s["eq8"].rms_translation < s["eq7"].rms_translation < s["none"].rms_translation
    assert s["eq8"].points == len(default_job.cell.measurement.points)


@pytest.mark.parametrize("seed", [1, 2])
def test_eq8_beats_eq7_on_other_seeds(cell, seed):
    s = run_job(cell, seed=seed).scores()
    assert s["eq8"].rms_translation < s["eq7"].rms_translation < s["none"].rms_translation


def test_zero_noise_translation_only_eq8_is_exact_where_the_flank_is_visible(cell):
    quiet = without_noise(cell)
    wobj = replace(quiet.workobject, production_sigma=np.array([4e-4, 4e-4, 4e-4, 0, 0, 0]))
    placement = np.array([1.5e-3, -0.8e-3, 1.1e-3, 0.0, 0.0, 0.0])
    c = replace(quiet, workobject=wobj, simulation=replace(quiet.simulation, placement=placement))
    r = run_job(c, seed=9)
    assert np.abs(r.truth.trained).max() > 5e-4, "the truths must be large enough to matter"
    err = r.corrections.eq8 - r.truth.trained
    # Every default-cell point is tilted so that the laser sees the flank: no sampling limit;
    # exact to the resolution the station keeps run profiles at (archive.profiles.as_stored
    # rounds z to PROFILE_STEP = 1 um; a corner fitted to rounded points moves up to ~2 um).
    assert np.abs(err).max() < 3 * PROFILE_STEP
    offsets = np.abs(r.corrections.robot_offset[:, :3]).max()
    assert offsets > 1e-4, "fly-by must displace the robot, or eq. 8 is not exercised"
    assert np.abs(r.corrections.eq7 - r.truth.trained).max() > 1e-4


def test_zero_noise_hidden_flank_error_is_bounded_by_half_a_sample(cell):
    quiet = without_noise(cell)
    meas = quiet.measurement
    points = tuple(
        replace(p, T_wobj_tcp=p.T_wobj_feature @ make_pose(np.diag([1.0, -1.0, -1.0])))
        for p in meas.points if p.feature == "sill"
    )
    c = replace(quiet, measurement=replace(meas, points=points),
                simulation=replace(quiet.simulation, placement=np.array([0.4e-3, 0.9e-3, 0.3e-3, 0, 0, 0])))
    r = run_job(c, seed=4, mode="stop")
    spacing = c.sensor.spec.fov_width / (c.sensor.spec.n_points - 1)
    err = r.corrections.eq8 - r.truth.trained
    # Seen straight from above, the step's flank is hidden: only the samples bound the edge.
    assert np.abs(err[:, 1]).max() > 1e-6, "the hidden flank must show its sampling limit"
    # The nominal and the measured pivot are each within half a sample of the truth.
    assert np.abs(err[:, :3]).max() <= spacing + 2e-6


def test_untrained_dof_displacement_never_leaks(default_job):
    c = default_job.corrections
    for i, p in enumerate(default_job.cell.measurement.points):
        untrained = [k for k, d in enumerate(("x", "y", "z", "rx", "ry", "rz")) if d not in p.dofs]
        assert np.all(c.eq8[i, untrained] == 0.0) and np.all(c.eq7[i, untrained] == 0.0)


def test_fig3_tilted_sensor_gives_opposite_slopes(cell):
    """Paper Fig. 3: +-4 mm training in robot x with the sensor tilted against that axis."""
    spec = SensorSpec(noise_sigma=0.0, n_points=1280, camera_baseline=0.04)
    section = build_section("step", {"height": 0.003})
    tilt = np.radians(33.0)  # the robot's x axis lies in the laser plane, 33 deg off its y axis
    T_feature_tcp = make_pose(np.diag([1.0, -1.0, -1.0]) @ rot_x(np.radians(15.0)))
    T_sensor_feature0 = inverse(T_feature_tcp @ make_pose(t=[0.0, 0.0, -spec.standoff_mid]))
    x_robot = np.array([0.0, -np.cos(tilt), np.sin(tilt)])  # in sensor axes
    rng = np.random.default_rng(0)

    def measure(offset):
        T = make_pose(t=-offset[0] * x_robot) @ T_sensor_feature0  # the sensor moves by +offset
        return extract(simulate_profile(T, section, spec, rng), "step").values

    t = train_point(measure, ("x",), {"x": 4e-3})
    ds1, ds2, ds3 = t.S[:, 0]
    assert ds1 * ds2 < 0, "s1 and s2 slopes of opposite sign"
    assert abs(ds1) > 0.3 and abs(ds2) > 0.3
    assert abs(ds3) < 1e-6, "the base-line angle does not change under translation"


def test_cli_run_writes_the_documented_json(tmp_path, capsys):
    out = tmp_path / "run.json"
    assert main(["run", "--seed", "3", "--json", str(out), "--no-archive"]) == 0
    text = capsys.readouterr().out
    assert "paper eq. 8 (compensated)" in text and "S01" in text
    data = json.loads(out.read_text())
    assert data["format"] == "pathcorr-run/1" and data["seed"] == 3
    assert len(data["points"]) == 42
    p = data["points"][0]
    assert set(p) >= {"name", "dofs", "eq8_mm_deg", "truth_mm_deg", "error_mm_deg", "flags", "training"}
    err = np.array(p["eq8_mm_deg"]) - np.array(p["truth_mm_deg"])
    np.testing.assert_allclose(err, p["error_mm_deg"], atol=1e-5)
    assert data["summary"]["eq8"]["rms_mm"] < data["summary"]["none"]["rms_mm"]


def test_cli_run_same_seed_same_report(capsys):
    main(["run", "--seed", "5", "--no-archive"])
    a = capsys.readouterr().out
    main(["run", "--seed", "5", "--no-archive"])
    assert capsys.readouterr().out == a


def test_run_reports_its_consistency(default_job):
    from pathcorr.simulation.job_report import run_json, run_text

    c = default_job.run.consistency
    assert c is not None and not c.flagged and c.dof > 0
    assert f"consistency: {c.message}" in run_text(default_job)
    block = json.loads(json.dumps(run_json(default_job)))["estimate"]["consistency"]
    assert block["flagged"] is False and block["dof"] == c.dof and block["action"] == "none"
    assert set(block["per_kind"]) == {"step", "lap", "fillet"}
    assert block["scale"] == pytest.approx(np.sqrt(c.nis / c.dof))
