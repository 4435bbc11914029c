"""One GTSAM factorisation shared by every run of one training and set of settings.

With the program (layout, priors), the training's noise model (trained DOFs, covariances,
training frames) and the settings fixed, the runs of a training differ only in

* the right-hand side (their measured corrections ``z``),
* their failed points (no measurement factor),
* their robust weights (the few points beyond ``robust_k`` and the outliers), and
* the pose linearisation, where a run's pose correction makes the rows linearised at
  ``theta = 0`` wrong by more than :data:`estimation.estimate.RELINEARISE` whitened sigma.

:class:`SharedFactorisation` is the graph of the program with every trained point measured
at weight 1, linearised at ``theta = 0``, built and eliminated by GTSAM once
(:func:`estimation.graph.solve`), with its marginals (:func:`estimation.marginals.
posterior_covariances`). :func:`estimate_shared` runs :func:`estimation.estimate`'s
Gauss-Newton / IRLS iteration step for step (the same decisions, the same stopping rule,
the same iteration count) with every factorisation replaced by the shared one and a low-rank
update of the run's failed and reweighted points (:mod:`estimation.lowrank`), each solve by
block substitution. A run that needs its rows relinearised, or whose update would be badly
conditioned, is solved on its own by :func:`estimation.estimate` from the start, so its
result is the per-run one exactly; the others equal it to round-off (1e-12 m in the tests,
``tests/test_estimation_shared.py``: the same linear systems, solved through another
factorisation).

The pose-relinearisation tolerance follows from the model's only nonlinearity, ``R p``: the
linearisation error at a point is about ``|p| |r|^2 / 2``, whitened at most
``|W| |p| |r|^2 / 2``, so no run with ``|r| < sqrt(2 / max |W_m| |p_m|)``
(:attr:`SharedFactorisation.rotation_tolerance`) can reach the 1-sigma rule; beyond it, the
per-run rule decides, as it does in :func:`estimation.estimate`.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from pathcorr.errors import EstimationError

from . import graph, lowrank
from .bayes_net import SquareRootBlocks
from .estimate import RELINEARISE, Estimate, estimate, finished, next_weights
from .factors import factor_groups, measurement_factors
from .linearised import LinearisedMeasurements, evaluate, gradient_mismatch, linearise_measurements
from .marginals import JointBlocks, posterior_covariances
from .model import Measurements, Whitening, whiten_measurements, whitened_z, whitening
from .predictive import predictive_norm
from .problem import EstimationProblem, EstimationSettings

SHARED = "shared"
"""The path of a run solved on the shared factorisation."""


@dataclass(frozen=True, eq=False)
class SharedFactorisation:
    """GTSAM's factorisation of a program with every trained point measured, weight 1, theta 0.

    ``rows`` the whitening of every trained point (the runs' rows are a subset), ``lin`` their
    rows at unit weight, ``blocks`` the Bayes net's 6x6 blocks, ``joint``, ``cov`` its
    marginals; ``rotation_tolerance`` (rad) below which no run can need relinearising.
    The per-point columns of the low-rank updates are computed on first use and kept.
    """

    prior: graph.PriorGraph
    rows: Whitening
    lin: LinearisedMeasurements
    blocks: SquareRootBlocks
    joint: JointBlocks
    cov: np.ndarray
    rotation_tolerance: float
    _columns: dict = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def fits(self, problem: EstimationProblem) -> bool:
        """Whether ``problem`` is a run of this program and noise model (any valid points)."""
        key = self.rows.key
        return (np.array_equal(key[0], problem.dof_mask) and np.array_equal(key[1], problem.cov)
                and np.array_equal(key[2], problem.R_wobj_train))

    def columns(self, m: int) -> lowrank.PointColumns:
        """The low-rank columns of the trained point ``rows.index[m]`` (made once)."""
        kept = self._columns.get(m)
        if kept is None:
            k = int(self.rows.rows[m])
            kept = lowrank.point_columns(self.blocks, int(self.prior.chain.position[self.rows.index[m]]),
                                         self.lin.A_T[m, :k], self.lin.A_d[m, :k])
            with self._lock:
                self._columns[m] = kept
        return kept


def share(problem: EstimationProblem, prior: graph.PriorGraph) -> SharedFactorisation:
    """The :class:`SharedFactorisation` of ``problem``'s program and noise model (its own
    measurements and valid points do not matter): one GTSAM elimination and its marginals."""
    prior.check(problem)
    n = problem.n_points
    full = dataclasses.replace(problem, dx=np.zeros((n, 6)), valid=np.ones(n, dtype=bool))
    rows = whitening(full)
    meas = whiten_measurements(full, rows)
    pose = prior.nominal
    lin = linearise_measurements(meas, pose, np.ones(rows.index.size))
    groups = factor_groups(meas, prior.chain)
    factors = measurement_factors(meas, lin, groups, n, np.arange(groups.size))
    linear = graph.assemble(prior.graph, factors)
    solution = graph.solve(linear, prior.chain, prior.ordering, gtsam.VariableIndex(linear))
    joint, cov = posterior_covariances(solution.blocks, prior.chain, pose.C)
    for shared_array in (joint.T, joint.dd, joint.dT, joint.d_next, cov):  # runs without an update
        shared_array.flags.writeable = False  # return these very arrays: nobody may change them
    reach = np.linalg.norm(rows.W, ord=2, axis=(1, 2)) * np.linalg.norm(problem.p_wobj[rows.index], axis=1)
    tolerance = float(np.sqrt(2.0 * RELINEARISE / reach.max())) if reach.size and reach.max() > 0 else np.inf
    return SharedFactorisation(prior=prior, rows=rows, lin=lin, blocks=solution.blocks, joint=joint, cov=cov,
                               rotation_tolerance=tolerance)


class SharedCache:
    """The shared factorisation of the last noise model seen, built on first use (thread-safe
    reads: one slot, replaced whole). Call it with a run's problem and its prepared prior;
    None when the program's full graph cannot be built (the run is then solved on its own)."""

    def __init__(self) -> None:
        self._shared: SharedFactorisation | None = None

    def __call__(self, problem: EstimationProblem, prior: graph.PriorGraph) -> SharedFactorisation | None:
        shared = self._shared
        if shared is not None and shared.prior is prior and shared.fits(problem):
            return shared
        try:
            shared = share(problem, prior)
        except EstimationError:
            return None
        self._shared = shared
        return shared


