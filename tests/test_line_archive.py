"""A line's work object in the archive across stations, and its recomputation.

Truths: what the line server served (its station results, the re-find values it used) must be
what the archive holds, and recomputing each station visit from the archive alone (the
measurement run's features and robot offsets, its training, the archived line file and
re-find values) must give the archived tables again; a visit whose measurement run is missing
fails alone, named.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_interface_session import SessionLink

from pathcorr.archive import list_runs, open_archive
from pathcorr.archive.line_recorder import LineArchive
from pathcorr.archive.line_records import read_line, read_visits, write_visit
from pathcorr.archive.recorder import StationArchive
from pathcorr.cli import main
from pathcorr.cli.archive_commands import RUNS_FAILED
from pathcorr.interface.client import Client
from pathcorr.interface.line_hub import LineHub
from pathcorr.interface.line_session import LineSession
from pathcorr.line.loader import default_line_path, load_line
from pathcorr.recompute.core import RecomputeSettings
from pathcorr.recompute.line import recompute_visits
from pathcorr.simulation.controller import train_station
from pathcorr.simulation.line_robot_sim import send_refinds
from pathcorr.simulation.line_world import LineSensor
from pathcorr.simulation.robot_sim import measurement_run
from pathcorr.simulation.runs import plan_measurement

SEED = 8
WO = "WB-3001"


@pytest.fixture(scope="module")
def archived(tmp_path_factory):
    """A line hub archiving into a fresh archive: one work object measured and re-found at both
    downstream stations over the session layer."""
    path = tmp_path_factory.mktemp("line") / "line.zarr"
    line = load_line()
    cell_text = open(line.cell.source, encoding="utf-8").read()
    recorder = LineArchive(StationArchive(open_archive(path, mode="a"), line.cell, cell_text), line,
                           default_line_path().read_text(encoding="utf-8"))
    sensor = LineSensor(line, SEED)
    station = train_station(line.cell, sensor)
    station.on_run, station.next_run_id = recorder.record, recorder.next_run_id
    hub = LineHub(line, station, recorder=recorder)
    meas = Client(SessionLink(LineSession(hub)), reply_timeout=0.01, retransmissions=0, busy_give_up=0.0)
    meas.hello("meas")
    meas.select(line.cell.name, "measure")
    measurement_run(meas, line.cell, plan_measurement(line.cell), WO, 0, wait=5.0)
    for st in line.downstream:
        robot = Client(SessionLink(LineSession(hub)), reply_timeout=0.01, retransmissions=0, busy_give_up=0.0)
        robot.hello(st.refinds[0].robot)
        send_refinds(robot, line, st, sensor.world.refinds(st, WO), WO)
    return line, hub, path


@pytest.mark.slow
def test_a_work_objects_record_across_stations_is_what_was_served(archived):
    line, hub, path = archived
    archive = open_archive(path)
    (run,) = list_runs(archive)
    assert run.workobject_id == WO and run.status == "complete"
    visits = read_visits(archive, WO)
    assert [v.station for v in visits] == [s.name for s in line.downstream]
    assert read_line(archive, visits[0].line_id).text == default_line_path().read_text(encoding="utf-8")
    for visit in visits:
        served = hub.results[visit.station][WO]
        assert visit.run_id == run.run_id and visit.status == served.estimate.status
        np.testing.assert_array_equal(visit.theta, served.estimate.theta)
        np.testing.assert_array_equal(visit.T_cov, served.estimate.T_cov)
        for name, table in served.tables.items():
            got = visit.tables[name]
            assert got.statuses == table.statuses and got.robot == table.robot
            np.testing.assert_array_equal(got.corrections, table.corrections)
        rs = hub.refind_sets[visit.station]
        assert visit.z.shape == (len(rs.names), 3) and np.isfinite(visit.z[:, 0]).all()


@pytest.mark.slow
def test_recompute_reproduces_the_archived_station_results_and_fails_a_visit_alone(archived, capsys):
    line, hub, path = archived
    archive = open_archive(path)
    changes = recompute_visits(archive, str(path), RecomputeSettings())
    assert [c.error for c in changes] == ["", ""]
    for c in changes:
        assert c.rows > 0 and c.status_changes == 0
        assert c.max_mm < 1e-6 and c.max_deg < 1e-7 and c.max_sigma_mm < 1e-6, c
    # a visit naming a measurement run the archive does not hold fails alone
    broken = replace(read_visits(archive)[0], run_id="run-19700101T000000.000000Z-0999")
    write_visit(open_archive(path, mode="a"), broken, "2026-12-18T00:00:00Z")
    changes = recompute_visits(open_archive(path), str(path))
    assert [bool(c.error) for c in changes] == [False, False, True]
    assert "run-19700101T000000.000000Z-0999" in changes[2].error
    # and the command line says so: every run and visit recomputed, the broken visit named
    capsys.readouterr()
    assert main(["recompute", str(path)]) == RUNS_FAILED
    out = capsys.readouterr().out
    assert "station visits recomputed: 3" in out and "run-19700101T000000.000000Z-0999" in out
