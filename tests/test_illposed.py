"""Ill-posed DOFs carry no information; a failed training sample (issue 15, items 2 and 6).

Against the simulator: the default cell with its sill (a step edge) trained in x, y, z, rx,
where x runs along the edge and cannot be seen.
"""

import tomllib

import numpy as np
import pytest

from pathcorr.cell.loader import default_cell_path, parse_cell
from pathcorr.correction.pipeline import estimation_problem
from pathcorr.correction.station import Station
from pathcorr.correction.training import training_offsets
from pathcorr.errors import TrainingError
from pathcorr.simulation.controller import train_station
from pathcorr.simulation.job import run_job
from pathcorr.simulation.sensor_source import SimulatedSensor


def _cell_with_sill_dofs(dofs: str):
    text = default_cell_path().read_text().replace('dofs = ["y", "z", "rx"]', f"dofs = {dofs}")
    return parse_cell(tomllib.loads(text), "sill-in-x.toml")


@pytest.fixture(scope="module")
def sill_in_x():
    return _cell_with_sill_dofs('["x", "y", "z", "rx"]')


def _sill(cell) -> np.ndarray:
    return np.array([p.feature == "sill" for p in cell.measurement.points])


def test_step_edge_trained_in_x_names_x_alone(sill_in_x):
    station = train_station(sill_in_x, SimulatedSensor(sill_in_x, 2))
    sill = [t for t, s in zip(station.trainings, _sill(sill_in_x), strict=True) if s]
    assert len(sill) == 20
    for t in sill:
        assert t.rank == 3 and t.unobservable == ("x",) and t.ill_posed_dofs == ("x",)
        # the noisy null direction has every DOF in it (what the old 1e-6 rule named)
        assert np.all(np.abs(t.null_space[:, 0]) > 1e-6)
    model, _ = station.correction_models()
    np.testing.assert_array_equal(model.observed[_sill(sill_in_x)],
                                  np.tile([False, True, True, True, False, False], (20, 1)))


def test_unseen_dof_is_left_to_the_prior_and_its_sigma_is_honest(sill_in_x):
    job = run_job(sill_in_x, seed=3)
    sill = _sill(sill_in_x)
    problem = estimation_problem(sill_in_x, job.corrections, np.tile(np.eye(6), (len(sill), 1, 1)))
    assert not problem.dof_mask[sill, 0].any() and problem.dof_mask[sill, 1:4].all()
    R = job.corrections.R_wobj_train
    C = np.einsum("nji,njk,nkl->nil", R, job.run.estimate.cov[:, :3, :3], R)
    sigma_x = np.sqrt(C[sill, 0, 0])
    # no measurement sees the sill's local deviation along x: its 1-sigma stays at least the
    # production prior's (the placement part is learnt from the roof and the pillar)
    prior_x = sill_in_x.workobject.production_sigma[0]
    assert np.all(sigma_x >= 0.999 * prior_x)
    # and the estimate's x error against the simulator's truth fits that sigma (the zero-valued
    # x 'measurement' gave ~1.8 mm errors against a 0.2 mm sigma here)
    z = (job.joint - job.truth.trained)[sill, 0] / sigma_x
    assert np.sqrt(np.mean(z**2)) < 2.0 and np.max(np.abs(z)) < 4.0
    # no weld row on the sill goes out with a sigma below that prior
    rows = [r for r in job.run.tables["weld"].rows if r.name.startswith("WS")]
    applied = [r for r in rows if r.status in ("ok", "clipped", "predicted")]
    assert applied and all(r.sigma >= prior_x for r in applied)
    # and their applied errors (the simulated weld robot, against the truth) fit that sigma
    names = {r.name for r in applied}
    weld = zip(job.run.tables["weld"].rows, job.applied["weld"], strict=True)
    z = [np.linalg.norm(e) / r.sigma for r, e in weld if r.name in names]
    assert max(z) < 4.0
    assert "ill-posed (x)" in job.flags(0)
    beyond = job.corrections.beyond_training
    for i in range(len(sill)):
        assert any(f.startswith("beyond-training") for f in job.flags(i)) == beyond[i]


