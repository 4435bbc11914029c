"""Typed records on the archive, with data from the real simulator (the default job).

Truths: the records written (bit-identical round trip), the correction law itself (the
archived training and run reproduce the archived eq. 8 exactly: every correction maps to
its path point), and the training fit (the archived samples refit to the archived S).
"""

from __future__ import annotations

from dataclasses import fields, is_dataclass, replace
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest

from pathcorr.archive import (
    COMPLETE,
    CellRecord,
    Result,
    RunRecord,
    TrainingRecord,
    add_result,
    list_runs,
    open_archive,
    read_cell,
    read_field,
    read_run,
    read_runs,
    read_training,
    training_ids,
    utc_time,
    write_cell,
    write_run,
    write_training,
)
from pathcorr.archive.profiles import max_error
from pathcorr.correction.pointwise import CorrectionModel, apply
from pathcorr.correction.training import train_from_samples
from pathcorr.errors import ArchiveError
from pathcorr.simulation.job_archive import archive_job

TIME = "2026-05-01T10:00:00Z"


@pytest.fixture(scope="module")
def job(default_job):
    return default_job


@pytest.fixture
def archive(tmp_path):
    return open_archive(tmp_path / "a", mode="a")


def _equal(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)


def _assert_same(got, want, where: str = "") -> None:
    """Every field of two dataclass values equal: arrays bit for bit, nested dataclasses too."""
    for f in fields(want):
        g, w, name = getattr(got, f.name), getattr(want, f.name), f"{where}.{f.name}"
        if is_dataclass(w):
            _assert_same(g, w, name)
        elif isinstance(w, np.ndarray):
            assert _equal(g, w), name
        else:
            assert g == w, name


def _training_profiles(job) -> tuple[np.ndarray, ...]:
    """Per point (n_i, n, 2) profiles shaped like the training samples (from the run's)."""
    return tuple(np.repeat(job.raw.profiles[i][None], len(t.samples.offsets), axis=0) + 1e-4 * np.arange(
        len(t.samples.offsets))[:, None, None] for i, t in enumerate(job.trainings))


def _run(job, run_id="r1", time=TIME, workobject_id="body-0001", **kwargs) -> RunRecord:
    return RunRecord.from_raw(run_id, time, workobject_id, job.cell, job.raw, job.corrections, **kwargs)


def _assert_runs_equal(got: RunRecord, want: RunRecord) -> None:
    """All fields but the results (compared by the tests that write some); the profiles within
    half the step they are stored at (bit for bit when stored as float64)."""
    if want.profiles is not None and want.profile_step is not None:
        assert max_error(want.profiles, got.profiles) <= want.profile_step / 2 + 1e-12
        got, want = replace(got, profiles=None), replace(want, profiles=None)
    _assert_same(replace(got, results={}), replace(want, results={}))


def test_cell_training_and_run_round_trip_bit_identical(job, archive):
    text = Path(job.cell.source).read_text(encoding="utf-8")
    cell_id = write_cell(archive, CellRecord(job.cell.name, job.cell.source, text))
    cell = read_cell(archive, cell_id)
    assert (cell.text, cell.name, cell.source) == (text, job.cell.name, job.cell.source)
    profiles = _training_profiles(job)
    training = TrainingRecord.from_cell(job.cell, job.trainings, TIME, cell_id, profiles=profiles,
                                        settings={"pattern": [-1.0, 1.0]})
    training_id = write_training(archive, training)
    got = read_training(archive, training_id)
    assert (got.time, got.cell_id, got.point_names, got.settings, got.software) == (
        training.time, cell_id, training.point_names, training.settings, training.software)
    assert _equal(got.T_wobj_tcp, np.stack([p.T_wobj_tcp for p in job.cell.measurement.points]))
    assert {t.S.shape for t in got.trainings} == {t.S.shape for t in job.trainings}  # mixed DOF counts
    for i, (g, w) in enumerate(zip(got.trainings, job.trainings, strict=True)):
        _assert_same(g, w, f"training {i}")
        assert _equal(got.profiles[i], profiles[i])
    run = _run(job, training_id=training_id, cell_id=cell_id, settings={"seed": 1, "motion": "flyby"},
               results={"estimate": Result({"cov": np.tile(np.eye(6), (42, 1, 1)), "T": np.eye(4)},
                                           {"solver": "gtsam", "iterations": 3})})
    write_run(archive, run)
    back = read_run(archive, "r1")
    _assert_runs_equal(back, run)
    assert set(back.results) == {"estimate"} and back.results["estimate"].attrs == {"solver": "gtsam",
                                                                                      "iterations": 3}
    assert _equal(back.results["estimate"].arrays["cov"], run.results["estimate"].arrays["cov"])


