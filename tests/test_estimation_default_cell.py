"""The joint estimate on the default cell, Monte-Carlo against the simulator's truth."""

import numpy as np
import pytest

from pathcorr.cell.loader import load_cell
from pathcorr.simulation.montecarlo import MonteCarlo, monte_carlo

pytestmark = pytest.mark.slow
rms, rms_var = MonteCarlo.rms, MonteCarlo.rms_of_variance


@pytest.fixture(scope="module")
def cell():
    return load_cell()


@pytest.fixture(scope="module")
def mc(cell):
    return monte_carlo(cell, runs=200, seed=7)


def test_joint_estimate_reaches_the_bound(mc):
    assert rms(mc.joint) <= 1.1 * rms_var(mc.bound)


def test_predicted_sigma_is_calibrated(mc):
    assert rms_var(mc.predicted) == pytest.approx(rms(mc.joint), rel=0.15)


def test_joint_is_not_worse_than_eq8_and_the_bound_says_how_much_better_it_can_be(mc):
    eq8 = rms(mc.eq8)
    assert rms(mc.joint) <= 1.02 * eq8
    # On the default cell the per-point noise (~0.05 mm, the measuring robot's repeatability
    # twice) is far below the production deviations (0.4 mm; neighbours 60 mm apart with a
    # 100 mm correlation length): the priors carry little information, and NO estimator can
    # be 25 % below eq. 8 there. The Bayesian Cramer-Rao bound states it; the estimator
    # reaches the bound (above). See docs/estimation.md, "What the default cell allows".
    assert rms_var(mc.bound) > 0.75 * eq8


@pytest.fixture(scope="module")
def mc_failed(cell):
    return monte_carlo(cell, runs=60, seed=8, fail=0.1)


def test_failed_points_still_get_a_correction_at_their_bound(mc_failed):
    failed = mc_failed.injected_failed
    assert failed.sum() == 60 * round(0.1 * 42)
    assert np.all(np.isfinite(mc_failed.joint))
    assert np.all(np.isnan(mc_failed.eq8[failed][:, 1]))
    # The estimator reaches the bound at the failed points too ...
    assert rms(mc_failed.joint, failed) <= 1.15 * rms_var(mc_failed.bound, failed)
    # ... and that bound, an OU bridge over 60 mm gaps of a 0.4 mm / 100 mm field, is several
    # times the neighbours' error: "within 2x the neighbours'" is beyond physics here.
    neighbours = np.zeros_like(failed)
    neighbours[:, 1:] |= failed[:, :-1]
    neighbours[:, :-1] |= failed[:, 1:]
    neighbours &= ~failed
    assert rms_var(mc_failed.bound, failed) > 2.0 * rms_var(mc_failed.bound, neighbours)


def test_gross_outliers_are_flagged_and_do_not_drag_the_others(cell, mc):
    out = monte_carlo(cell, runs=60, seed=7, outliers=0.05)
    hit = out.injected_outliers
    assert out.flagged[hit].mean() >= 0.95
    assert out.flagged[~hit].mean() <= 0.02
    clean_rms = rms(mc.joint[:60])
    assert rms(out.joint, ~hit) < 1.2 * clean_rms
