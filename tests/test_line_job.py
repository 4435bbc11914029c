"""Lines (issue 18): the simulated line job, ``pathcorr run --line``, the re-find plan
(``pathcorr study line --quick`` runs in tests/test_studies.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pathcorr.cli import main as cli_main
from pathcorr.line.loader import load_line
from pathcorr.simulation.line_job import LineJob, pooled


@pytest.fixture(scope="module")
def job_runs():
    job = LineJob(load_line(), seed=7)
    return job, [job.run() for _ in range(2)]


def test_line_job_corrects_each_station(job_runs):
    """Re-found tables beat carried ones at every downstream station (truth: the simulator's)."""
    job, runs = job_runs
    for st in job.line.downstream:
        for prog in st.programs:
            refind, _, n = pooled(runs, st.name, prog, "refind")
            carry = pooled(runs, st.name, prog, "carry")[0]
            assert n > 0 and refind < carry / 2, (st.name, prog, refind, carry)
        for run in runs:
            est = next(s for s in run.stations if s.station == st.name).estimate
            assert est.status == ("ok",) * len(st.refinds) and est.unobservable == ()


def test_a_failed_refind_is_flagged_and_costs_its_information(job_runs):
    job, _ = job_runs
    line = job.line
    st = line.station("respot")
    run = job.run()
    station = next(s for s in run.stations if s.station == "respot")
    shape = station.estimate._prior.shape
    z = station.refinds.copy()
    z[5] = np.nan  # the only search along x fails
    est, tables = job.refind(st, shape, z)
    assert est.status[5] == "failed" and "x" in est.unobservable
    assert np.sqrt(est.T_cov[0, 0]) > 0.8 * st.placement_sigma[0]  # x from the fixture prior
    assert all(r.sigma >= 0 for t in tables.values() for r in t.rows)
    # the same with a station that stops on unseen DOFs: no corrections, the reason named
    stop, refused = job.refind(replace(st, on_unobservable="stop"), shape, z)
    assert stop.stopped and "cannot see" in stop.reason and "x" in stop.reason
    assert all(r.status == "rejected" for t in refused.values() for r in t.rows)


def test_run_line_prints_each_stations_tables(capsys):
    assert cli_main(["run", "--line", "--no-archive", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    for name in ("framing", "respot", "sealing"):
        assert f"station '{name}'" in out
    assert "table weld (robot weld1, re-found)" in out and "table inspect (robot inspect1, re-found)" in out
    assert "T6" in out and "L4" in out


def test_plan_refind_finds_a_set_that_sees_every_dof(job_runs):
    """The greedy plan on the respot station: with few re-finds DOFs are unseen and named, the
    planned set sees all six with at most 8, and more re-finds never predict worse."""
    from planner.points.refind import plan_station, refind_report

    job, runs = job_runs
    st = job.line.station("respot")
    shape = next(s for s in runs[0].stations if s.station == "respot").estimate.shape
    counts = plan_station(job.line, st, shape, job.plan, 8)
    assert counts[0].unseen and not counts[-1].unseen
    worst = [c.worst_sigma["weld"] for c in counts]
    assert all(b <= a * 1.001 for a, b in zip(worst, worst[1:], strict=False))
    assert "re-finds see every pose DOF" in refind_report(job.line, st, counts, job.plan)


def test_a_refused_measurement_is_not_carried():
    """A measurement run refused by the consistency check (here: a threshold every run fails)
    hands no shape down the line: every downstream table row is rejected, the reason named."""
    from pathcorr.cell.model import EstimationConfig

    line = load_line()
    cell = replace(line.cell, estimation=EstimationConfig(consistency_p=0.999999, on_mismatch="refuse"))
    job = LineJob(replace(line, cell=cell), seed=4)
    run = job.run(full=False)
    for st in run.stations:
        assert "measurement run was refused" in st.refused
        assert all(r.status == "rejected" for t in st.tables["refind"].values() for r in t.rows)
