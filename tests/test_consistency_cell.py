"""The consistency check on the default cell's simulator: false alarms, mismatches the
world has on purpose (pathcorr.simulation.mismatch), and the cell's on_mismatch actions."""

from dataclasses import replace

import numpy as np
import pytest

from pathcorr.archive.results import outcome_result
from pathcorr.cell.loader import load_cell
from pathcorr.correction.pipeline import section_kinds
from pathcorr.features import extract_batch
from pathcorr.simulation.mismatch import NoisierFeatures
from pathcorr.simulation.montecarlo import monte_carlo
from pathcorr.simulation.sensor_source import SimulatedSensor
from planner.table import APPLIED


@pytest.fixture(scope="module")
def cell():
    return load_cell()


def _noisier(cell, factor, seed=0):
    return lambda sensor: NoisierFeatures(sensor, cell, factor, np.random.default_rng([seed, 5]))


def _consistency(cell, runs, seed=0, **world):
    return monte_carlo(cell, runs, seed=seed, with_bound=False, keep=lambda r, t: r, **world).results


def test_noisier_features_carry_the_factor_in_the_extractor(cell):
    """The extractor (independent of the injection) sees 5x the surface-angle noise."""
    point, kind = 0, section_kinds(cell)[0]
    sensor = SimulatedSensor(cell, 4)
    noisy = NoisierFeatures(sensor, cell, 5.0, np.random.default_rng(1))
    zero = np.zeros(6)
    base = extract_batch(np.stack([sensor.training_profile(point, zero) for _ in range(120)]), kind)
    more = extract_batch(np.stack([noisy.training_profile(point, zero) for _ in range(120)]), kind)
    ratio = np.std(more.values[:, 2]) / np.std(base.values[:, 2])
    assert 4.0 < ratio < 6.0
    assert more.ok.all() and np.allclose(np.mean(more.values[:, :2], axis=0),
                                         np.mean(base.values[:, :2], axis=0), atol=1e-5)


def test_default_cell_runs_fit_their_noise_model(cell):
    results = _consistency(cell, 6, seed=3)
    for r in results:
        c = r.consistency
        assert not c.flagged, c.message
        assert c.action == "none" and c.message.startswith("consistent")
        assert c.dof == int(r.estimate.problem.measured.sum()) - sum(
            int(r.estimate.problem.measured[i].sum()) for i in np.flatnonzero(r.estimate.outlier))
        assert {k.kind for k in c.per_kind} == {"step", "lap", "fillet"}
    assert 0.8 < np.mean([r.consistency.scale for r in results]) < 1.2


def test_gross_outliers_do_not_fail_a_good_run(cell):
    mc = monte_carlo(cell, 4, seed=6, with_bound=False, keep=lambda r, t: r.consistency,
                     outliers=0.1, fail=0.05)
    for c, injected, flagged in zip(mc.results, mc.injected_outliers, mc.flagged, strict=True):
        assert not c.flagged, c.message
        assert c.outliers == flagged.sum() >= injected.sum() - 1


def test_on_mismatch_flag_inflate_refuse(cell):
    """One grossly inconsistent world, the same run under each setting: 40x the characterised
    feature noise (the feature noise is a small part of each point's noise, so 20x gave a
    residual scale of 1.21-1.30, at the threshold, once the characterisation extracted with
    the cell's camera position; docs/estimation.md, "Consistency")."""
    runs = {}
    for action in ("flag", "inflate", "refuse"):
        c = replace(cell, estimation=replace(cell.estimation, on_mismatch=action))
        runs[action] = _consistency(c, 1, seed=2, wrap=_noisier(cell, 40.0))[0]
    flag, inflate, refuse = runs["flag"], runs["inflate"], runs["refuse"]
    assert flag.consistency.flagged and flag.consistency.action == "flag"
    # the training (40x its angle noise) and the run's own residuals both say so
    assert flag.consistency.message.startswith("training mismatch:")
    assert "residual scale" in flag.consistency.message
    scale = flag.consistency.scale
    assert scale > 1.2 and inflate.consistency.scale == pytest.approx(scale)
    np.testing.assert_allclose(inflate.estimate.corrections, flag.estimate.corrections)
    assert flag.consistency.inflation >= scale**2
    factor = flag.consistency.inflation
    np.testing.assert_allclose(inflate.estimate.cov, factor * flag.estimate.cov, rtol=1e-9)
    assert inflate.consistency.action == "inflate" and "inflated" in inflate.consistency.line()
    for p, t in inflate.tables.items():  # the planner's 1-sigma grows with the covariance:
        before = flag.tables[p].rows  # or the row leaves the robot's tolerance
        for mine, old in zip(t.rows, before, strict=True):
            assert mine.sigma >= old.sigma - 1e-12 if mine.status in APPLIED else True
        assert sum(r.status in APPLIED for r in t.rows) <= sum(r.status in APPLIED for r in before)
    archived = outcome_result(refuse.estimate, refuse.tables, consistency=refuse.consistency)
    attrs = archived.attrs["consistency"]
    assert attrs["flagged"] is True and attrs["action"] == "refuse"
    assert attrs["message"].startswith("training mismatch")
    assert set(attrs["per_kind"]) == {"step", "lap", "fillet"}
    assert refuse.consistency.action == "refuse"
    rows = [r for t in refuse.tables.values() for r in t.rows]
    assert rows and all(r.status == "rejected" and not r.correction.any() for r in rows)


@pytest.mark.slow
def test_flag_rates_over_200_runs(cell):
    """Acceptance (issue 15, item 5): at most 2 % false alarms, at least 99 % of the runs flagged
    under 5x feature noise. The run's own residuals see it in about half the runs (the step
    kind; one run's data cannot tell more, docs/estimation.md); its training's angle residuals
    (pathcorr/correction/training_check.py) see it, and a flagged training flags every run."""
    nominal = [r.consistency for r in _consistency(cell, 200)]
    assert np.mean([c.flagged for c in nominal]) <= 0.02
    noisy = [r.consistency for r in _consistency(cell, 200, wrap=_noisier(cell, 5.0))]
    assert np.mean([c.flagged for c in noisy]) >= 0.99
    assert all(c.training_scale > 3.0 for c in noisy) and all(c.training_scale < 1.3 for c in nominal)
    own = [c for c in noisy if "residual scale" in c.message]  # the run's own check as before
    assert len(own) >= 0.3 * len(noisy)
    step = [k.scale for c in noisy for k in c.per_kind if k.kind == "step"]
    assert np.mean(step) > 1.2
