"""Issue 18 acceptance on the default line (slow Monte-Carlo).

At each downstream station, with its <= 6 re-finds: the applied error (3-D, the station's
robots' own errors included, against the simulator's truth) is within 15 % of a full
re-measurement at that station and at least 3x better than carrying the corrections
unchanged; observed / predicted 1-sigma in [0.85, 1.15] per station and program.
Measured (seed 11, 40 work objects, 2026-12-17; vs full, carry / re-find, observed / predicted):
respot/weld +4.4 %, 5.3x, 0.94; sealing/clean -3.0 %, 7.3x, 0.99; sealing/inspect +9.0 %,
7.7x, 1.06 (docs/lines.md; ``pathcorr study line`` sweeps the number of re-finds).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pathcorr.line.loader import load_line
from pathcorr.simulation.line_job import LineJob, pooled

RUNS = 40


@pytest.fixture(scope="module")
def line_runs():
    job = LineJob(load_line(), seed=11)
    return job, [job.run() for _ in range(RUNS)]


@pytest.mark.slow
def test_refinds_match_a_full_remeasurement_and_beat_carrying(line_runs):
    job, runs = line_runs
    for st in job.line.downstream:
        assert len(st.refinds) <= 6
        for prog in st.programs:
            refind, predicted, rows = pooled(runs, st.name, prog, "refind")
            full = pooled(runs, st.name, prog, "full")[0]
            carry = pooled(runs, st.name, prog, "carry")[0]
            assert rows > 10 * RUNS or rows > 300, (st.name, prog, rows)
            assert refind <= 1.15 * full, (st.name, prog, refind, full)
            assert carry >= 3.0 * refind, (st.name, prog, refind, carry)
            assert 0.85 <= refind / predicted <= 1.15, (st.name, prog, refind, predicted)


@pytest.mark.slow
def test_failed_refinds_stay_honest():
    """15 % of the re-finds fail: each is flagged, the station solves without it and its
    predicted 1-sigma still covers the applied errors."""
    line = load_line()
    line = replace(line, simulation=replace(line.simulation, refind_fail=0.15))
    job = LineJob(line, seed=12)
    runs = [job.run(full=False) for _ in range(20)]
    failed = 0
    for run in runs:
        for st in run.stations:
            nan = ~np.isfinite(st.refinds[:, 0])
            failed += int(nan.sum())
            assert [s == "failed" for s in st.estimate.status] == nan.tolist()
    assert failed > 0
    for st in line.downstream:
        for prog in st.programs:
            refind, predicted, rows = pooled(runs, st.name, prog, "refind")
            assert rows > 0 and refind / predicted <= 1.15, (st.name, prog, refind, predicted)
