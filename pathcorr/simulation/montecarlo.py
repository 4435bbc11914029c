"""Monte-Carlo runs of a cell on the simulator: train once, measure many work objects.

One station is trained once (set-up); then every run is a new work object (placement and
production deviations drawn from the cell's tolerances) measured by the same robots.
Per run and point it keeps the errors of the paper's eq. 7 and eq. 8, of the joint
estimate, the joint estimate's predicted variance and the Bayesian Cramer-Rao bound, all
in the trained DOFs of each point's training frame. Seeded: same seed, same numbers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from estimation import bound
from pathcorr.cell.model import Cell
from pathcorr.correction.pipeline import RunResult, estimation_problem
from pathcorr.geometry import dof_indices
from pathcorr.simulation.controller import measure, train_station
from pathcorr.simulation.runs import RunTruth, run_truth
from pathcorr.simulation.sensor_source import SimulatedSensor
from pathcorr.simulation.truth import draw_truth
from pathcorr.stats import rms


def to_training(cell: Cell, c_wobj: np.ndarray) -> np.ndarray:
    """Corrections (N, 6) in wobj axes -> training frames, untrained DOFs zeroed."""
    out = np.zeros_like(c_wobj)
    for i, p in enumerate(cell.measurement.points):
        R = p.R_wobj_train
        full = np.concatenate([R.T @ c_wobj[i, :3], R.T @ c_wobj[i, 3:]])
        idx = dof_indices(p.dofs)
        out[i, idx] = full[idx]
    return out


def trained_variance(cell: Cell, cov_wobj: np.ndarray) -> np.ndarray:
    """Variance (N,) summed over each point's trained translations, training frame."""
    out = np.zeros(len(cov_wobj))
    for i, p in enumerate(cell.measurement.points):
        C = p.R_wobj_train.T @ cov_wobj[i, :3, :3] @ p.R_wobj_train
        out[i] = sum(C[k, k] for k in dof_indices(p.dofs) if k < 3)
    return out


class CorruptedSensor:
    """A sensor source whose run profiles fail or go wrong at random points (tests, studies).

    Per run, a fraction ``fail`` of the points lose their profile (all NaN: feature not
    found) and a fraction ``outliers`` see their profile shifted by 2-5 mm across the laser
    line (a wrong edge: a gross outlier). ``last_failed`` / ``last_outliers`` (N,) say which.
    """

    def __init__(self, sensor: SimulatedSensor, rng: np.random.Generator, fail: float = 0.0,
                 outliers: float = 0.0) -> None:
        self.sensor, self.rng, self.fail, self.outliers = sensor, rng, fail, outliers
        self.last_failed = self.last_outliers = np.zeros(0, dtype=bool)

    def training_profile(self, point: int, offset: np.ndarray) -> np.ndarray:
        return self.sensor.training_profile(point, offset)

    def run_profiles(self, triggers: np.ndarray) -> np.ndarray:
        profiles = self.sensor.run_profiles(triggers).copy()
        n = len(profiles)
        order = self.rng.permutation(n)
        n_fail, n_out = int(round(self.fail * n)), int(round(self.outliers * n))
        self.last_failed = np.isin(np.arange(n), order[:n_fail])
        self.last_outliers = np.isin(np.arange(n), order[n_fail:n_fail + n_out])
        profiles[self.last_failed] = np.nan
        shift = self.rng.uniform(2e-3, 5e-3, n) * self.rng.choice([-1.0, 1.0], n)
        profiles[self.last_outliers, :, 0] += shift[self.last_outliers, None]
        return profiles