class _FailingSensor:
    """The simulator, with the feature lost at chosen training samples of point 0."""

    def __init__(self, sensor: SimulatedSensor, lose) -> None:
        self.sensor, self.lose = sensor, lose

    def training_profile(self, point: int, offset: np.ndarray) -> np.ndarray:
        profile = self.sensor.training_profile(point, offset)
        return np.full_like(profile, np.nan) if point == 0 and self.lose(offset) else profile

    def run_profiles(self, triggers: np.ndarray) -> np.ndarray:
        return self.sensor.run_profiles(triggers)


def _train_point0(cell, lose) -> Station:
    station = Station(cell, _FailingSensor(SimulatedSensor(cell, 4), lose))
    p = cell.measurement.points[0]
    station.train_begin(0)
    for offset in training_offsets(p.dofs, dict(zip(p.dofs, p.steps, strict=True))):
        station.measure_at(offset)
    station.train_end()
    return station


def test_station_trains_from_the_other_samples_when_one_fails(default_cell):
    good = _train_point0(default_cell, lambda o: False).trainings[0]
    station = _train_point0(default_cell, lambda o: o[2] > 0)  # z+ lost
    t = station.trainings[0]
    assert t.dropped == (4,) and "DOF 'z'" in t.dropped_reasons[0]
    # the slope from the nominal and z- agrees with the full fit within 5 sigma of the
    # samples' noise (feature noise, and the robot's repeatability on the positions)
    rep = default_cell.measurement_robot.accuracy.repeatability / np.sqrt(3.0)
    noise = np.sqrt(np.diagonal(station.feature_noise[0]) + np.array([rep, rep, 0.0]) ** 2)
    np.testing.assert_array_less(np.abs(t.S[:, 1] - good.S[:, 1]), 5.0 * np.sqrt(2.0) * noise / t.steps[1])
    assert t.ill_posed_dofs == ()


def test_station_names_point_feature_dof_and_reason(default_cell):
    p = default_cell.measurement.points[0]
    with pytest.raises(TrainingError, match=rf"point '{p.name}' \(feature 'sill', program 'measure'\): "
                       r"training failed: no usable "
                       r"sample left for DOF\(s\) 'z': feature not found at DOF 'z' offset "
                       r"\[0, 0, -0\.004, .*\(m, rad\): \w+"):
        _train_point0(default_cell, lambda o: o[2] != 0)


def test_range_ratio_is_the_excursion_in_steps_over_observed_dofs():
    # a linear sensor (3 values) trained in x, y, z with x unseen: s = s0 + S (offset - delta)
    from pathcorr.correction.pipeline import Features, point_corrections
    from pathcorr.correction.pointwise import BEYOND_TRAINING, CorrectionModel
    from pathcorr.correction.training import train_point

    rng = np.random.default_rng(11)
    S = np.zeros((3, 6))
    S[:, 1:3] = rng.normal(size=(3, 2)) + 2.0 * np.eye(3)[:, :2]
    steps = {"x": 4e-3, "y": 2e-3, "z": 4e-3}
    tr = train_point(lambda o: S @ o, ("x", "y", "z"), steps)
    assert tr.ill_posed_dofs == ("x",)
    model = CorrectionModel.from_trainings([tr] * 4)
    delta = np.zeros((4, 6))
    delta[0, 1] = 0.5 * steps["y"]  # inside
    delta[1, 1] = -2.5 * steps["y"]  # 2.5 steps beyond in y
    delta[2, 2] = 1.2 * steps["z"]  # 1.2 steps in z
    delta[3, 0] = 10 * steps["x"]  # along the unseen x: no excursion the model extrapolates
    s = -(S @ delta.T).T  # measured at the nominal pose (no robot offset)
    features = Features(s, np.ones(4, bool), ("",) * 4, np.zeros(4))
    c = point_corrections(model, features, np.zeros((4, 6)), np.tile(np.eye(3), (4, 1, 1)))
    np.testing.assert_allclose(c.range_ratio, [0.5, 2.5, 1.2, 0.0], atol=1e-9)
    assert BEYOND_TRAINING == 1.0
    np.testing.assert_array_equal(c.beyond_training, [False, True, True, False])
    # no feature: no ratio, no flag
    lost = Features(np.full((4, 3), np.nan), np.zeros(4, bool), ("lost",) * 4, np.full(4, np.nan))
    c = point_corrections(model, lost, np.zeros((4, 6)), np.tile(np.eye(3), (4, 1, 1)))
    assert np.all(np.isnan(c.range_ratio)) and not c.beyond_training.any()
