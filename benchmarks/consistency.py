"""The run-level consistency check on the simulator: flag rate and residual scale per case.

    PYTHONPATH=. python -m benchmarks.consistency [--runs 200] [--seed 0] [--cell PATH]

Cases (one training each, then ``--runs`` work objects; the station always models the
nominal cell):

* ``nominal``: the world is the modelled one (flags are false alarms); also with 10 % of
  the points gross outliers (a wrong edge, :class:`pathcorr.simulation.montecarlo.CorruptedSensor`)
  and 5 % failed;
* ``feature noise 5x``: the simulated sensor's features carry 5x the feature noise the
  station characterises, in training and runs (:class:`pathcorr.simulation.mismatch.NoisierFeatures`);
* ``TCP offset 0.3 mm``: after training, the measurement robot's TCP moves 0.3 mm (along
  the TCP's y axis, across the seam; ``--axis`` to choose) in the world, not in the model.

Prints per case the flag rate (a run is flagged by its own residuals or by its training's,
:mod:`pathcorr.correction.training_check`), the mean residual scale, the training's angle
residual scale and the mean scale per feature kind, and the ratio of each case's mean scale
to the nominal one (the baseline); then what any check of one run could detect at all
(:func:`detectability`: dense linear-Gaussian model of one run of the cell, the same
false-alarm rate); then the training check alone over ``--trainings`` trainings of their
own (seeds), nominal and with 5x the feature noise; and the check's time against the
estimate's at N = 500.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
from scipy import stats
from scipy.linalg import block_diag

from estimation import estimate, prepare_prior
from estimation.bound import dense_information
from estimation.consistency import check
from estimation.model import pose_correction_jacobian, whitening
from estimation.synthetic import make_layout, sample
from pathcorr.cell.loader import load_cell
from pathcorr.cell.model import Cell
from pathcorr.correction.point_noise import correction_covariances
from pathcorr.simulation.controller import measure, train_station
from pathcorr.simulation.mismatch import NoisierFeatures, tcp_moved
from pathcorr.simulation.montecarlo import monte_carlo
from pathcorr.simulation.sensor_source import SimulatedSensor


def run_case(cell: Cell, runs: int, seed: int, **world: object) -> list:
    """The :class:`estimation.consistency.Consistency` of every run of one case."""
    mc = monte_carlo(cell, runs, seed=seed, with_bound=False, keep=lambda r, t: r.consistency, **world)
    return mc.results


def _weighted_chi2(weights: np.ndarray, rng: np.random.Generator, draws: int = 20000) -> np.ndarray:
    return (rng.chisquare(1, (draws, weights.size)) * weights).sum(axis=1)


def detectability(cell: Cell, seed: int, p: float, factor: float, offset: np.ndarray) -> dict[str, float]:
    """What one run's data allows, linear-Gaussian and dense, for one run's problem: the
    detection probability at false-alarm rate ``p`` of ``factor`` x the feature noise by
    the innovation statistic ``z^T S0^-1 z`` and by the best test there is (Neyman-Pearson
    likelihood ratio of the two covariances), and the noncentrality of the TCP ``offset``
    (3,) m with the power of the innovation statistic and of the best test for that shift."""
    sensor = SimulatedSensor(cell, seed)
    station = train_station(cell, sensor)
    problem = measure(station, sensor, "detectability").estimate.problem
    trainings = tuple(station.trainings)
    rest = correction_covariances(cell, trainings, np.zeros_like(station.feature_noise))
    info, _ = dense_information(problem, np.zeros(6))
    w = whitening(problem)
    C = pose_correction_jacobian(np.zeros(6), problem.p_wobj)
    H, N1, delta = [], [], []
    for m, i in enumerate(w.index):
        k, dofs = w.rows[m], np.flatnonzero(problem.measured[i])
        row = np.zeros((k, info.shape[0]))
        row[:, :6], row[:, 6 + 6 * i:12 + 6 * i] = w.W[m, :k] @ C[i], w.W[m, :k]
        H.append(row)
        L_inv = w.W_own[m, :k][:, dofs]
        own, other = problem.cov[i][np.ix_(dofs, dofs)], rest[i][np.ix_(dofs, dofs)]
        N1.append(L_inv @ (other + factor**2 * (own - other)) @ L_inv.T)
        point = cell.measurement.points[i]
        shift = np.r_[point.R_wobj_train.T @ point.T_wobj_tcp[:3, :3] @ offset, np.zeros(3)]
        delta.append(w.W_own[m, :k] @ shift)
    H, N1, delta = np.vstack(H), block_diag(*N1), np.concatenate(delta)
    m = H.shape[0]
    prior = H @ np.linalg.inv(info - H.T @ H) @ H.T
    S0, S1 = prior + np.eye(m), prior + N1
    S0_inv = np.linalg.inv(S0)
    rng = np.random.default_rng(seed)
    critical = stats.chi2.isf(p, m)
    innovation = float(np.mean(_weighted_chi2(np.linalg.eigvals(S0_inv @ S1).real, rng) > critical))
    A = S0_inv - np.linalg.inv(S1)
    null = _weighted_chi2(np.linalg.eigvals(A @ S0).real, rng, 200000)
    best = float(np.mean(_weighted_chi2(np.linalg.eigvals(A @ S1).real, rng) > np.quantile(null, 1.0 - p)))
    lam = float(delta @ S0_inv @ delta)
    residual_dof = m - float(np.trace(H @ np.linalg.solve(info, H.T)))
    return {"rows": m, "residual dof": residual_dof, "innovation": innovation, "best": best,
            "noncentrality": lam,
            "offset innovation": float(stats.ncx2.sf(critical, m, lam)),
            "offset best": float(stats.norm.sf(stats.norm.isf(p) - np.sqrt(lam)))}


def training_flags(cell: Cell, trainings: int, seed: int, factor: float) -> tuple[float, float]:
    """Flag rate and mean scale of the training check over ``trainings`` trainings (one seed
    each), the world's feature noise ``factor`` x the modelled."""
    flags, scales = [], []
    for k in range(trainings):
        sensor = SimulatedSensor(cell, seed + 1000 + k)
        rng = np.random.default_rng([seed, k, 5])
        source = NoisierFeatures(sensor, cell, factor, rng) if factor != 1 else sensor
        result = train_station(cell, source).training_check()
        flags.append(result.flagged)
        scales.append(result.scale)
    return float(np.mean(flags)), float(np.mean(scales))