def _gradient(lin: LinearisedMeasurements, position: np.ndarray, n: int) -> np.ndarray:
    """``A^T b`` of the weighted rows ``lin`` in chain positions (N + 1, 6)."""
    g = np.zeros((n + 1, 6))
    g[position] = np.einsum("mri,mr->mi", lin.A_d, lin.b)
    g[n] = np.einsum("mri,mr->i", lin.A_T, lin.b)
    return g


class _Run:
    """A run's view of the shared factorisation: its weights' low-rank update, solves, marginals."""

    def __init__(self, shared: SharedFactorisation, problem: EstimationProblem) -> None:
        self.shared, self.chain = shared, shared.prior.chain
        rows = shared.rows
        self.sel = np.flatnonzero(problem.valid[rows.index])  # the run's measured points in rows
        index = rows.index[self.sel]
        self.meas = Measurements(index=index, rows=rows.rows[self.sel], W=rows.W[self.sel],
                                 z=whitened_z(problem, rows.W_own[self.sel], index))
        self.W_own = rows.W_own[self.sel]
        self.position = self.chain.position[self.meas.index]
        self.n = problem.n_points
        self.change: lowrank.Update | None = None
        self.marginals: tuple[JointBlocks | None, np.ndarray] | None = None

    def factorise(self, weights: np.ndarray) -> bool:
        """Take the run's ``weights`` (M,); False if their update is too badly conditioned."""
        full = np.zeros(self.shared.rows.index.size)
        full[self.sel] = weights
        changed = np.flatnonzero(full < 1.0)
        self.change = None
        if changed.size:
            self.change = lowrank.update([self.shared.columns(int(m)) for m in changed], full[changed])
            if self.change is None:
                return False
        self.marginals = None
        return True

    def solve(self, v: np.ndarray) -> np.ndarray:
        return lowrank.solve(self.shared.blocks, self.change, v)

    def solution(self, lin: LinearisedMeasurements) -> tuple[np.ndarray, np.ndarray]:
        x = self.solve(_gradient(lin, self.position, self.n))
        return x[self.n], x[:self.n][self.chain.position]

    def covariances(self, blocks: bool = True) -> tuple[JointBlocks | None, np.ndarray]:
        """The run's marginals (:func:`estimation.lowrank.covariances`), the correction
        covariances alone without ``blocks`` (what the iteration's predictive norms need)."""
        if self.marginals is None or (blocks and self.marginals[0] is None):
            s, c = self.shared, self.chain
            self.marginals = lowrank.covariances(s.joint, s.cov, self.change, c.order, c.next_point,
                                                 s.prior.nominal.C[:, :3, 3:], blocks)
        return self.marginals


