"""Control charts over work objects (issue 19, item 2).

Truths: Gaussian series with a known shift (the charts' false-alarm rate and delay), and an
archive of 50 simulated runs of the default cell whose world moves one correction point's
part 3 sigma along its surface normal from run 30 on (the simulator's truth, not the
estimate, is shifted: the pipeline must carry it into the archived deviations).
"""

from __future__ import annotations

import csv
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from pathcorr.archive import (
    CellRecord,
    RunRecord,
    TrainingRecord,
    open_archive,
    write_cell,
    write_run,
    write_training,
)
from pathcorr.archive.results import PIPELINE, outcome_result
from pathcorr.cell.loader import default_cell_path
from pathcorr.report.files import write_trend
from pathcorr.report.trend import TrendError, control_chart, limit_width
from pathcorr.report.trend_data import read_trend
from pathcorr.simulation.controller import measure, train_station
from pathcorr.simulation.runs import RawRun
from pathcorr.simulation.sensor_source import SimulatedSensor
from pathcorr.simulation.truth import draw_truth

RUNS, DRIFT_FROM, POINT = 50, 30, "S07"


def test_a_stable_gaussian_chart_set_raises_few_false_alarms_and_a_shift_is_seen_soon():
    rng = np.random.default_rng(7)
    series, runs, reps, alarms, seen = 100, 50, 40, 0, 0
    for _ in range(reps):
        x = rng.normal(2.0, 0.3, (runs, series))
        x[DRIFT_FROM:, 0] += 3 * 0.3
        c = control_chart(x, [f"s{i}" for i in range(series)], ["mm"] * series)
        alarms += bool(c.out[:DRIFT_FROM].any())
        first = c.first_out()[0]
        seen += DRIFT_FROM <= first < DRIFT_FROM + 5
    assert alarms <= 0.15 * reps  # alpha = 5 % per chart set (Bonferroni), some slack for 40 draws
    assert seen >= 0.75 * reps


def test_limit_width_is_three_sigma_for_one_value_and_grows_with_the_number_judged():
    assert limit_width(1, 1, alpha=0.5) == 3.0
    assert 4.0 < limit_width(100, 50) < 5.0
    with pytest.raises(TrendError, match="alpha"):
        limit_width(1, 1, alpha=0.0)


def test_the_ewma_and_moving_range_follow_their_definitions():
    x = np.array([[1.0], [3.0], [np.nan], [2.0], [0.0], [1.0]])
    c = control_chart(x, ["a"], ["mm"], baseline=6, lam=0.5)
    centre = np.mean([1.0, 3.0, 2.0, 0.0, 1.0])
    want, z = [], centre
    for v in x[:, 0]:
        z = z if np.isnan(v) else 0.5 * v + 0.5 * z
        want.append(z)
    assert np.allclose(c.ewma[:, 0], want)
    assert np.allclose(c.moving_range[:, 0], [np.nan, 2.0, np.nan, np.nan, 2.0, 1.0], equal_nan=True)
    assert np.isclose(c.sigma[0], np.std([1.0, 3.0, 2.0, 0.0, 1.0], ddof=1))
    assert np.all(np.isnan(control_chart(x, ["a"], ["mm"], baseline=5).centre))  # 4 values: too few
    with pytest.raises(TrendError, match="baseline"):
        control_chart(x, ["a"], ["mm"], baseline=3)


def _archive_runs(tmp_path, cell, shift_mm: float, first: int, count: int, archive=None, ids=None):
    """``count`` runs of new work objects after one training; from run ``DRIFT_FROM`` on the
    world's part at POINT is moved ``shift_mm`` along its surface normal."""
    seed = 11
    sensor = SimulatedSensor(cell, seed)
    station = train_station(cell, sensor)
    if archive is None:
        archive = open_archive(str(tmp_path / "trend.zarr"), mode="a")
        text = default_cell_path().read_text(encoding="utf-8")
        ids = {"cell": write_cell(archive, CellRecord(cell.name, cell.source, text))}
        ids["training"] = write_training(archive, TrainingRecord.from_cell(
            cell, station.trainings, "2026-01-01T00:00:00Z", ids["cell"]))
    point = cell.measurement.points[cell.measurement.index(POINT)]
    rng = np.random.default_rng([seed, first])
    t0 = datetime(2026, 1, 1, tzinfo=UTC)
    for r in range(first, first + count):
        truth = draw_truth(cell, rng, robots=sensor.truth.robots)
        if r >= DRIFT_FROM:
            pos = truth.positions[point.feature]
            k = int(np.argmin(np.abs(pos - point.at)))
            truth.deviations[point.feature][k, :3] += shift_mm * 1e-3 * point.R_wobj_train[:, 2]
        sensor.truth = truth
        result = measure(station, sensor, f"wo-{r}")
        plan = sensor.plan
        raw = RawRun(result.profiles, result.T_wobj_tcp_reported, plan.trigger_time, plan.motion_time)
        write_run(archive, RunRecord.from_raw(
            f"run-{r:03d}", t0 + timedelta(minutes=r), f"wo-{r}", cell, raw, result.corrections,
            training_id=ids["training"], cell_id=ids["cell"],
            results={PIPELINE: outcome_result(result.estimate, result.tables,
                                              consistency=result.consistency)}))
    return archive, ids


@pytest.mark.slow
def test_a_3_sigma_drift_of_one_point_from_run_30_is_out_of_control_within_5_runs_alone(
        tmp_path, default_cell):
    archive, ids = _archive_runs(tmp_path, default_cell, 0.0, 0, DRIFT_FROM)
    before = read_trend(archive)
    name = f"{POINT} z"
    s = before.names.index(name)
    sigma = float(np.std(before.values[:, s], ddof=1))
    _archive_runs(tmp_path, default_cell, 3.0 * sigma, DRIFT_FROM, RUNS - DRIFT_FROM, archive, ids)
    data = read_trend(archive)
    assert len(data.run_ids) == RUNS and not data.skipped
    chart = control_chart(data.values, data.names, data.unit)
    early = chart.out[:DRIFT_FROM].any(axis=0)
    assert not early.any(), [data.names[j] for j in np.flatnonzero(early)]
    first = chart.first_out()[s]
    assert DRIFT_FROM <= first < DRIFT_FROM + 5, first
    html, table, out = write_trend(archive, tmp_path / "out")
    assert out == int(chart.out.any(axis=0).sum()) >= 1
    rows = {r["series"]: r for r in csv.DictReader(table.read_text(encoding="utf-8").splitlines())}
    assert rows[name]["first_out_of_control"] == data.run_ids[first]
    assert html.read_text(encoding="utf-8").count('class="ooc"') == int(chart.out.sum())
