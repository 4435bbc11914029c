"""Issue 15 acceptance: honest 1-sigmas on cells nobody tuned the code to (slow Monte-Carlo).

Per shipped cell (cells/*.toml) one training and RUNS work objects; per generated cell
(:mod:`pathcorr.simulation.random_cell`, seeds 0..19) GEN_RUNS work objects
(:func:`pathcorr.simulation.calibration.calibrate`). Bounds: pooled observed / predicted RMS
of the joint estimate at the correction points in [0.85, 1.15], per feature kind in
[0.8, 1.25]; per application program the applied 3-D error against its predicted 3-D
1-sigma in [0.8, 1.25]; at most 1 % of applied rows beyond 3 sigma.

Sampling error: within a run the points' errors share the work-object pose error and the
correlated production deviations, so a run carries a few independent samples, not N. With
12 runs of 40-150 points the pooled ratio's relative standard error is about 5 % (n_eff
~ 100-200, 1 / sqrt(2 n_eff)); per feature kind and per program (application robots drawn
anew per run, 12 robot draws) about 8-10 %, so the [0.8, 1.25] bounds are 2-3 standard
errors. A generated cell has 4 runs only (~10 % on its pooled ratio); its bounds are
asserted per cell and the median over the 20 cells is printed. Timing: the 24 Monte-Carlos
took 2.5 CPU-minutes (10 minutes wall on the shared machine at load 10), the CLI runs ~1.
Bounds that today's code misses are strict xfails naming the measured figure
(python -m studies.anycell --runs 12 --generated 20 --generated-runs 4 gives them).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from pathcorr.cell.loader import load_cell
from pathcorr.cli import main as cli_main
from pathcorr.simulation.calibration import CellCalibration, calibrate
from pathcorr.simulation.random_cell import random_cell
from studies.anycell import CELLS_DIR, ROBOT_DRAWS, SHIPPED

pytestmark = pytest.mark.slow
RUNS, GENERATED, GEN_RUNS, SEED = 12, 20, 4, 20261217
CRITERIA = ("joint", "kinds", "programs", "flagged", "beyond", "training")
XFAIL: dict[tuple[str, str], str] = {
    ("frame-rail-kr210", "joint"): "measured 2026-12-18: joint obs/pred 1.49 (1.354 mm observed, 0.908 mm "
                                   "predicted); two of twelve work objects lose ~100 points out of the view "
                                   "(cell check warns; the pre-locating design, also over the robot "
                                   "interface now, gives 1.19, docs/cells.md)",
    ("frame-rail-kr210", "kinds"): "measured: step 1.64 (the lost stretches' fill)",
    ("generated", "joint"): "measured 2026-12-18: 7 of 20 cells outside [0.85, 1.15]: random 4 1.17, 5 1.20, "
                            "6 1.21, 17 1.22, 18 1.16 (measured points' noise underestimated ~15-20 %), "
                            "10 0.75 and 14 0.85 (one V-groove fill of 0.9 mm predicted sigma dominates "
                            "the pooled RMS)",
    ("generated", "kinds"): "measured: random 10 vgroove 0.61, 14 vgroove 0.58 (fills), 13 fillet 1.38",
    ("generated", "programs"): "measured over 4 runs x 4 robots: random 7 seal2 1.32, 8 weld1 1.28",
    ("generated", "flagged"): "measured: random 15 weld1 0.56 (144 flagged rows: over-predicted)",
    ("generated", "beyond"): "measured: random 7 1.42 % of applied rows beyond 3 sigma",
}
"""(cell, criterion) -> the measured figure of a bound today's code misses (strict xfail)."""


@functools.cache
def shipped(name: str) -> CellCalibration:
    return calibrate(load_cell(CELLS_DIR / f"{name}.toml"), RUNS, seed=SEED, robot_draws=ROBOT_DRAWS)


@functools.cache
def generated() -> tuple[CellCalibration, ...]:
    return tuple(calibrate(random_cell(np.random.default_rng([SEED, k])), GEN_RUNS, seed=SEED + k,
                           robot_draws=ROBOT_DRAWS)
                 for k in range(GENERATED))


def misses(c: CellCalibration, criterion: str) -> list[str]:
    """What of ``criterion`` cell ``c`` misses, as readable figures (empty: within bounds)."""
    if c.runs == 0:
        return [f"{c.cell}: no run completed: {c.failures[:1]}"]
    if criterion == "joint":
        return [] if 0.85 <= c.ratio <= 1.15 else [f"{c.cell}: joint obs/pred {c.ratio:.2f}"]
    if criterion == "kinds":
        return [f"{c.cell}: {k} obs/pred {v:.2f}" for k, v in c.per_kind.items() if not 0.8 <= v <= 1.25]
    if criterion == "programs":
        return [f"{c.cell}: {p.program} applied obs/pred {p.ratio:.2f} ({p.rows} rows)"
                for p in c.programs if p.rows and not 0.8 <= p.ratio <= 1.25]
    if criterion == "flagged":  # rows withheld for their sigma, applied as if ok: that sigma is a claim too
        return [f"{c.cell}: {p.program} flagged rows obs/pred {p.flagged_ratio:.2f} ({p.flagged_rows} rows)"
                for p in c.programs if p.flagged_rows and not 0.8 <= p.flagged_ratio <= 1.25]
    if criterion == "training":  # the modelled world: a flagged training would be a false alarm
        return [f"{c.cell}: training flagged (scale {c.training_scale:.2f})"] if c.training_flagged else []
    return [] if not c.beyond > 0.01 else [f"{c.cell}: {100 * c.beyond:.2f} % of applied rows beyond 3 sigma"]


def _case(cell: str, criterion: str):
    reason = XFAIL.get((cell, criterion))
    marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
    return pytest.param(cell, criterion, marks=marks, id=f"{cell}-{criterion}")


@pytest.mark.parametrize(("cell", "criterion"), [_case(c, k) for c in SHIPPED for k in CRITERIA])
def test_shipped_cell_predicts_its_errors(cell, criterion):
    c = shipped(cell)
    assert not misses(c, criterion), misses(c, criterion)


@pytest.mark.parametrize(("cell", "criterion"), [_case("generated", k) for k in CRITERIA])
def test_generated_cells_predict_their_errors(cell, criterion):
    cells = generated()
    ratios = [c.ratio for c in cells if c.runs]
    print(f"generated: pooled joint obs/pred median {np.median(ratios):.2f}, "
          f"range {min(ratios):.2f}..{max(ratios):.2f}")
    bad = [m for c in cells for m in misses(c, criterion)]
    assert not bad, bad


@pytest.mark.parametrize("cell", SHIPPED)
@pytest.mark.parametrize("seed", [1, 2])
def test_pathcorr_run_exits_0_and_names_failed_points(cell, seed, capsys):
    code = cli_main(["run", "--cell", str(CELLS_DIR / f"{cell}.toml"), "--no-archive", "--seed", str(seed)])
    out = capsys.readouterr()
    # 0: the shipped cells' limits admit their tolerances (planner.limit_span); a stop (exit 4)
    # on an ordinary body would be a limit tighter than the placement, as the default cell had
    assert code == 0, (code, out.err)
    assert "joint estimate (GTSAM)" in out.out
