"""The training's own consistency with the feature noise (pathcorr/correction/training_check.py):
against its chi-square distribution on synthetic trainings, and on the simulator."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from estimation.consistency import Consistency
from pathcorr.correction.training import train_from_samples, training_offsets
from pathcorr.correction.training_check import check_training, point_statistic

SIGMA_ANGLE = 1e-4  # rad
STEPS = {"y": 2e-3, "z": 2e-3, "rx": 0.02}


def _training(rng, dofs=("y", "z", "rx"), factor=1.0, pattern=None, gross=None):
    """A point trained on a flat seam: y, z follow the moves, the surface angle follows rx only
    (exactly: a turn about the seam turns the profile), with ``factor`` x the angle noise."""
    offsets = training_offsets(dofs, STEPS, pattern)
    values = np.column_stack([-offsets[:, 1], 0.1 - offsets[:, 2], 0.2 - offsets[:, 3]])
    values += rng.normal(0.0, 2e-6, values.shape) * [1, 1, 0]
    values[:, 2] += factor * SIGMA_ANGLE * rng.standard_normal(len(offsets))
    if gross is not None:
        values[gross, 2] += 50 * SIGMA_ANGLE
    return train_from_samples(offsets, values, dofs)


def _noise(n):
    return np.broadcast_to(np.diag([1e-12, 1e-12, SIGMA_ANGLE**2]), (n, 3, 3))


def test_the_statistic_is_chi_square_with_the_translation_fits_degrees_of_freedom():
    rng = np.random.default_rng(1)
    for pattern, dof in (((-1.0, 1.0), 2), ((-2.0, -1.0, 1.0, 2.0), 6)):
        values = np.array([point_statistic(_training(rng, pattern=pattern), SIGMA_ANGLE**2)
                           for _ in range(1000)])
        assert set(values[:, 1]) == {dof}  # y and z fits; rx left out
        # mean dof, and the distribution (KS against chi2(dof))
        assert abs(values[:, 0].mean() - dof) < 4 * np.sqrt(2 * dof / 1000)
        assert stats.kstest(values[:, 0], stats.chi2(dof).cdf).pvalue > 1e-3


def test_p_values_are_uniform_and_five_times_the_noise_is_always_flagged():
    rng = np.random.default_rng(2)
    names = [f"P{i:02d}" for i in range(20)]
    nominal = [check_training(names, [_training(rng) for _ in names], _noise(20)) for _ in range(100)]
    assert stats.kstest([c.p_value for c in nominal], "uniform").pvalue > 1e-3  # false alarms at p
    assert abs(np.mean([c.scale for c in nominal]) - 1.0) < 0.03
    noisy = [check_training(names, [_training(rng, factor=5.0) for _ in names], _noise(20))
             for _ in range(10)]
    assert all(c.flagged for c in noisy) and 4.0 < np.mean([c.scale for c in noisy]) < 6.0
    assert "training mismatch: the training's surface-angle residuals are" in noisy[0].message


def test_one_wrong_move_is_named_not_the_noise_model():
    rng = np.random.default_rng(3)
    names = [f"P{i:02d}" for i in range(20)]
    trainings = [_training(rng, gross=2 if i == 7 else None) for i in range(20)]
    result = check_training(names, trainings, _noise(20))
    assert result.gross == ("P07",) and not result.flagged and result.points == 19
    many = [_training(rng, gross=2 if i % 3 == 0 else None) for i in range(20)]
    assert check_training(names, many, _noise(20)).flagged  # 7 of 20: a mismatch, not a few moves


def test_no_translation_moves_no_verdict():
    rng = np.random.default_rng(4)
    result = check_training(["P"], [_training(rng, dofs=("rx",))], _noise(1))
    assert result.dof == 0 and not result.flagged and "no translation moves" in result.message


def test_a_flagged_training_flags_the_run():
    run = Consistency(nis=100.0, dof=100, scale=1.0, p_value=0.5, outliers=0, measured=42, per_kind=(),
                      p_threshold=1e-3, flagged=False, message="consistent: residual scale 1.00x ...")
    ok = run.with_training(1.02, 0.4, False, "training consistent")
    assert not ok.flagged and ok.message == run.message and ok.training_scale == 1.02
    bad = run.with_training(4.9, 1e-300, True, "training mismatch: the training's ...")
    assert bad.flagged and bad.message.startswith("training mismatch")
    assert bad.summary()["training_scale"] == 4.9


@pytest.mark.slow
def test_the_simulator_training_with_five_times_the_feature_noise_is_flagged():
    from pathcorr.cell.loader import load_cell
    from pathcorr.simulation.controller import measure, train_station
    from pathcorr.simulation.mismatch import NoisierFeatures
    from pathcorr.simulation.sensor_source import SimulatedSensor

    cell = load_cell()
    for factor in (1.0, 5.0):
        sensor = SimulatedSensor(cell, 3)
        source = NoisierFeatures(sensor, cell, factor, np.random.default_rng(5)) if factor > 1 else sensor
        station = train_station(cell, source)
        check = station.training_check()
        assert check.flagged == (factor > 1), check.message
        assert (0.8 < check.scale < 1.25) if factor == 1 else check.scale > 2.0
        run = measure(station, source, "wo")
        assert run.consistency.flagged == (factor > 1) and run.consistency.training_scale == check.scale