def test_archived_training_and_run_reproduce_every_correction_exactly(job, archive):
    training_id = write_training(archive, TrainingRecord.from_cell(job.cell, job.trainings, TIME, None))
    write_run(archive, _run(job, training_id=training_id))
    run, training = read_run(archive, "r1", profiles=False), read_training(archive, training_id)
    model = CorrectionModel.from_trainings(training.trainings)
    c = run.corrections
    assert np.array_equal(apply(model, c.features.values, c.robot_offset), c.eq8, equal_nan=True)
    assert np.array_equal(apply(model, c.features.values), c.eq7, equal_nan=True)
    for t in training.trainings:
        refit = train_from_samples(t.samples.offsets, t.samples.values, t.dofs)
        assert np.array_equal(refit.S, t.S) and np.array_equal(refit.steps, t.steps)
        assert np.array_equal(refit.linearity_residual, t.linearity_residual)
        if t.rank == len(t.dofs):  # any (weighted) least-squares inverse is a left inverse of S
            assert np.allclose(t.J @ t.S, np.eye(len(t.dofs)), atol=1e-9)


def test_raw_runs_without_profiles_or_corrections(job, archive):
    raw = RunRecord("raw-1", TIME, "body-7", tuple(p.name for p in job.cell.measurement.points),
                    job.raw.T_wobj_tcp, job.raw.trigger_time, job.raw.motion_time, None, None)
    write_run(archive, raw)
    back = read_run(archive, "raw-1")
    assert back.profiles is None and back.corrections is None and back.results == {}
    assert _equal(back.T_wobj_tcp, raw.T_wobj_tcp)
    with pytest.raises(ArchiveError, match="without profiles"):
        back.raw()
    info = list_runs(archive)[0]
    assert (info.run_id, info.status, info.points, info.summary) == ("raw-1", COMPLETE, 42, None)


def test_listing_summarises_eq8_and_orders_by_time(job, archive):
    write_run(archive, _run(job, "late", time="2026-05-02T08:00:00+00:00"))
    write_run(archive, _run(job, "half", time="2026-05-01T10:00:00.5Z"))  # sorts before "...00Z" as text
    write_run(archive, _run(job, "early"))
    infos = list_runs(archive)
    assert [i.run_id for i in infos] == ["early", "half", "late"]
    assert [i.time for i in infos[1:]] == ["2026-05-01T10:00:00.500000Z", "2026-05-02T08:00:00Z"]
    eq8 = job.corrections.eq8
    finite = np.all(np.isfinite(eq8), axis=1)
    t = np.linalg.norm(eq8[finite, :3], axis=1)
    s = infos[0].summary
    assert s["corrected"] == finite.sum()
    assert s["rms_translation"] == pytest.approx(np.sqrt(np.mean(t**2)), rel=1e-12)
    assert s["max_rotation"] == pytest.approx(np.linalg.norm(eq8[finite, 3:], axis=1).max(), rel=1e-12)


def test_many_runs_read_without_profiles_and_one_field_across_runs(job, archive):
    for i in range(5):
        write_run(archive, _run(job, f"r{i}", workobject_id=f"body-{i}"))
    ids = [f"r{i}" for i in (3, 0, 4)]
    runs = read_runs(archive, ids)
    assert [r.run_id for r in runs] == ids and all(r.profiles is None for r in runs)
    assert [r.workobject_id for r in runs] == ["body-3", "body-0", "body-4"]
    eq8 = read_field(archive, "eq8", ids)
    assert eq8.shape == (3, 42, 6) and np.array_equal(eq8[1], job.corrections.eq8, equal_nan=True)


def test_duplicate_run_ids_are_refused_and_the_first_run_is_kept(job, archive):
    write_run(archive, _run(job))
    other = replace(_run(job), workobject_id="another body", T_wobj_tcp=job.raw.T_wobj_tcp + 1.0)
    with pytest.raises(ArchiveError, match=r"runs/r1 exists already; archived data is never overwritten"):
        write_run(archive, other)
    back = read_run(archive, "r1")
    assert back.workobject_id == "body-0001" and _equal(back.T_wobj_tcp, job.raw.T_wobj_tcp)


def test_rewriting_a_training_gives_a_new_id(job, archive):
    record = TrainingRecord.from_cell(job.cell, job.trainings, TIME, None)
    first, second = write_training(archive, record), write_training(archive, record)
    assert (first, second) == ("t0001", "t0002") and training_ids(archive) == ("t0001", "t0002")
    a, b = read_training(archive, first), read_training(archive, second)
    assert all(_equal(x.J, y.J) and _equal(x.S, y.S) for x, y in zip(a.trainings, b.trainings, strict=True))


