"""The pre-locating design (simulation.controller.measure_located) on a work object placed
far beyond what the taught poses see.

Truth: the simulator's needed corrections. A plain run of the frame rail with a large
placement draw loses many points out of the sensor's view; the located run (the first run's
pose correction applied to every measuring pose) measures them and its joint estimate stays
within its predicted sigma.
"""

from __future__ import annotations

import numpy as np
import pytest

from pathcorr.cell.loader import default_cell_path, load_cell
from pathcorr.simulation.controller import measure, measure_located, train_station
from pathcorr.simulation.montecarlo import to_training, trained_variance
from pathcorr.simulation.runs import run_truth
from pathcorr.simulation.sensor_source import SimulatedSensor
from pathcorr.simulation.truth import draw_truth

pytestmark = pytest.mark.slow


def test_a_located_run_measures_the_points_a_plain_run_loses():
    cell = load_cell(default_cell_path().parent / "frame-rail-kr210.toml")
    sensor = SimulatedSensor(cell, 20261217)
    station = train_station(cell, sensor)
    rng = np.random.default_rng(3)
    for _ in range(40):  # a work object turned far enough that the plain run loses points
        sensor.truth = draw_truth(cell, rng, robots=sensor.truth.robots)
        plain = measure(station, sensor, "plain")
        if np.sum(~plain.corrections.features.ok) >= 20:
            break
    else:
        pytest.fail("no work object of 40 lost 20 points in a plain run: the case is not tested")
    located = measure_located(station, sensor, "located")
    assert np.sum(~located.corrections.features.ok) <= 2, located.corrections.features.reason
    truth = run_truth(cell, sensor.truth)
    err = np.sum((to_training(cell, located.estimate.corrections) - truth.trained)[:, :3] ** 2, axis=1)
    ratio = np.sqrt(np.mean(err) / np.mean(trained_variance(cell, located.estimate.cov)))
    assert ratio < 1.6, ratio
    plain_err = np.sum((to_training(cell, plain.estimate.corrections) - truth.trained)[:, :3] ** 2, axis=1)
    assert np.sqrt(np.mean(err)) < 0.25 * np.sqrt(np.mean(plain_err))