@dataclass(frozen=True)
class MonteCarlo:
    """Errors (runs, N, 6) in the trained DOFs and variances (runs, N) over many runs.

    ``eq7``, ``eq8``, ``joint``: estimate minus truth; ``predicted``: the joint estimate's
    own variance; ``bound``: the Bayesian Cramer-Rao bound's variance (linear-Gaussian);
    ``failed`` (runs, N): points whose feature was not found; ``injected_failed`` and
    ``injected_outliers`` (runs, N): the points the corruption hit; ``flagged`` (runs, N):
    the joint estimate's outlier flags; ``results`` keeps what ``keep`` returned per run.
    """

    eq7: np.ndarray
    eq8: np.ndarray
    joint: np.ndarray
    predicted: np.ndarray
    bound: np.ndarray
    failed: np.ndarray
    injected_failed: np.ndarray
    injected_outliers: np.ndarray
    flagged: np.ndarray
    results: list

    @staticmethod
    def rms(error: np.ndarray, where: np.ndarray | None = None) -> float:
        """RMS translation error (m) over runs and points (per point the norm over DOFs)."""
        norm = np.linalg.norm(error[..., :3], axis=-1)
        return rms(norm if where is None else norm[where])

    @staticmethod
    def rms_of_variance(variance: np.ndarray, where: np.ndarray | None = None) -> float:
        """Predicted RMS (m) from variances (runs, N)."""
        v = variance if where is None else variance[where]
        return float(np.sqrt(np.mean(v)))


def monte_carlo(
    cell: Cell,
    runs: int,
    seed: int = 0,
    mode: str = "flyby",
    with_bound: bool = True,
    keep: Callable[[RunResult, RunTruth], object] | None = None,
    progress: Callable[[int], None] | None = None,
    fail: float = 0.0,
    outliers: float = 0.0,
    keep_truth: bool = False,
    wrap: Callable[[SimulatedSensor], object] | None = None,
    run_world: Cell | None = None,
) -> MonteCarlo:
    """``runs`` measurement runs of new work objects after one training; see :class:`MonteCarlo`.

    ``fail`` and ``outliers`` corrupt that fraction of each run's profiles
    (:class:`CorruptedSensor`). ``keep(result, run_truth)`` is called per run, with the
    world's :class:`pathcorr.simulation.truth.Truth` as a third argument if ``keep_truth``.
    The station always models ``cell``; the world can differ from it on purpose
    (:mod:`pathcorr.simulation.mismatch`): ``wrap(sensor)`` is the sensor source of the
    training and the runs (e.g. noisier features), ``run_world`` the cell the simulated world
    follows after the training (e.g. a moved measurement-robot TCP).
    """
    sensor = SimulatedSensor(cell, seed, mode=mode)
    source = sensor if wrap is None else wrap(sensor)
    station = train_station(cell, source)
    if run_world is not None:
        sensor.cell = run_world
    corrupted = CorruptedSensor(source, np.random.default_rng([seed, 99]), fail, outliers)
    station.sensor = corrupted
    eq7, eq8, joint, pred, bnd, failed, results = [], [], [], [], [], [], []
    inj_fail, inj_out, flagged = [], [], []
    for r in range(runs):
        if r:
            sensor.truth = draw_truth(sensor.cell, sensor.rng, robots=sensor.truth.robots)
        result = measure(station, sensor, f"wo-{r}")
        truth = run_truth(cell, sensor.truth)
        c = result.corrections
        eq7.append(c.eq7 - truth.trained)
        eq8.append(c.eq8 - truth.trained)
        joint.append(to_training(cell, result.estimate.corrections) - truth.trained)
        pred.append(trained_variance(cell, result.estimate.cov))
        if with_bound:
            _, cov = station.correction_models()
            bnd.append(trained_variance(cell, bound(estimation_problem(cell, c, cov))))
        failed.append(~c.features.ok)
        inj_fail.append(corrupted.last_failed)
        inj_out.append(corrupted.last_outliers)
        flagged.append(result.estimate.outlier)
        if keep is not None:
            results.append(keep(result, truth, sensor.truth) if keep_truth else keep(result, truth))
        if progress is not None:
            progress(r)
    n = len(cell.measurement.points)
    bnd_array = np.array(bnd) if with_bound else np.full((runs, n), np.nan)
    return MonteCarlo(np.array(eq7), np.array(eq8), np.array(joint), np.array(pred), bnd_array,
                      np.array(failed), np.array(inj_fail), np.array(inj_out), np.array(flagged),
                      results)


