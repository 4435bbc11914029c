"""The linear Gaussian factor graph of one Gauss-Newton step, built and solved by GTSAM.

Variables (GTSAM keys): the deviation ``d_i`` (6,) of the point at chain position ``k``
has key ``k`` (:attr:`Chain.key`), the pose correction vector ``theta`` (6,) has key ``N``.
Both are plain 6-vectors in the project's ``[x, y, z, rx, ry, rz]`` / ``[t, r]`` order (no
Pose3 tangent is involved). All factors are whitened :class:`gtsam.JacobianFactor` with unit
noise:

* placement prior ``diag(1 / placement_sigma) theta = 0``;
* stationary OU prior of the first point of each feature ``diag(1 / sigma) d = 0``;
* OU link ``diag(1 / (sigma sqrt(1 - a^2))) (d_next - a d) = 0``;
* one measurement factor per measured point ``A_T theta + A_d d_i = b`` (k_i rows).

The ordering eliminates the deviations along each chain and the pose last, so every
conditional of the Bayes net is ``d_k | d_{k+1}, theta``: no fill-in, linear in N.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from pathcorr.errors import EstimationError

from .model import LinearisedMeasurements, Measurements, Whitening, whitening
from .prior import Chain, build_chain, chain_rows
from .problem import EstimationProblem

_UNIT = {m: gtsam.noiseModel.Unit.Create(m) for m in range(1, 7)}


def prior_graph(problem: EstimationProblem, chain: Chain) -> gtsam.GaussianFactorGraph:
    """The factors that do not change between iterations: placement prior and OU chain."""
    rows = chain_rows(problem, chain)
    zero = np.zeros(6)
    graph = gtsam.GaussianFactorGraph()
    graph.push_back(gtsam.JacobianFactor(problem.n_points,
                                         np.diag(1.0 / problem.placement_sigma), zero, _UNIT[6]))
    for k in rows.first.tolist():
        graph.push_back(gtsam.JacobianFactor(k, rows.A_first, zero, _UNIT[6]))
    for i, Ai, j, Aj in zip(rows.src.tolist(), list(rows.A_src), rows.dst.tolist(),
                            list(rows.A_dst), strict=True):
        graph.push_back(gtsam.JacobianFactor(i, Ai, j, Aj, zero, _UNIT[6]))
    return graph


def elimination_ordering(n_points: int) -> gtsam.Ordering:
    """Chain positions first (0..N-1), the pose (key N) last."""
    ordering = gtsam.Ordering()
    for key in range(n_points + 1):
        ordering.push_back(key)
    return ordering


PROGRAM_FIELDS: tuple[str, ...] = ("feature", "arclength", "placement_sigma",
                                   "deviation_sigma", "correlation_length")
"""The problem fields that fix the prior graph (the same for every run of a program)."""


@dataclass(frozen=True)
class PriorGraph:
    """The part of the estimation that depends only on the robot program.

    Built once by :func:`prepare_prior` and passed to every run's :func:`estimate`: the
    OU chain, the GTSAM prior graph (placement prior, chain priors and links) and the
    elimination ordering. ``program`` holds the fields it was built from. It also keeps the
    whitening rows of the last run (:meth:`whitening`): a program measured with one training
    has the same noise model run after run.
    """

    chain: Chain
    graph: gtsam.GaussianFactorGraph
    ordering: gtsam.Ordering
    program: tuple[np.ndarray, ...]
    _rows: list[Whitening] = field(default_factory=list, repr=False, compare=False)
    _index: list[tuple[np.ndarray, gtsam.VariableIndex]] = field(default_factory=list, repr=False,
                                                                 compare=False)

    def whitening(self, problem: EstimationProblem) -> Whitening:
        """The whitening rows of ``problem``, kept from the last run while its noise model
        (measured DOFs, covariances, training frames) stays the same."""
        rows = self._rows[0] if self._rows else None  # one read: other threads may replace it
        if rows is None or not rows.fits(problem):
            rows = whitening(problem)
            self._rows[:] = [rows]
        return rows

    def variable_index(self, graph: gtsam.GaussianFactorGraph,
                       measured: np.ndarray) -> gtsam.VariableIndex:
        """GTSAM's index of ``graph`` (this prior followed by the measurement factors of the
        points ``measured``, in that order), kept while the measured points stay the same."""
        kept = self._index[0] if self._index else None
        if kept is None or not np.array_equal(kept[0], measured):
            kept = (measured, gtsam.VariableIndex(graph))
            self._index[:] = [kept]
        return kept[1]

    def check(self, problem: EstimationProblem) -> None:
        """Raise :class:`EstimationError` unless ``problem`` has this prior's program fields."""
        for name, value in zip(PROGRAM_FIELDS, self.program, strict=True):
            if not np.array_equal(getattr(problem, name), value):
                raise EstimationError(f"prepared prior does not fit the problem: {name} "
                                      "differs (prepare_prior(problem) for a new program)")


