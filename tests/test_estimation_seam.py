"""The seam-crossing term of a point's measurement (estimation/seam.py) against exact geometry
and against the simulator's truth on a turned work object."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from estimation.seam import crossing_shift
from pathcorr.errors import EstimationError
from pathcorr.geometry import exp_so3


def _exact_crossing(t: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Where the line through t along exp(r) e_x meets the plane x = 0 (exact)."""
    u = exp_so3(r)[:, 0]
    return t - t[0] / u[0] * u


def test_the_term_is_where_the_turned_seam_crosses_the_plane():
    rng = np.random.default_rng(3)
    for _ in range(200):
        t = rng.uniform(-10e-3, 10e-3, 3)
        r = rng.uniform(-0.01, 0.01, 3)
        R = exp_so3(rng.normal(size=3))  # any training frame: the term is in its axes
        c = np.concatenate([R @ t, R @ r])[None]
        q = crossing_shift(c, R[None], np.array([True]))[0]
        exact = _exact_crossing(t, r)
        # to second order: what is left is third order (|t| |r|^2 ~ 1e-6 m)
        assert np.abs(exact[1:] - (t[1:] + q[1:3])).max() < 2e-6
        assert q[0] == 0.0 and np.all(q[3:] == 0.0)
    # and it matters: without it, the first-order y, z are off by |t_x| |r| ~ 1e-4 m
    t, r = np.array([8e-3, 0.0, 0.0]), np.array([0.0, 0.0, 0.0087])
    assert abs(_exact_crossing(t, r)[1] - t[1]) > 6e-5
    q = crossing_shift(np.concatenate([t, r])[None], np.eye(3)[None], np.array([False]))
    assert np.all(q == 0.0)  # a point that measures x measures no crossing


def test_a_point_that_measures_x_cannot_take_a_seam_crossing():
    from estimation.synthetic import make_layout, random_dofs, sample

    rng = np.random.default_rng(0)
    problem, _ = sample(rng, random_dofs(make_layout(20, rotations=True, training_frames=True), rng))
    seam = problem.dof_mask[:, 0].copy()
    assert seam.any()
    with pytest.raises(EstimationError, match=r"seam_crossing: point \d+ measures x"):
        replace(problem, seam_crossing=seam)


@pytest.mark.parametrize("rz_deg", [0.5, -0.5])
def test_a_turned_work_object_no_longer_biases_every_lap_point(rz_deg):
    """Random cell 10 of the any-cell harness, noise-free and error-free, its work object
    turned rz_deg about z: every lap point (x along the seam not trained) was 65 um off in y
    in the joint estimate (the seam crossing taken for the displacement); eq. 8, the in-plane
    correction, stays that far from the displacement by design."""
    from pathcorr.simulation.controller import measure, train_station
    from pathcorr.simulation.montecarlo import to_training
    from pathcorr.simulation.random_cell import random_cell
    from pathcorr.simulation.runs import run_truth
    from pathcorr.simulation.sensor_source import SimulatedSensor
    from pathcorr.simulation.truth import draw_truth

    seed = 20261217
    cell = random_cell(np.random.default_rng([seed, 10]))
    quiet = replace(cell.sensor, spec=replace(cell.sensor.spec, noise_sigma=0.0), trigger_jitter=0.0)
    still = {p.name: np.zeros(6) for p in cell.measurement.points}
    cell = replace(cell, sensor=quiet, simulation=replace(cell.simulation, robot_errors=False,
                                                          placement=np.zeros(6), deviations=still))
    sensor = SimulatedSensor(cell, seed + 10)
    station = train_station(cell, sensor)
    turned = replace(cell, simulation=replace(cell.simulation, placement=np.radians([0, 0, 0, 0, 0, rz_deg])))
    sensor.truth = draw_truth(turned, sensor.rng, robots=sensor.truth.robots)
    result = measure(station, sensor, "turned")
    truth = run_truth(turned, sensor.truth)
    points = cell.measurement.points
    lap = np.array([cell.workobject.feature(p.feature).section.kind == "lap" for p in points])
    assert lap.sum() >= 10 and not any("x" in p.dofs for p, k in zip(points, lap, strict=True) if k)
    joint = (to_training(cell, result.estimate.corrections) - truth.trained)[lap, 1:3]
    eq8 = (result.corrections.eq8 - truth.trained)[lap, 1:3]
    assert np.sqrt(np.mean(eq8[:, 0] ** 2)) > 50e-6  # the crossing is really there
    assert np.sqrt(np.mean(joint**2)) < 6e-6, np.sqrt(np.mean(joint**2, axis=0))