def timing(n_points: int = 500, repeats: int = 20) -> tuple[float, float]:
    """Median wall time (s) of :func:`estimation.consistency.check` and of the estimate it
    checks, synthetic run of ``n_points`` with a prepared prior (as the pipeline has)."""
    problem, _ = sample(np.random.default_rng(0), make_layout(n_points, rotations=True,
                                                              training_frames=True))
    prior = prepare_prior(problem)
    est, rows = estimate(problem, prior=prior), prior.whitening(problem)
    checks, estimates = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        check(est, rows=rows)
        checks.append(time.perf_counter() - t)
        t = time.perf_counter()
        estimate(problem, prior=prior)
        estimates.append(time.perf_counter() - t)
    return float(np.median(checks)), float(np.median(estimates))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cell", default=None)
    parser.add_argument("--axis", type=int, default=1, help="TCP axis of the offset (0, 1, 2)")
    parser.add_argument("--p", type=float, default=None, help="consistency_p instead of the cell's")
    parser.add_argument("--trainings", type=int, default=20, help="trainings of the training check alone")
    args = parser.parse_args(argv)
    cell = load_cell(args.cell)
    if args.p is not None:
        cell = replace(cell, estimation=replace(cell.estimation, consistency_p=args.p))
    offset = np.zeros(3)
    offset[args.axis] = 3e-4
    cases = {
        "nominal": {},
        "nominal, 10% outliers, 5% failed": {"outliers": 0.1, "fail": 0.05},
        "feature noise 5x": {"wrap": lambda sensor: NoisierFeatures(
            sensor, cell, 5.0, np.random.default_rng([args.seed, 5]))},
        f"TCP offset 0.3 mm (axis {args.axis})": {"run_world": tcp_moved(cell, offset)},
    }
    print(f"cell {cell.name}, {args.runs} runs per case, seed {args.seed}, "
          f"consistency_p {cell.estimation.consistency_p}")
    header = (f"{'case':<34} {'flagged':>8} {'mean scale':>10} {'vs nominal':>10} {'training':>9}  "
              "per kind (mean scale, flagged)")
    print(header)
    print("-" * len(header))
    base = None
    for name, world in cases.items():
        results = run_case(cell, args.runs, args.seed, **world)
        scale = float(np.mean([c.scale for c in results]))
        base = scale if base is None else base
        kinds = sorted({k.kind for c in results for k in c.per_kind})
        per_kind = ", ".join(
            f"{kind} {np.mean([k.scale for c in results for k in c.per_kind if k.kind == kind]):.2f} "
            f"{np.mean([k.flagged for c in results for k in c.per_kind if k.kind == kind]):.0%}"
            for kind in kinds)
        flagged = float(np.mean([c.flagged for c in results]))
        training = float(np.mean([c.training_scale for c in results]))
        print(f"{name:<34} {flagged:>8.1%} {scale:>10.3f} {scale / base:>10.2f} {training:>9.2f}  {per_kind}")
    d = detectability(cell, args.seed, cell.estimation.consistency_p, 5.0, offset)
    print(f"\nwhat one run's data allows (dense linear-Gaussian, {d['rows']} measured rows, "
          f"false-alarm rate {cell.estimation.consistency_p}):")
    print(f"  measurement residuals alone: expected NIS m - tr(H P_post H^T) = {d['residual dof']:.1f}")
    print(f"  feature noise 5x: innovation statistic detects {d['innovation']:.1%}, "
          f"the best test (likelihood ratio) {d['best']:.1%}")
    print(f"  TCP offset 0.3 mm: noncentrality {d['noncentrality']:.3f}; innovation statistic "
          f"{d['offset innovation']:.2%}, best test for this very shift {d['offset best']:.2%}")
    if args.trainings:
        print(f"\nthe training check alone, {args.trainings} trainings each "
              "(flagged, mean angle residual scale):")
        for factor in (1.0, 5.0):
            rate, scale = training_flags(cell, args.trainings, args.seed, factor)
            print(f"  feature noise {factor:g}x: flagged {rate:.1%}, scale {scale:.2f}")
    t_check, t_estimate = timing()
    print(f"\ntime at N = 500 (synthetic, prepared prior, median of 20): check {t_check * 1e3:.2f} ms, "
          f"the estimate {t_estimate * 1e3:.1f} ms (ratio {t_check / t_estimate:.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
