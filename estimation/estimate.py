"""The joint estimate: pose correction T and local deviations d_i of one measurement run.

Gauss-Newton on ``theta`` (the only nonlinearity is ``R p`` in the pose correction) with
IRLS robust weights. GTSAM eliminates the linear :class:`gtsam.GaussianFactorGraph` of the
rows linearised at ``theta_lin``; further Gauss-Newton steps reuse that factorisation
(block substitution with the Bayes net's square-root blocks) with the exact gradient.
Marginals come from the last Bayes net (:mod:`estimation.marginals`). See docs/estimation.md
for the model.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import graph
from .bayes_net import information_solve
from .factors import measurement_factors
from .linearised import (
    LinearisedMeasurements,
    evaluate,
    gradient_mismatch,
    linearise_measurements,
    linearise_pose,
)
from .marginals import JointBlocks, posterior_covariances
from .model import Measurements, pose_from_theta, whiten_measurements
from .predict import predict_corrections
from .predictive import predictive_norm
from .prior import Chain
from .problem import EstimationProblem, EstimationSettings
from .robust import robust_weights


@dataclass(frozen=True)
class Estimate:
    """Result of :func:`estimate` (problem's point order, work-object frame and axes).

    Attributes:
        T: (4, 4) estimated work-object pose correction: a nominal point ``p`` is at
            ``T p`` (``T = correction_pose(theta)``).
        theta: (6,) ``[t, r]`` (m, rad), the correction vector of ``T``.
        T_cov: (6, 6) covariance of ``theta`` (order ``[t, r]``: linear first).
        corrections: (N, 6) full correction ``c(T, p_i) + d_i`` the robot needs at each
            point, ``[x, y, z, rx, ry, rz]`` m, rad.
        cov: (N, 6, 6) marginal covariance of each correction (pose, deviation and cross
            terms).
        deviations: (N, 6) local deviations ``d_i``.
        outlier: (N,) bool, measured points whose whitened residual norm exceeds the
            outlier threshold.
        whitened_residual: (N,) norm of each measured point's whitened residual (NaN for
            points without a measurement).
        weights: (N,) robust weight used in the last solve (NaN without a measurement).
        iterations: GTSAM calls taken (eliminations and simplified Gauss-Newton steps).
        converged: the stopping rule of :class:`EstimationSettings` was met.
        solve_time: s, wall time of :func:`estimate` (build, solves and marginals).
        linearisation_point: (6,) ``theta`` at which the measurement rows of the last
            factorisation were linearised: all covariances are those of the problem
            linearised there (they differ from the ones at ``theta`` by a relative
            O(|rotation difference|), < 1e-2 for placements below 0.5 deg).
        problem, chain, joint: the input, its OU chain and the joint covariance blocks
            that :meth:`predict` uses.
    """

    T: np.ndarray
    theta: np.ndarray
    T_cov: np.ndarray
    corrections: np.ndarray
    cov: np.ndarray
    deviations: np.ndarray
    outlier: np.ndarray
    whitened_residual: np.ndarray
    weights: np.ndarray
    iterations: int
    converged: bool
    solve_time: float
    linearisation_point: np.ndarray
    problem: EstimationProblem
    chain: Chain
    joint: JointBlocks

    def predict(self, feature: np.ndarray, arclength: np.ndarray,
                p_wobj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Correction and covariance at unmeasured points (application-robot points).

        Args:
            feature: (Q,) int feature index of each query point.
            arclength: (Q,) m along that feature.
            p_wobj: (Q, 3) m nominal position, work-object frame.

        Returns:
            mean (Q, 6) ``c(T, p) + E[d(s)]`` and covariance (Q, 6, 6), from the OU bridge
            between the neighbouring estimated deviations on the feature (one-sided beyond
            the ends, the prior on a feature without points).
        """
        return predict_corrections(self.problem, self.chain, self.joint, self.theta,
                                   self.linearisation_point, self.deviations, feature,
                                   arclength, p_wobj)


OUTLIER_WEIGHT = 1e-6
"""Robust weight of a point whose predictive residual exceeds the outlier threshold."""

RELINEARISE = 1.0
"""Linearisation error (whitened, max over points) beyond which the measurement rows are
relinearised and refactorised instead of taking simplified Gauss-Newton steps."""



