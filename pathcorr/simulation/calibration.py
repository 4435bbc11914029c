"""Any-cell calibration: is each correction's predicted 1-sigma honest on this cell?

For one cell, one training and ``runs`` new work objects (placement and production drawn
from the cell's tolerances, as :func:`pathcorr.simulation.montecarlo.monte_carlo` does),
:func:`calibrate` measures against the simulator's truth:

* the joint estimate at the correction points: pooled observed RMS error over the trained
  translations (training frame) divided by the RMS of its predicted 1-sigma, overall and
  per feature kind (1.0 = honest, above 1 = overconfident);
* per application program: the applied 3-D error (the robot moves with its true
  kinematics and repeatability to its corrected point; :mod:`pathcorr.simulation.apply`)
  against the planner's predicted 3-D 1-sigma (estimate covariance at the path point plus
  the robot's accuracy prior, :mod:`planner.distribute`), and the fraction of applied rows
  beyond "3 sigma": squared Mahalanobis distance above the chi-square(3) quantile of the
  1-D 3-sigma probability, 14.16 (a calibrated Gaussian gives 0.27 %);
* per application program also the rows the robot was *not* given because their 1-sigma
  exceeds its process tolerance (``flagged``): their sigma is a claim too, so they are applied
  as if ok (the estimate at the path point, the same robot simulation) and scored apart
  (``flagged_ratio``); without this a program whose every row is flagged would never test its
  prediction;
* per-point failures (feature not found, training flags) and whole-run failures (the
  exception), each named: a failing run costs that run only.

The application robots are drawn anew in every run (the measurement robot stays: it is the
trained one): their accuracy prior is a statement about robots of that class, so the
comparison is over an ensemble of robots, not one robot's fixed error field.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pathcorr.cell.model import Cell
from pathcorr.simulation.apply import applied_errors
from pathcorr.simulation.controller import measure, measure_located, train_station
from pathcorr.simulation.montecarlo import to_training, trained_variance
from pathcorr.simulation.runs import run_truth
from pathcorr.simulation.sensor_source import SimulatedSensor
from pathcorr.simulation.truth import draw_robots, draw_truth
from planner.distribute import plan_cell, point_estimates

CHI2_3_THREE_SIGMA = 14.156
"""chi-square(3) quantile at 0.9973, the probability within 3 sigma in 1-D."""


@dataclass(frozen=True)
class ProgramCalibration:
    """Applied 3-D error against the predicted 3-D 1-sigma of one application program.

    ``ratio``: RMS observed / RMS predicted (m / m) over the applied rows of all runs;
    ``beyond``: fraction of applied rows beyond 3 sigma; ``rows``: applied rows;
    ``skipped``: rows not applied (rejected, flagged, held), all runs; ``flagged_ratio`` the
    same ratio over the ``flagged_rows`` flagged rows applied as if ok (NaN: none).
    """

    program: str
    observed_rms: float
    predicted_rms: float
    ratio: float
    beyond: float
    rows: int
    skipped: int
    flagged_ratio: float = float("nan")
    flagged_rows: int = 0


@dataclass(frozen=True)
class CellCalibration:
    """The acceptance statistics of one cell (see the module doc); lengths in m.

    ``per_kind`` maps feature kinds to their observed / predicted ratio; ``failures`` holds
    one line per failed point or run (``run r: point P: reason``); ``beyond`` pools the
    applied rows of every program; ``runs`` counts the runs that completed;
    ``training_scale`` and ``training_flagged`` are the training's own consistency check
    (:mod:`pathcorr.correction.training_check`; the world is the modelled one, so a flag is a
    false alarm).
    """

    cell: str
    runs: int
    points: int
    observed_rms: float
    predicted_rms: float
    ratio: float
    per_kind: dict[str, float]
    programs: tuple[ProgramCalibration, ...]
    beyond: float
    failures: tuple[str, ...]
    training_scale: float = float("nan")
    training_flagged: bool = False
    z_rms: float = float("nan")
    """``sqrt(mean(error^2 / variance))`` over the points: 1 when every sigma is honest, and,
    unlike the pooled ratio, not ruled by a few points of large predicted sigma (fills)."""


def _ratio(sq_error: np.ndarray, variance: np.ndarray) -> tuple[float, float, float]:
    ok = np.isfinite(sq_error) & np.isfinite(variance)
    if not np.any(ok):
        return float("nan"), float("nan"), float("nan")
    obs, pred = float(np.sqrt(np.mean(sq_error[ok]))), float(np.sqrt(np.mean(variance[ok])))
    return obs, pred, obs / pred if pred > 0 else float("inf")


def _program_rows(plan, estimate, err: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared 3-D error and predicted 3-D variance (M,) and squared Mahalanobis distance (M,)."""
    _, cov = point_estimates(plan, estimate)
    R = plan.R_frame_wobj
    C = np.einsum("ji,njk,kl->nil", R, cov[:, :3, :3], R) + plan.accuracy**2 * np.eye(3)
    applied = np.all(np.isfinite(err), axis=1)
    d2 = np.full(len(err), np.nan)
    if np.any(applied):
        e = err[applied]
        d2[applied] = np.einsum("ni,ni->n", e, np.linalg.solve(C[applied], e[..., None])[..., 0])
    return np.stack([np.sum(err**2, axis=1), np.trace(C, axis1=1, axis2=2), d2], axis=1), applied