def estimate_shared(problem: EstimationProblem, settings: EstimationSettings | None,
                    shared: SharedFactorisation) -> tuple[Estimate, str]:
    """:func:`estimation.estimate` of ``problem`` on ``shared``: the estimate and its path,
    :data:`SHARED`, or why the run was solved on its own (then by :func:`estimation.estimate`
    with ``shared.prior``). The iteration is :func:`estimation.estimate`'s, decision for
    decision (keep the two in step: ``tests/test_estimation_shared.py`` compares them)."""
    settings = EstimationSettings() if settings is None else settings
    start = time.perf_counter()
    if not shared.fits(problem):
        return estimate(problem, settings, prior=shared.prior), "own: another noise model"
    shared.prior.check(problem)
    run = _Run(shared, problem)
    meas, pose, n, tol = run.meas, shared.prior.nominal, problem.n_points, settings.tol
    weights = np.ones(meas.index.size)
    if not run.factorise(weights):
        return estimate(problem, settings, prior=shared.prior), "own: ill-conditioned update"
    lin = linearise_measurements(meas, pose, weights)
    seam, z_lin = bool(problem.seam_crossing[meas.index].any()), meas.z
    solution = run.solution(lin)
    theta, deviations = solution
    previous = None
    iteration, converged = 1, False
    rejected = np.zeros(meas.index.size, dtype=bool)
    robust = settings.robust != "none"
    while True:
        at = evaluate(meas, pose, theta, deviations, problem.p_wobj)
        corrections, residual, mismatch = at.corrections, at.residual, at.mismatch
        moved = 0.0
        if seam:  # as estimate(): the measurements at this iterate (estimation.seam)
            z = whitened_z(problem, run.W_own, meas.index, corrections)
            residual = residual - (z - meas.z)
            moved = float(np.abs(z - meas.z).max(initial=0.0))
            mismatch = max(mismatch, float(np.abs(z - z_lin).max(initial=0.0)))
            meas = Measurements(meas.index, meas.rows, meas.W, z)
        if robust:
            norm = predictive_norm(meas, residual, weights, run.covariances(blocks=False)[1])
        next_step = np.inf if previous is None else (
            2.0 * np.linalg.norm(theta[3:] - pose.theta[3:]) * np.abs(residual - previous).max(initial=0.0))
        consistent = (mismatch < tol or next_step < tol) and moved < tol
        new_weights = weights
        pending = False
        # estimate() relinearises the pose where the rows are not exact; with exact pose rows
        # and only the seam points' z moved it refreshes z, which this factorisation can do too
        refresh = seam and at.mismatch < tol
        if robust and consistent:
            exact = mismatch < tol
            new_weights = next_weights(norm, weights, rejected, exact, settings)
            pending = not exact and bool(np.any((norm > settings.outlier_threshold) & ~rejected))
            if pending and not refresh:
                return estimate(problem, settings, prior=shared.prior), "own: relinearised"
        reweight = np.flatnonzero(np.abs(new_weights - weights) >= tol)
        if reweight.size == 0 and consistent and not pending:
            converged = True
            break
        if iteration == settings.max_iterations:
            break
        iteration += 1
        if reweight.size == 0 and mismatch < RELINEARISE and not pending:
            g_theta, g_meas = gradient_mismatch(meas, lin, problem.p_wobj, theta, deviations, residual,
                                                weights)
            g = np.zeros((n + 1, 6))
            g[run.position], g[n] = g_meas, g_theta
            step = run.solve(g)
            theta, deviations = solution[0] - step[n], solution[1] - step[:n][run.chain.position]
            previous = residual
            continue
        if mismatch >= RELINEARISE or pending:
            if not refresh:
                return estimate(problem, settings, prior=shared.prior), "own: relinearised"
            weights = new_weights
        else:
            weights = weights.copy()
            weights[reweight] = new_weights[reweight]
        if not run.factorise(weights):
            return estimate(problem, settings, prior=shared.prior), "own: ill-conditioned update"
        lin, z_lin = linearise_measurements(meas, pose, weights), meas.z
        solution = run.solution(lin)
        theta, deviations = solution
        previous = None

    joint, cov = run.covariances()
    if not robust:
        norm = predictive_norm(meas, residual, weights, cov)
    return finished(problem, settings, meas.index, theta, deviations, corrections, joint, cov, norm, weights,
                    iteration, converged, start, pose.theta, shared.prior.chain), SHARED
