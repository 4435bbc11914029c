"""A station with an archive records every training set and finished run."""

from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from pathcorr.archive import COMPLETE, list_runs, open_archive, read_run, training_ids
from pathcorr.archive.recorder import StationArchive
from pathcorr.archive.results import PIPELINE
from pathcorr.simulation.controller import measure, train_station
from pathcorr.simulation.sensor_source import SimulatedSensor
from pathcorr.simulation.truth import draw_truth


def test_every_run_of_a_station_is_archived_with_its_results(tmp_path, default_cell):
    archive = open_archive(tmp_path / "a", mode="a")
    ticks = iter(range(10))
    recorder = StationArchive(archive, default_cell, Path(default_cell.source).read_text(),
                              clock=lambda: datetime(2026, 12, 13, 4, 0, next(ticks), tzinfo=UTC))
    sensor = SimulatedSensor(default_cell, 3)
    station = train_station(default_cell, sensor)
    station.on_run = recorder.record
    first = measure(station, sensor, "WO-1")
    sensor.truth = draw_truth(default_cell, sensor.rng, robots=sensor.truth.robots)
    measure(station, sensor, "WO-2")
    infos = list_runs(archive)
    assert [i.status for i in infos] == [COMPLETE, COMPLETE]
    assert len(training_ids(archive)) == 1, "one training set, written once"
    rec = read_run(archive, infos[0].run_id)
    assert rec.workobject_id == "WO-1"
    np.testing.assert_array_equal(rec.T_wobj_tcp, first.T_wobj_tcp_reported)
    np.testing.assert_array_equal(rec.corrections.eq8, first.corrections.eq8, strict=False)
    assert PIPELINE in rec.results