def _flagged_as_ok(plan, estimate, tables: dict) -> dict:
    """``tables`` with only their flagged rows, replaced by the estimate at the path point,
    status ok (what the robot would have got had its tolerance been wide enough); every other
    row rejected, so that applying the table costs the flagged rows alone."""
    out = {}
    for p in plan.programs:
        table = tables[p.program.name]
        mean, _ = point_estimates(p, estimate)
        out[p.program.name] = replace(table, rows=tuple(
            replace(row, status="ok" if row.status == "flagged" else "rejected",
                    correction=mean[i] if row.status == "flagged" else row.correction)
            for i, row in enumerate(table.rows)))
    return out


def calibrate(cell: Cell, runs: int, seed: int = 0, located: bool = False,
              robot_draws: int = 1) -> CellCalibration:
    """Train ``cell`` once, run ``runs`` work objects, and score the predicted sigmas.

    ``located``: each work object is measured by the pre-locating design
    (:func:`pathcorr.simulation.controller.measure_located`: a first run finds the pose, the
    scored run measures at the located poses). ``robot_draws``: each run's tables are applied
    by that many application robots of their class (the run's own and independent draws; the
    measuring robot stays): one robot's error field is correlated along its whole path, so
    with few runs the programs' ratios are dominated by a few robots (random cell 9, seal2:
    1.44 over 4 runs, 1.16 over 16, 1.18 over 4 runs of 4 robots each)."""
    failures: list[str] = []
    n = len(cell.measurement.points)
    try:
        sensor = SimulatedSensor(cell, seed)
        station = train_station(cell, sensor)
        plan = plan_cell(cell)
    except Exception as exc:  # noqa: BLE001 - the harness reports every failure, by kind
        return CellCalibration(cell.name, 0, n, *(float("nan"),) * 3, {}, (), float("nan"),
                               (f"training: {type(exc).__name__}: {exc}",))
    training = station.training_check()
    for i, t in enumerate(station.trainings):
        if t is None or t.is_ill_posed:
            why = "not trained" if t is None else "ill-posed " + ",".join(t.unobservable)
            failures.append(f"training: point {cell.measurement.points[i].name}: {why}")
    rng = np.random.default_rng([seed, 17])
    meas_robot = cell.sensor.robot
    sq, var, kinds = [], [], []
    rows: dict[str, list[np.ndarray]] = {p.name: [] for p in cell.applications}
    flagged: dict[str, list[np.ndarray]] = {p.name: [] for p in cell.applications}
    skipped = dict.fromkeys(rows, 0)
    done = 0
    point_kind = [cell.workobject.feature(p.feature).section.kind for p in cell.measurement.points]
    for r in range(runs):
        try:
            if r:
                robots = draw_robots(cell, rng)
                robots[meas_robot] = sensor.truth.robots[meas_robot]
                sensor.truth = draw_truth(cell, sensor.rng, robots=robots)
            result = (measure_located if located else measure)(station, sensor, f"wo-{r}")
            truth = run_truth(cell, sensor.truth)
            joint = to_training(cell, result.estimate.corrections) - truth.trained
            sq.append(np.sum(joint[:, :3] ** 2, axis=1))
            var.append(trained_variance(cell, result.estimate.cov))
            kinds.extend(point_kind)
            features = result.corrections.features
            for i in np.flatnonzero(~features.ok):
                name = cell.measurement.points[i].name
                failures.append(f"run {r}: point {name}: no feature ({features.reason[i]})")
            as_ok = _flagged_as_ok(plan, result.estimate, result.tables)
            for d in range(robot_draws):
                world, draw_rng = sensor.truth, rng
                if d:  # other robots of the class apply the same tables in the same world
                    draw_rng = np.random.default_rng([seed, 31, r, d])
                    robots = draw_robots(cell, draw_rng)
                    robots[meas_robot] = sensor.truth.robots[meas_robot]
                    world = replace(sensor.truth, robots=robots)
                errors = applied_errors(cell, world, truth.applications, result.tables, draw_rng)
                as_if = applied_errors(cell, world, truth.applications, as_ok,
                                       np.random.default_rng([seed, 29, r, d]))
                for p in plan.programs:
                    name = p.program.name
                    stats, applied = _program_rows(p, result.estimate, errors[name])
                    rows[name].append(stats[applied])
                    skipped[name] += int(np.sum(~applied))
                    was = np.array([row.status == "flagged" for row in result.tables[name].rows], dtype=bool)
                    stats, applied = _program_rows(p, result.estimate, as_if[name])
                    flagged[name].append(stats[applied & was])
            done += 1
        except Exception as exc:  # noqa: BLE001 - one run's failure costs that run only
            failures.append(f"run {r}: {type(exc).__name__}: {exc}")
    sq_all = np.concatenate(sq) if sq else np.zeros(0)
    var_all = np.concatenate(var) if var else np.zeros(0)
    kinds_all = np.array(kinds)
    obs, pred, ratio = _ratio(sq_all, var_all)
    fine = np.isfinite(sq_all) & np.isfinite(var_all) & (var_all > 0)
    z_rms = float(np.sqrt(np.mean(sq_all[fine] / var_all[fine]))) if np.any(fine) else float("nan")
    per_kind = {k: _ratio(sq_all[kinds_all == k], var_all[kinds_all == k])[2]
                for k in sorted(set(point_kind))}
    programs, all_d2 = [], []
    for name, chunks in rows.items():
        s = np.concatenate(chunks) if chunks else np.zeros((0, 3))
        po, pp, pr = _ratio(s[:, 0], s[:, 1])
        beyond = float(np.mean(s[:, 2] > CHI2_3_THREE_SIGMA)) if len(s) else float("nan")
        all_d2.append(s[:, 2])
        f = np.concatenate(flagged[name]) if flagged[name] else np.zeros((0, 3))
        programs.append(ProgramCalibration(name, po, pp, pr, beyond, len(s), skipped[name],
                                           _ratio(f[:, 0], f[:, 1])[2], len(f)))
    d2 = np.concatenate(all_d2) if all_d2 else np.zeros(0)
    return CellCalibration(cell.name, done, n, obs, pred, ratio, per_kind, tuple(programs),
                           float(np.mean(d2 > CHI2_3_THREE_SIGMA)) if len(d2) else float("nan"),
                           tuple(failures), training.scale, training.flagged, z_rms)
