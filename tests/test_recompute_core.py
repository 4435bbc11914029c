"""The recomputation core and the archived outcome (estimate + tables), on a real simulated job.

Truths: the pipeline itself (:func:`pathcorr.correction.pipeline.process_run` and the station's own
run), the planner's ``last_good`` rule applied by the planner, the correction law written
out per point from S, J and s0, the training fit from the archived samples, and numbers
computed by hand for the comparison statistics.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from estimation import EstimationSettings
from estimation.marginals import JointBlocks
from pathcorr.archive import (
    RunRecord,
    TrainingRecord,
    add_result,
    open_archive,
    read_run,
    read_training,
    write_run,
    write_training,
)
from pathcorr.archive.results import PIPELINE, outcome_result, read_outcome, read_tables, table_corrections
from pathcorr.correction.pipeline import process_run
from pathcorr.correction.point_noise import cell_feature_noise
from pathcorr.correction.pointwise import CorrectionModel
from pathcorr.correction.training import train_from_samples
from pathcorr.errors import EstimationError, PlanningError, TrainingError
from pathcorr.recompute.core import (
    PointStats,
    RecomputeSettings,
    build_context,
    change,
    hold,
    load_settings,
    plan_for,
    recompute_run,
    result_name,
    segment_sizes,
    summarise,
)
from planner.distribute import distribute, plan_cell
from planner.safety import apply_on_reject

TIME = "2026-05-01T10:00:00Z"


@pytest.fixture(scope="module")
def job(default_job):
    return default_job


@pytest.fixture(scope="module")
def plan(default_cell):
    return plan_cell(default_cell)


@pytest.fixture(scope="module")
def context(job, plan):
    names = tuple(p.name for p in job.cell.measurement.points)
    return build_context(job.cell, "t0001", job.trainings, names, cell_feature_noise(job.cell), plan)


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


ESTIMATE_FIELDS = ("T", "theta", "T_cov", "corrections", "cov", "deviations", "outlier", "whitened_residual",
                   "weights", "linearisation_point")


def _assert_estimates_equal(got, want) -> None:
    for name in ESTIMATE_FIELDS:
        assert _same(getattr(got, name), getattr(want, name)), name
    for block in ("T", "dd", "dT", "d_next"):
        assert _same(getattr(got.joint, block), getattr(want.joint, block)), block
    assert (got.iterations, got.converged) == (want.iterations, want.converged)


def _assert_tables_equal(got, want, timing: bool = True) -> None:
    assert list(got) == list(want)
    for program in want:
        g, w = got[program], want[program]
        assert (g.robot, g.program, g.frame, g.vendor) == (w.robot, w.program, w.frame, w.vendor)
        assert (g.T_frame_tcp is None) == (w.T_frame_tcp is None)
        assert w.T_frame_tcp is None or _same(g.T_frame_tcp, w.T_frame_tcp)
        assert g.solve_time == w.solve_time or not timing
        for a, b in zip(g.rows, w.rows, strict=True):
            assert (a.name, a.index, a.status, a.limit) == (b.name, b.index, b.status, b.limit)
            assert a.held == b.held
            assert a.sigma == b.sigma and a.clipped_by == b.clipped_by and _same(a.correction, b.correction)


def test_outcome_reads_back_bit_identical_and_predicts_like_the_original(job, tmp_path):
    est, tables = job.run.estimate, job.run.tables
    assert set(tables) == {"weld", "clean", "inspect"}
    archive = open_archive(tmp_path / "a", mode="a")
    write_run(archive, RunRecord.from_raw("r1", TIME, "b1", job.cell, job.raw, job.corrections))
    add_result(archive, "r1", PIPELINE, outcome_result(est, tables, eq8=job.corrections.eq8,
                                                       previous_run="r0", attrs={"who": "test"}))
    result = read_run(archive, "r1", profiles=False).results[PIPELINE]
    back = read_outcome(result, est.problem)
    _assert_estimates_equal(back.estimate, est)
    assert back.estimate.solve_time == est.solve_time
    _assert_tables_equal(back.tables, tables)
    assert _same(back.eq8, job.corrections.eq8) and back.eq7 is None
    assert result.attrs["previous_run"] == "r0" and result.attrs["who"] == "test"
    # The rebuilt chain and joint blocks predict unmeasured points exactly as the original.
    points = job.cell.applications[0].points
    q = (np.array([job.cell.workobject.feature_index(p.feature) for p in points]),
         np.array([p.at for p in points]), np.array([p.T_wobj_feature[:3, 3] for p in points]))
    for got, want in zip(back.estimate.predict(*q), est.predict(*q), strict=True):
        assert _same(got, want)
    light = table_corrections(result)
    assert all(_same(light[p][0], t.corrections) and light[p][1] == t.statuses for p, t in tables.items())


def test_archived_training_keeps_value_sigma_and_refits_J_exactly(job, tmp_path):
    archive = open_archive(tmp_path / "a", mode="a")
    tid = write_training(archive, TrainingRecord.from_cell(job.cell, job.trainings, TIME, None))
    for t, orig in zip(read_training(archive, tid).trainings, job.trainings, strict=True):
        assert orig.value_sigma is not None and _same(t.value_sigma, orig.value_sigma)
        refit = train_from_samples(t.samples.offsets, t.samples.values, t.dofs, value_sigma=t.value_sigma)
        assert _same(refit.J, t.J) and _same(refit.J, orig.J)


def test_recompute_run_is_the_pipeline_and_reproduces_the_station_run(job, context, plan):
    c = job.corrections
    got = recompute_run(context, EstimationSettings(), c.features, c.robot_offset, shared=False)
    model = CorrectionModel.from_trainings(job.trainings)
    want = process_run(job.cell, model, context.cov, None, job.raw.T_wobj_tcp, 1, "b1",
                       distribute=lambda est: distribute(plan, est), features=c.features)
    for name in ("robot_offset", "eq7", "eq8", "R_wobj_train"):
        assert _same(getattr(got.corrections, name), getattr(want.corrections, name)), name
        assert _same(getattr(got.corrections, name), getattr(c, name)), name  # the station's own run
    _assert_estimates_equal(got.estimate, want.estimate)
    _assert_estimates_equal(got.estimate, job.run.estimate)
    _assert_tables_equal(got.tables, job.run.tables, timing=False)
    # The shared factorisation (the default): the same run to round-off.
    fast = recompute_run(context, EstimationSettings(), c.features, c.robot_offset)
    assert fast.path == "shared" and got.path == "own"
    assert _same(fast.corrections.eq8, got.corrections.eq8)
    for name in ("theta", "corrections", "deviations"):
        assert np.abs(getattr(fast.estimate, name) - getattr(got.estimate, name)).max() < 1e-9, name
    assert np.abs(fast.estimate.cov - got.estimate.cov).max() < 1e-9 * np.abs(got.estimate.cov).max()
    assert _same(fast.estimate.outlier, got.estimate.outlier)
    for program, table in got.tables.items():
        assert fast.tables[program].statuses == table.statuses
        assert np.nanmax(np.abs(fast.tables[program].corrections - table.corrections), initial=0.0) < 1e-9


def test_a_new_training_gives_the_correction_law_of_that_training(default_cell, job, plan):
    from pathcorr.simulation.job import run_job

    other = run_job(default_cell, seed=2)  # another set-up: its training, its run
    names = tuple(p.name for p in default_cell.measurement.points)
    ctx = build_context(default_cell, "t0002", other.trainings, names, cell_feature_noise(default_cell), plan)
    c = job.corrections
    got = recompute_run(ctx, EstimationSettings(), c.features, c.robot_offset).corrections.eq8
    for i, t in enumerate(other.trainings):  # eq. 8 written out: J (s0 - s) + J S (x - x0)
        axes = [("x", "y", "z", "rx", "ry", "rz").index(d) for d in t.dofs]
        want = t.J @ (t.s0 - c.features.values[i, :len(t.s0)]) + t.J @ t.S @ c.robot_offset[i, axes]
        np.testing.assert_allclose(got[i, axes], want, rtol=1e-10, atol=1e-15)
        assert np.all(np.delete(got[i], axes) == 0.0)
    assert not np.allclose(got, c.eq8, atol=1e-7)  # another training, other corrections


def test_a_training_of_other_points_is_refused(job, plan):
    with pytest.raises(TrainingError, match="training t9 is of points"):
        build_context(job.cell, "t9", job.trainings[:-1], ("A",) * 41, cell_feature_noise(job.cell), plan)


def test_hold_is_the_planners_last_good_rule(job, plan):
    est = job.run.estimate
    good = distribute(plan, est)
    scale = 1e4  # covariances x 1e4: every sigma x 100, beyond every process tolerance
    doubtful = dataclasses.replace(est, cov=est.cov * scale, joint=JointBlocks(
        *(getattr(est.joint, b) * scale for b in ("T", "dd", "dT", "d_next"))))
    want = distribute(plan, doubtful, on_reject_last=good)["inspect"]
    raw = distribute(plan, doubtful)["inspect"]
    check = next(p for p in plan.programs if p.program.name == "inspect").hold_check()
    _assert_tables_equal({"inspect": hold(raw, good["inspect"], check)}, {"inspect": want}, timing=False)
    loose = dataclasses.replace(check, tolerance=1.0)  # the default cell's bodies vary beyond 2 mm
    got = hold(raw, good["inspect"], loose)
    assert "flagged" in raw.statuses and sum(r.held for r in got.rows) > 0  # the rule acts here
    assert got.rows == tuple(apply_on_reject(list(raw.rows), "last_good", good["inspect"], loose))
    _assert_tables_equal({"inspect": hold(raw, None, check)}, {"inspect": raw})


def test_a_table_does_not_depend_on_what_the_worker_planned_before(job):
    est = job.run.estimate
    far = dataclasses.replace(est, theta=est.theta * 5, deviations=est.deviations * 5)  # beyond the limits
    assert segment_sizes(job.cell)[-1] == 96  # weld's 66 points in one segment
    first = distribute(plan_for(job.cell, "cvxpy"), far)
    plan = plan_for(job.cell, "cvxpy")
    distribute(plan, est)
    _assert_tables_equal(distribute(plan, far), first, timing=False)
    assert plan_for(dataclasses.replace(job.cell, applications=()), "cvxpy") is None


@pytest.mark.parametrize("text, expected", [
    ("[estimation]\nrobust = 'cauchy'\nrobust_k = 2\ntol = 0.001\n[planning]\nbackend = 'clarabel'\n",
     RecomputeSettings(EstimationSettings(robust="cauchy", robust_k=2.0, tol=1e-3), "clarabel")),
    ("", RecomputeSettings()),
    ("[estimation]\nmax_iterations = 5\noutlier_threshold = 3.5\n",
     RecomputeSettings(EstimationSettings(max_iterations=5, outlier_threshold=3.5))),
])
def test_settings_files(tmp_path, text, expected):
    path = tmp_path / "s.toml"
    path.write_text(text)
    assert load_settings(path) == expected
    assert result_name(None, expected) == f"recomputed.own.{expected.digest()}"
    assert result_name("t0002", expected).startswith("recomputed.t0002.")


@pytest.mark.parametrize("text, error, message", [
    ("[estimation]\nrobust = 'l1'\n", EstimationError,
     "s.toml: estimation.robust: expected one of none, huber, cauchy, got 'l1'"),
    ("[estimation]\nrobust_k = -1\n", EstimationError,
     "s.toml: estimation.robust_k: expected a positive number"),
    ("[estimation]\nmax_iterations = 2.5\n", EstimationError,
     "s.toml: estimation.max_iterations: expected an integer"),
    ("[estimation]\ntoll = 1e-3\n", EstimationError,
     "s.toml: estimation.toll: unknown key; did you mean 'tol'\\? valid keys here: max_iterations, "
     "outlier_threshold, robust, robust_k, tol"),
    ("[planning]\nbackend = 'osqp'\n", PlanningError,
     "s.toml: planning.backend: expected one of cvxpy, clarabel"),
    ("[estimaton]\n", EstimationError,
     "s.toml: estimaton: unknown key; did you mean 'estimation'\\? valid keys here: estimation, planning"),
    ("[estimation\n", EstimationError, "s.toml: not valid TOML"),
])
def test_settings_errors_name_the_file_and_key(tmp_path, text, error, message):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(error, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_settings(path)


def test_missing_settings_file(tmp_path):
    with pytest.raises(EstimationError, match=f"{tmp_path / 'none.toml'}: cannot read the settings file"):
        load_settings(tmp_path / "none.toml")


def test_changes_and_their_statistics_by_hand():
    names = ("A", "B", "C")
    old = np.array([[1e-3, 0, 0, 0, 0, 0], [0, 2e-3, 0, 0.01, 0, 0], [np.nan] * 6])
    new = np.array([[1e-3, 0, 4e-3, 0, 0, 0], [0, 2e-3, 0, 0.0, 0, 0], [0, 0, 1e-3, 0, 0, 0]])
    c = change("eq8", "meas", names, old, new, changed=1)
    np.testing.assert_allclose(c.d_translation[:2], [4e-3, 0.0])
    np.testing.assert_allclose(c.d_rotation[:2], [0.0, 0.01])
    assert np.isnan(c.d_translation[2]) and c.new_translation[2] == 1e-3
    s = summarise(c)
    assert (s.points, s.max_translation, s.max_rotation, s.changed) == (2, 4e-3, 0.01, 1)
    assert s.rms_translation == pytest.approx(np.sqrt((16e-6 + 0.0) / 2))
    stats = PointStats("eq8", "meas", names)
    stats.add(c)
    stats.add(change("eq8", "meas", names, new, new))
    assert stats.runs.tolist() == [2, 2, 1]
    np.testing.assert_allclose(stats.rms(stats.sum_change)[:2], [np.sqrt(16e-6 / 2), 0.0])
    # A: |old| 1 mm, then sqrt(17) mm (the second run's old is the first's new); C: second run only
    np.testing.assert_allclose(stats.rms(stats.sum_old), [np.sqrt((1 + 17) / 2) * 1e-3, 2e-3, 1e-3])
    np.testing.assert_allclose(stats.max_change, [4e-3, 0.0, 0.0])
    assert summarise(change("joint", "meas", names, None, new)).points == 0


def test_tables_without_poses_round_trip(job):
    tables = {p: dataclasses.replace(t, T_frame_tcp=None) for p, t in job.run.tables.items()}
    result = outcome_result(job.run.estimate, tables)
    _assert_tables_equal(read_tables(result), tables)


def test_archive_job_writes_the_pipeline_outcome(job, tmp_path):
    from pathcorr.simulation.job_archive import archive_job

    archive = open_archive(tmp_path / "a", mode="a")
    archive_job(archive, job, Path(job.cell.source).read_text(encoding="utf-8"), TIME, "sim-1", "sim-seed1")
    result = read_run(archive, "sim-1", profiles=False).results[PIPELINE]
    back = read_outcome(result, job.run.estimate.problem)
    _assert_estimates_equal(back.estimate, job.run.estimate)
    _assert_tables_equal(back.tables, job.run.tables)