def _simplified_step(meas: Measurements, lin: LinearisedMeasurements, p_wobj: np.ndarray,
                     chain: Chain, solution: graph.GraphSolution, theta: np.ndarray,
                     deviations: np.ndarray, residual: np.ndarray,
                     weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton step with the factorisation of ``solution``: ``x_f - H^-1 (g - g_lin)``.

    ``H (x - x_f)`` is the gradient of the factorised linear problem at ``x``, so adding
    the measurement rows' gradient mismatch gives the exact gradient ``g(x)``, and
    ``x - H^-1 g(x) = x_f - H^-1 (g - g_lin)(x)``; ``H^-1`` by block substitution with the
    Bayes net's blocks.
    """
    g_theta, g_meas = gradient_mismatch(meas, lin, p_wobj, theta, deviations, residual, weights)
    g_dev = np.zeros_like(deviations)
    g_dev[meas.index] = g_meas
    step_theta, step_dev = information_solve(solution.blocks, chain, g_theta, g_dev)
    return solution.theta - step_theta, solution.deviations - step_dev


def next_weights(norm: np.ndarray, weights: np.ndarray, rejected: np.ndarray, may_reject: bool,
                 settings: EstimationSettings) -> np.ndarray:
    """The robust weights (M,) after ``weights`` from the predictive norms ``norm`` (M,).

    Weights only decrease: neighbours' predictive norms depend on each other's weights, and
    a monotone sequence cannot oscillate between two states. When ``may_reject`` (the
    iterate needs no further step and is its own linearisation), the worst point beyond the outlier threshold
    loses its vote for good (marked in ``rejected`` (M,) bool, in place; its factor stays,
    weighted :data:`OUTLIER_WEIGHT`); one per solve, so that an outlier's neighbours, swamped
    before it is out, are judged again without it.
    """
    new = robust_weights(norm, settings.robust, settings.robust_k)
    candidates = np.flatnonzero((norm > settings.outlier_threshold) & ~rejected)
    if candidates.size and may_reject:
        rejected[candidates[np.argmax(norm[candidates])]] = True
    return np.where(rejected, OUTLIER_WEIGHT, np.minimum(new, weights))


def estimate(problem: EstimationProblem, settings: EstimationSettings | None = None,
             prior: graph.PriorGraph | None = None) -> Estimate:
    """Jointly estimate the pose correction and the local deviations of ``problem``.

    ``prior`` (from :func:`estimation.prepare_prior`) reuses the program-only part of the
    graph across the runs of one robot program; it is checked against ``problem``.

    Gauss-Newton with GTSAM's factorisation reused (simplified Gauss-Newton): the graph
    linearised at ``theta_lin`` is eliminated once; while the linearisation error of the
    iterate is at least ``settings.tol``, the exact gradient at the iterate is computed
    and a step ``x_f - H^-1 (g - g_lin)`` is taken with two block substitutions on the
    Bayes net's square-root blocks (the fixed point is the exact nonlinear optimum) until
    the predicted next step is below ``tol`` (whitened residual units). The graph is
    refactorised when robust weights move by ``tol`` or more (only those points' factors are rebuilt) and
    relinearised at the iterate when its linearisation error exceeds :data:`RELINEARISE`.
    Stops when no step is needed (``converged``) or after ``max_iterations`` GTSAM calls.
    """
    settings = EstimationSettings() if settings is None else settings
    start = time.perf_counter()
    n = problem.n_points
    tol = settings.tol
    if prior is None:
        prior = graph.prepare_prior(problem)
    else:
        prior.check(problem)
    chain, ordering = prior.chain, prior.ordering
    rows = prior.whitening(problem)
    meas = whiten_measurements(problem, rows)
    seam = bool(problem.seam_crossing[meas.index].any())
    z_lin = meas.z  # the measurements the current factorisation was built with
    everyone = np.arange(meas.index.size)
    pose = prior.nominal  # the first linearisation: theta = 0
    weights = np.ones(meas.index.size)
    lin = linearise_measurements(meas, pose, weights)
    groups = prior.factor_groups(meas)
    factors = measurement_factors(meas, lin, groups, n, np.arange(groups.size))
    linear = graph.assemble(prior.graph, factors)
    variable_index = prior.variable_index(linear, meas.index)
    solution = graph.solve(linear, chain, ordering, variable_index)
    theta, deviations = solution.theta, solution.deviations
    previous = None  # whitened residual before the last simplified step
    iteration, converged = 1, False
    covariance = None  # (solution, joint, cov) of the current factorisation
    rejected = np.zeros(meas.index.size, dtype=bool)
    robust = settings.robust != "none"
    while True:
        at = evaluate(meas, pose, theta, deviations, problem.p_wobj)
        corrections, residual, mismatch = at.corrections, at.residual, at.mismatch
        moved = 0.0  # whitened change of the seam points' crossing term since the last iterate
        if seam:  # the measurements at this iterate (estimation.seam): a fixed point in z
            z = whiten_measurements(problem, rows, corrections).z
            residual = residual - (z - meas.z)
            moved = float(np.abs(z - meas.z).max(initial=0.0))
            mismatch = max(mismatch, float(np.abs(z - z_lin).max(initial=0.0)))
            meas = Measurements(meas.index, meas.rows, meas.W, z)
        if robust:  # the weights follow the predictive norms (without a loss: reported, at the end)
            if covariance is None or covariance[0] is not solution:
                covariance = (solution, *posterior_covariances(solution.blocks, chain, pose.C))
            norm = predictive_norm(meas, residual, weights, covariance[2])
        # Contraction of the simplified steps: the Jacobian depends on the rotation only and
        # changes by at most ~2 |r - r_lin| relative, so the next step is that times the last.
        next_step = np.inf if previous is None else (
            2.0 * np.linalg.norm(theta[3:] - pose.theta[3:])
            * np.abs(residual - previous).max(initial=0.0))
        consistent = (mismatch < tol or next_step < tol) and moved < tol
        new_weights = weights
        # Weights only from an iterate that needs no further step (the nonlinear optimum of
        # the current weights): solved at the first linearisation (theta = 0), a placement
        # rotation of 0.3-0.6 deg left whitened predictive norms of 18-65 at most points of a
        # random cell (a linearisation error of 0.9, amplified ~40x at points that decide
        # their own local deviation), and weights that only decrease never rose again (the
        # predicted 1-sigma up to 2x too large).
        # A rejection is for good, so it waits for an iterate linearised at itself; a
        # candidate seen at another one relinearises first (a good end point of a random
        # cell was rejected from a norm of 5.3 that was 2.6 after relinearising).
        pending = False
        if robust and consistent:
            exact = mismatch < tol
            new_weights = next_weights(norm, weights, rejected, exact, settings)
            pending = not exact and bool(np.any((norm > settings.outlier_threshold) & ~rejected))
        reweight = np.flatnonzero(np.abs(new_weights - weights) >= tol)
        if reweight.size == 0 and consistent and not pending:
            converged = True
            break
        if iteration == settings.max_iterations:
            break
        iteration += 1
        if reweight.size == 0 and mismatch < RELINEARISE and not pending:
            theta, deviations = _simplified_step(meas, lin, problem.p_wobj, chain, solution,
                                                 theta, deviations, residual, weights)
            previous = residual
            continue
        if mismatch >= RELINEARISE or pending:
            if not (seam and at.mismatch < tol):  # else the pose rows are exact: only z is refreshed
                pose = linearise_pose(theta, problem.p_wobj)
            weights, changed = new_weights, everyone
        else:
            weights = weights.copy()
            weights[reweight] = new_weights[reweight]
            changed = reweight
        if seam and changed is not everyone:
            changed = everyone  # every point's z moved with the iterate
        lin, z_lin = linearise_measurements(meas, pose, weights), meas.z
        changed = np.unique(groups.group[changed])
        rebuilt = measurement_factors(meas, lin, groups, n, changed)
        for slot, factor in zip(changed.tolist(), rebuilt, strict=True):
            factors[slot] = factor
        solution = graph.solve(graph.assemble(prior.graph, factors), chain, ordering,
                               variable_index)
        theta, deviations = solution.theta, solution.deviations
        previous = None

    if covariance is None or covariance[0] is not solution:
        covariance = (solution, *posterior_covariances(solution.blocks, chain, pose.C))
    _, joint, cov = covariance
    if not robust:
        norm = predictive_norm(meas, residual, weights, cov)
    return finished(problem, settings, meas.index, theta, deviations, corrections, joint, cov, norm, weights,
                    iteration, converged, start, pose.theta, chain)


def finished(problem: EstimationProblem, settings: EstimationSettings, index: np.ndarray, theta: np.ndarray,
             deviations: np.ndarray, corrections: np.ndarray, joint, cov: np.ndarray, norm: np.ndarray,
             weights: np.ndarray, iterations: int, converged: bool, start: float, theta_lin: np.ndarray,
             chain) -> Estimate:
    """The :class:`Estimate` of a finished iteration: the measured points' (``index`` (M,))
    predictive norms ``norm`` and robust ``weights`` (M,) spread to all points (NaN without a
    measurement), outliers beyond the settings' threshold; ``start`` the solve's start
    (``time.perf_counter``); shared by :func:`estimate` and the shared-factorisation estimate."""
    n = problem.n_points
    residual_norm = np.full(n, np.nan)
    residual_norm[index] = norm
    used_weights = np.full(n, np.nan)
    used_weights[index] = weights
    return Estimate(
        T=pose_from_theta(theta), theta=theta, T_cov=joint.T, corrections=corrections,
        cov=cov, deviations=deviations,
        outlier=np.nan_to_num(residual_norm, nan=0.0) > settings.outlier_threshold,
        whitened_residual=residual_norm, weights=used_weights, iterations=iterations,
        converged=converged, solve_time=time.perf_counter() - start,
        linearisation_point=theta_lin, problem=problem, chain=chain, joint=joint)