def prepare_prior(problem: EstimationProblem) -> PriorGraph:
    """Build the program-only part of the estimation of ``problem`` (see :class:`PriorGraph`)."""
    chain = build_chain(problem)
    return PriorGraph(chain=chain, graph=prior_graph(problem, chain),
                      ordering=elimination_ordering(problem.n_points),
                      program=tuple(getattr(problem, name) for name in PROGRAM_FIELDS))


def measurement_factors(meas: Measurements, lin: LinearisedMeasurements, chain: Chain,
                        key_T: int, subset: np.ndarray) -> list[gtsam.JacobianFactor]:
    """Factors on (theta, d_i) of the measured points ``subset`` (indices into ``meas``),
    each with its point's ``rows`` whitened rows; returned in ``subset`` order."""
    factors: list[gtsam.JacobianFactor | None] = [None] * subset.size
    keys = chain.key[meas.index[subset]]
    rows = meas.rows[subset]
    for k in np.unique(rows):
        sel = np.flatnonzero(rows == k)
        m = subset[sel]
        A_T = list(np.ascontiguousarray(lin.A_T[m, :k]))
        A_d = list(np.ascontiguousarray(lin.A_d[m, :k]))
        b = list(np.ascontiguousarray(lin.b[m, :k]))
        model = _UNIT[int(k)]
        for slot, At, j, Ad, bj in zip(sel.tolist(), A_T, keys[sel].tolist(), A_d, b,
                                       strict=True):
            factors[slot] = gtsam.JacobianFactor(key_T, At, j, Ad, bj, model)
    return factors


@dataclass(frozen=True)
class GraphSolution:
    """Solution of one linear graph and its square-root information (Bayes net).

    Attributes:
        theta: (6,) pose correction vector ``[t, r]``.
        deviations: (N, 6) deviations in the problem's point order.
        bayes_net: GTSAM's eliminated :class:`gtsam.GaussianBayesNet`.
    """

    theta: np.ndarray
    deviations: np.ndarray
    bayes_net: gtsam.GaussianBayesNet


def assemble(prior: gtsam.GaussianFactorGraph,
             measurements: list[gtsam.JacobianFactor]) -> gtsam.GaussianFactorGraph:
    """One linear graph: the prior graph followed by the measurement factors."""
    graph = gtsam.GaussianFactorGraph()
    graph.push_back(prior)
    for factor in measurements:
        graph.push_back(factor)
    return graph


def solve(graph: gtsam.GaussianFactorGraph, chain: Chain, ordering: gtsam.Ordering,
          variable_index: gtsam.VariableIndex) -> GraphSolution:
    """Eliminate ``graph`` sequentially in ``ordering`` and back-substitute.

    ``variable_index`` must be GTSAM's index of a graph with the same factor structure
    (every iteration's graph has the same factors on the same keys in the same order).
    """
    bayes_net = graph.eliminateSequential(ordering, variableIndex=variable_index)
    x = bayes_net.optimize().vector()
    n = chain.order.size
    return GraphSolution(theta=x[6 * n:], deviations=x[:6 * n].reshape(n, 6)[chain.key],
                         bayes_net=bayes_net)
