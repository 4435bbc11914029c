"""A serving station's memory stays bounded over many runs (issue 21).

What a station holds is the last ``runs_in_memory`` runs and one entry in each of its caches
(correction models, plan, prior graph); the recorder keeps an index of work objects. Truth:
tracemalloc's count of the bytes Python and numpy hold, after a warm-up and again after many
more runs, with older work objects asked for (read back from the archive) and a point
retrained now and then (the models cache rebuilt). A station keeping every run would hold
at least one run's profiles more per run.
"""

from __future__ import annotations

import gc
import tracemalloc
from dataclasses import replace
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from pathcorr.archive import open_archive
from pathcorr.archive.recorder import StationArchive
from pathcorr.correction.training import training_offsets
from pathcorr.interface import messages as m
from pathcorr.interface.hub import Hub
from pathcorr.simulation.controller import measure, train_station
from pathcorr.simulation.sensor_source import SimulatedSensor

START = datetime(2026, 12, 1, 6, 0, 0, tzinfo=UTC)
WARMUP, MORE = 6, 18


def _retrain(station, sensor, i: int) -> None:
    p = station.cell.measurement.points[i]
    station.train_begin(i, sensor.plan.configurations[i])
    for offset in training_offsets(p.dofs, dict(zip(p.dofs, p.steps, strict=True))):
        station.measure_at(offset)
    station.train_end()


@pytest.mark.slow
def test_a_station_holds_no_more_memory_after_many_more_runs(default_cell, tmp_path):
    cell = replace(default_cell, interface=replace(default_cell.interface, runs_in_memory=2))
    ticks = iter(range(1000))
    recorder = StationArchive(open_archive(tmp_path / "a.zarr", mode="a"), cell,
                              Path(cell.source).read_text(),
                              clock=lambda: START + timedelta(minutes=next(ticks)))
    sensor = SimulatedSensor(cell, 4)
    station = train_station(cell, sensor)
    station.on_run, station.archived_run = recorder.record, recorder.find_run
    hub = Hub(station)
    program = cell.applications[0]
    models = {"last": None, "built": 0}

    def run(k: int) -> int:
        result = measure(station, sensor, f"WO-{k}")
        old = hub.corrections(m.CorrectionsRequest(program.robot, program.name, f"WO-{max(k - 4, 1)}", 0, ""))
        assert old.run_id == max(k - 4, 1)  # from the archive once it has left memory
        if k % 4 == 0:
            _retrain(station, sensor, k % len(cell.measurement.points))
        model = station.correction_models()[0]
        models["built"] += model is not models["last"]
        models["last"] = model
        return result.profiles.nbytes

    tracemalloc.start()
    try:
        for k in range(1, WARMUP + 1):
            run(k)
        gc.collect()
        warm = tracemalloc.get_traced_memory()[0]
        run_bytes = min(run(k) for k in range(WARMUP + 1, WARMUP + MORE + 1))
        gc.collect()
        grown = tracemalloc.get_traced_memory()[0] - warm
    finally:
        tracemalloc.stop()
    assert [r.run_id for r in station.runs] == [WARMUP + MORE - 1, WARMUP + MORE]
    assert models["built"] == 1 + (WARMUP + MORE) // 4  # the models were rebuilt after each retraining
    # 18 more runs, each holding >= run_bytes (its profiles, 0.86 MB) if kept: measured 0.05 MB in all
    # (keeping 30 runs: 18 MB); allowed a quarter of one run
    assert grown < run_bytes / 4, f"grew by {grown / 1e6:.2f} MB over {MORE} runs"
