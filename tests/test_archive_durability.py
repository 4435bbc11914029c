"""A writer killed (SIGKILL) in the middle of a run leaves a readable archive.

The writer is a real process archiving real runs in a loop through a store wrapper that,
at the second of the two chunk writes of run ``run-003`` (its profiles and the pack of its
other arrays; the first one done), signals the test and sleeps; the test then kills it.
Truth: the records the writer was given.
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pathcorr.archive import COMPLETE, INCOMPLETE, RunRecord, list_runs, open_archive, read_run, write_run
from pathcorr.archive.profiles import max_error
from pathcorr.errors import ArchiveError

REPO = Path(__file__).absolute().parents[1]

WRITER = """
import asyncio, pickle, sys
from dataclasses import replace
import zarr.storage
from pathcorr.archive import open_archive, write_run

root, template, ready, paused = sys.argv[1:5]

class PausingStore(zarr.storage.WrapperStore):
    '''Writes through to the wrapped store; at the 2nd chunk write of run `paused`, it waits
    until the first is done, touches the `ready` file and sleeps instead of writing.'''
    started = done = 0

    async def set(self, key, value):
        chunk = key.startswith(f"runs/{paused}/") and "/c/" in key
        if chunk:
            PausingStore.started += 1
            if PausingStore.started == 2:
                while PausingStore.done < 1:
                    await asyncio.sleep(0.01)
                open(ready, "w").close()
                await asyncio.sleep(3600)
        await self._store.set(key, value)
        PausingStore.done += chunk

record = pickle.load(open(template, "rb"))
archive = open_archive(PausingStore(zarr.storage.LocalStore(root)), mode="a")
for i in range(10):
    write_run(archive, replace(record, run_id=f"run-{i:03d}", workobject_id=f"body-{i}"))
"""


@pytest.fixture(scope="module")
def record(default_job) -> RunRecord:
    job = default_job
    return RunRecord.from_raw("template", "2026-05-01T10:00:00Z", "body", job.cell, job.raw, job.corrections)


def _kill_mid_run(tmp_path: Path, record: RunRecord) -> Path:
    root, template, ready = tmp_path / "archive", tmp_path / "run.pickle", tmp_path / "ready"
    template.write_bytes(pickle.dumps(record))
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(root), str(template), str(ready), "run-003"],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120.0
        while not ready.exists():
            if proc.poll() is not None:
                pytest.fail(f"the writer exited early: {proc.stderr.read().decode()[-2000:]}")
            if time.monotonic() > deadline:
                pytest.fail("the writer did not reach the pause within 120 s")
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    return root


def test_a_writer_killed_mid_run_leaves_earlier_runs_intact(tmp_path, record):
    root = _kill_mid_run(tmp_path, record)
    archive = open_archive(root)
    infos = {i.run_id: i for i in list_runs(archive)}
    assert set(infos) == {"run-000", "run-001", "run-002", "run-003"}
    assert [infos[f"run-00{i}"].status for i in range(3)] == [COMPLETE] * 3
    assert infos["run-003"].status == INCOMPLETE and infos["run-003"].summary is not None
    written = [p for p in (root / "runs/run-003").glob("**/c") if any(p.rglob("*"))]
    complete = [p for p in (root / "runs/run-000").glob("**/c") if any(p.rglob("*"))]
    assert len(written) == 1 < len(complete) == 2  # the kill came in the middle of the run's arrays
    for i in range(3):
        run = read_run(archive, f"run-00{i}")
        assert run.workobject_id == f"body-{i}"
        assert max_error(record.profiles, run.profiles) <= record.profile_step / 2 + 1e-12
        assert np.array_equal(run.corrections.eq8, record.corrections.eq8, equal_nan=True)
    with pytest.raises(ArchiveError, match="runs/run-003 is incomplete .its writer did not finish."):
        read_run(archive, "run-003")
    writer = open_archive(root, mode="a")
    with pytest.raises(ArchiveError, match="runs/run-003 exists already"):
        write_run(writer, replace(record, run_id="run-003"))
    write_run(writer, replace(record, run_id="run-004"))
    assert read_run(archive, "run-004").workobject_id == "body"
