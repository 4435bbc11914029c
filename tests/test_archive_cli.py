"""``pathcorr runs list|show`` and ``pathcorr run --archive`` through :func:`pathcorr.cli.main`.

Truth: the simulated job's own corrections, formatted independently of the CLI.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pathcorr.archive import RunRecord, list_runs, open_archive, read_run, write_run
from pathcorr.cli import main
from planner.outcome import STOP_EXIT


@pytest.fixture(scope="module")
def job(default_job):
    return default_job


@pytest.fixture
def archived(job, tmp_path) -> Path:
    """An archive with runs r1 (complete), r2 (its writer stopped before completing), r3 (damaged)."""
    root = tmp_path / "a"
    archive = open_archive(root, mode="a")
    for i, run_id in enumerate(("r1", "r2", "r3")):
        write_run(archive, RunRecord.from_raw(run_id, f"2026-05-0{i + 1}T10:00:00Z", f"body-{i + 1}",
                                              job.cell, job.raw, job.corrections))
    doc = json.loads((root / "runs/r2/zarr.json").read_text())
    del doc["attributes"]["pathcorr_complete"]  # the state a writer killed before its last step leaves
    (root / "runs/r2/zarr.json").write_text(json.dumps(doc))
    (root / "runs/r3/zarr.json").write_text("{")
    return root


def _eq8_text(job, i: int) -> str:
    """Point i's eq. 8 correction in its trained DOFs, mm and degrees, as the report prints it."""
    eq8, dofs = job.corrections.eq8[i], job.cell.measurement.points[i].dofs
    values = [eq8[k] * 1e3 if k < 3 else np.degrees(eq8[k])
              for k, d in enumerate(("x", "y", "z", "rx", "ry", "rz")) if d in dofs]
    return " ".join(f"{v:+.3f}" for v in values)


def test_runs_list_shows_every_run_with_its_status_and_eq8_summary(job, archived, capsys):
    assert main(["runs", "list", str(archived)]) == 0
    out = capsys.readouterr().out
    lines = {line.split()[0]: line for line in out.splitlines() if line.strip()}
    eq8 = job.corrections.eq8
    t = np.linalg.norm(eq8[np.all(np.isfinite(eq8), axis=1), :3], axis=1)
    assert "2026-05-01T10:00:00Z" in lines["r1"] and "body-1" in lines["r1"] and " complete" in lines["r1"]
    assert f"{np.sqrt(np.mean(t**2)) * 1e3:.3f}" in lines["r1"] and f"{len(t)}/42" in lines["r1"]
    assert "incomplete" in lines["r2"] and "body-2" in lines["r2"]
    assert "damaged" in lines["r3"]
    assert "r3: damaged: its metadata zarr.json is unreadable" in out


def test_runs_show_prints_one_row_per_point(job, archived, capsys):
    assert main(["runs", "show", str(archived), "r1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("run r1: 2026-05-01T10:00:00Z, work object body-1, 42 points")
    rows = {line.split()[0]: line for line in out.splitlines()}
    for i, p in enumerate(job.cell.measurement.points):
        assert _eq8_text(job, i) in rows[p.name]


@pytest.mark.parametrize("argv, message", [
    (["runs", "show", "{a}", "nope"], "no run 'nope'; 3 runs (last by name: r1, r2, r3)"),
    (["runs", "show", "{a}", "r2"], "runs/r2 is incomplete"),
    (["runs", "show", "{a}", "r3"], "runs/r3 is damaged"),
    (["runs", "list", "{a}/missing"], "no archive there"),
])
def test_runs_errors_are_one_line_and_exit_code_1(archived, capsys, argv, message):
    assert main([a.format(a=archived) for a in argv]) == 1
    err = capsys.readouterr().err
    assert err.startswith("pathcorr: error: archive ") and message in err and err.count("\n") == 1


def test_run_archives_by_default_or_where_asked(tmp_path, monkeypatch, capsys, default_cell):
    root = tmp_path / "runs"
    assert main(["run", "--seed", "1", "--archive", str(root)]) == 0
    out = capsys.readouterr().out
    (info,) = list_runs(open_archive(root))
    assert f"archived run {info.run_id} (training t0001, cell c0001) in {root}" in out
    run = read_run(open_archive(root), info.run_id)
    assert run.workobject_id == "sim-seed1" and run.settings["seed"] == 1 and run.profiles.shape[0] == 42
    # Without --archive: one archive per cell under the working directory; --no-archive: none.
    monkeypatch.chdir(tmp_path)
    # seed 2 with the weld robot's limits tighter than the placement needs (on_reject = "stop"): it
    # gets rejected rows, exit 4, the run archived all the same (under the cell's name)
    tight = tmp_path / "tight.toml"
    tight.write_text(Path(default_cell.source).read_text(encoding="utf-8").replace(
        "dof_mm = [14.0, 12.0, 12.0]", "dof_mm = [5.0, 4.0, 4.0]"), encoding="utf-8")
    assert main(["run", "--cell", str(tight), "--seed", "2"]) == STOP_EXIT
    assert main(["run", "--seed", "3", "--no-archive"]) == 0
    default = tmp_path / "pathcorr-archive" / f"{default_cell.name}.zarr"
    assert [r.workobject_id for r in list_runs(open_archive(default))] == ["sim-seed2"]
    out, err = capsys.readouterr()
    assert f"in {default}" in out and "pathcorr: stop: weld: " in err
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    assert "Default: pathcorr-archive/<cell name>.zarr in the working directory" in " ".join(
        capsys.readouterr().out.split())


def test_runs_show_says_what_each_robot_got(job, tmp_path, capsys):
    from pathcorr.simulation.job_archive import archive_job
    from planner.outcome import outcome_lines, program_outcome

    root = tmp_path / "job.zarr"
    text = Path(job.cell.source).read_text(encoding="utf-8")
    archive_job(open_archive(root, mode="a"), job, text, "2026-05-01T10:00:00Z", "sim-1", "body-1")
    assert main(["runs", "show", str(root), "sim-1"]) == 0
    out = capsys.readouterr().out
    assert "\nwhat each robot got:\n" in out
    for program in job.cell.applications:  # the same judgement as the job's own report
        robot = job.cell.robot(program.robot)
        expected = outcome_lines(program_outcome(job.run.tables[program.name], robot.process_tolerance,
                                                 robot.on_reject))
        assert "\n".join(expected) in out
