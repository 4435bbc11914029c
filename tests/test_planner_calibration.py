"""Predicted per-robot error against the Monte-Carlo error of the applied corrections.

The applied error is the simulator's: the application robot moves, with its own true
kinematics and repeatability, to its nominal point corrected by its table; the error is
where its TCP truly lands minus where the point truly is. The prediction is the planner's:
the estimate's covariance at the point plus the robot's accuracy prior.
"""

import numpy as np
import pytest

from pathcorr.cell.loader import load_cell
from pathcorr.simulation.apply import applied_errors
from pathcorr.simulation.montecarlo import monte_carlo
from planner.distribute import plan_cell, point_estimates

pytestmark = pytest.mark.slow


def test_predicted_sigma_matches_the_applied_error_per_robot():
    cell = load_cell()
    plan = plan_cell(cell)
    rng = np.random.default_rng(5)

    def keep(result, truth_run, sensor_truth):
        errors = applied_errors(cell, sensor_truth, truth_run.applications, result.tables, rng)
        predicted = {}
        for p in plan.programs:
            _, cov = point_estimates(p, result.estimate)
            predicted[p.program.name] = np.trace(cov[:, :3, :3], axis1=1, axis2=2) + 3 * p.accuracy**2
        return errors, predicted

    mc = monte_carlo(cell, runs=60, seed=21, with_bound=False, keep=keep, keep_truth=True)
    for program in cell.applications:
        err = np.concatenate([r[0][program.name] for r in mc.results])
        var = np.concatenate([r[1][program.name] for r in mc.results])
        applied = np.all(np.isfinite(err), axis=1)
        assert applied.mean() > 0.9, f"{program.name}: most rows must be applied"
        observed = np.sqrt(np.mean(np.sum(err[applied] ** 2, axis=1)))
        predicted = np.sqrt(np.mean(var[applied]))
        print(f"{program.name}: predicted {predicted * 1e3:.3f} mm, observed {observed * 1e3:.3f} mm")
        assert predicted == pytest.approx(observed, rel=0.2), program.name