def test_cells_are_stored_once_per_text_and_one_name_per_archive(archive):
    one = CellRecord("biw", "cells/a.toml", "[cell]\nname = 'biw'\n")
    edited = CellRecord("biw", "cells/a.toml", "[cell]\nname = 'biw'\n# edited\n")
    assert write_cell(archive, one) == write_cell(archive, one) == "c0001"
    assert write_cell(archive, edited) == "c0002"
    assert read_cell(archive, "c0002").sha256 == edited.sha256 != one.sha256
    with pytest.raises(ArchiveError, match="holds cell 'biw'; refusing cell 'other' .one archive per cell"):
        write_cell(archive, CellRecord("other", "x.toml", "x"))


def test_results_added_later_are_write_once(job, archive):
    write_run(archive, _run(job))
    add_result(archive, "r1", "tables", Result({"weld1": np.zeros((10, 6))}, {"robot": "weld1"}))
    with pytest.raises(ArchiveError, match="results/tables exists already"):
        add_result(archive, "r1", "tables", Result({"weld1": np.ones((10, 6))}))
    back = read_run(archive, "r1", profiles=False)
    assert _equal(back.results["tables"].arrays["weld1"], np.zeros((10, 6)))
    assert read_run(archive, "r1", results=False).results == {}


def test_a_corrupt_chunk_of_one_run_fails_that_run_only(job, archive, tmp_path):
    """eq8 is one of the run's packed arrays: a flipped bit in the pack names them all."""
    for run_id in ("r1", "r2"):
        write_run(archive, _run(job, run_id))
    chunk = next(p for p in (tmp_path / "a/runs/r1/pathcorr_pack/c").rglob("*") if p.is_file())
    raw = bytearray(chunk.read_bytes())
    raw[len(raw) // 2] ^= 0x01
    chunk.write_bytes(bytes(raw))
    with pytest.raises(ArchiveError, match=rf"archive {tmp_path / 'a'}: runs/r1: the pack 'pathcorr_pack' "
                                           r"holding arrays .*'eq8'.* is (corrupt|unreadable)"):
        read_run(archive, "r1")
    with pytest.raises(ArchiveError, match="runs/r1: the pack 'pathcorr_pack' holding array 'eq8' is"):
        read_field(archive, "eq8", ["r2", "r1"])
    _assert_runs_equal(read_run(archive, "r2"), _run(job, "r2"))


def test_references_must_exist_and_names_must_be_valid(job, archive):
    with pytest.raises(ArchiveError, match="trainings/t0009 does not exist"):
        write_run(archive, _run(job, training_id="t0009"))
    with pytest.raises(ArchiveError, match="run id 'a/b' is not a valid archive name"):
        write_run(archive, _run(job, "a/b"))
    with pytest.raises(ArchiveError, match="settings is not plain JSON"):
        write_run(archive, _run(job, settings={"gain": np.float64(1.0).tobytes()}))
    with pytest.raises(ArchiveError, match=r"T_wobj_tcp has shape \(42, 4, 4\); expected \(41, 4, 4\)"):
        write_run(archive, replace(_run(job), point_names=("P1",) * 41))
    assert list_runs(archive) == ()
    write_run(archive, _run(job, "r1"))
    with pytest.raises(ArchiveError, match=r"no run 'r2'; 1 runs \(last by name: r1\)"):
        read_run(archive, "r2")


def test_times_are_utc_iso_strings():
    assert utc_time("2026-05-01T12:00:00+00:00") == "2026-05-01T12:00:00Z"
    assert utc_time(datetime(2026, 5, 1, 12, 0, 0, 250000, tzinfo=UTC)) == "2026-05-01T12:00:00.250000Z"
    for bad in ("2026-05-01T12:00:00", "2026-05-01T12:00:00+02:00", "yesterday",
                datetime(2026, 5, 1, tzinfo=timezone(timedelta(hours=1)))):
        with pytest.raises(ArchiveError, match="must be ISO 8601 in UTC"):
            utc_time(bad)


def test_archive_job_links_run_training_and_cell(job, archive):
    text = Path(job.cell.source).read_text(encoding="utf-8")
    cell_id, training_id = archive_job(archive, job, text, TIME, "sim-1", "sim-seed1")
    run = read_run(archive, "sim-1", profiles=False)
    assert (run.cell_id, run.training_id) == (cell_id, training_id)
    assert run.settings == {"source": "simulator", "seed": job.seed, "motion": "flyby"}
    assert read_training(archive, training_id).cell_id == cell_id
    assert read_cell(archive, cell_id).text == text


def test_a_run_without_any_feature_has_an_empty_summary(job, archive):
    c = job.corrections
    lost = replace(c, eq7=np.full_like(c.eq7, np.nan), eq8=np.full_like(c.eq8, np.nan))
    write_run(archive, replace(_run(job), corrections=lost))
    (info,) = list_runs(archive)
    assert info.summary == {"corrected": 0, "rms_translation": None, "max_translation": None,
                            "rms_rotation": None, "max_rotation": None}
    assert np.isnan(read_run(archive, "r1").corrections.eq8).all()
