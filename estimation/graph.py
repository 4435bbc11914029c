"""The linear Gaussian factor graph of one Gauss-Newton step, built and solved by GTSAM.

Variables (GTSAM keys): the deviation ``d_i`` (6,) of the point at chain position ``k``
has key ``k`` (:attr:`Chain.key`), the pose correction vector ``theta`` (6,) has key ``N``.
Both are plain 6-vectors in the project's ``[x, y, z, rx, ry, rz]`` / ``[t, r]`` order (no
Pose3 tangent is involved). All factors are whitened :class:`gtsam.JacobianFactor` with unit
noise (the program-only ones then held as GTSAM ``HessianFactor``s, :func:`prior_graph`):

* placement prior ``diag(1 / placement_sigma) theta = 0``;
* stationary OU prior of the first point of each feature ``diag(1 / sigma) d = 0``;
* OU link ``diag(1 / (sigma sqrt(1 - a^2))) (d_next - a d) = 0``;
* the measurement rows ``A_T theta + A_d d_i = b`` (k_i rows) of each measured point, two
  neighbours on a feature per factor on ``(theta, d_k, d_{k+1})`` (:func:`factor_groups`):
  constructing a factor from Python costs more than its rows, and the pair adds no fill-in.

The ordering eliminates the deviations along each chain and the pose last, so every
conditional of the Bayes net is ``d_k | d_{k+1}, theta``: no fill-in, linear in N.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import gtsam
import numpy as np

from pathcorr.errors import EstimationError

from .bayes_net import SquareRootBlocks, back_substitute, square_root_blocks
from .model import (
    LinearisedMeasurements,
    Measurements,
    PoseLinearisation,
    Whitening,
    linearise_pose,
    whitening,
)
from .prior import Chain, build_chain, chain_rows
from .problem import EstimationProblem

Kept = TypeVar("Kept")

_UNIT = {m: gtsam.noiseModel.Unit.Create(m) for m in range(1, 13)}


def prior_graph(problem: EstimationProblem, chain: Chain) -> gtsam.GaussianFactorGraph:
    """The factors that do not change between iterations: placement prior and OU chain.

    Built as whitened rows and held in GTSAM's information form (``HessianFactor``, converted
    by GTSAM): its Cholesky elimination forms ``A^T A`` of every row factor it meets, so the
    prior's are formed once per program instead of at every elimination.
    """
    rows = chain_rows(problem, chain)
    zero = np.zeros(6)
    factors = [gtsam.JacobianFactor(problem.n_points, np.diag(1.0 / problem.placement_sigma),
                                    zero, _UNIT[6])]
    factors += [gtsam.JacobianFactor(k, rows.A_first, zero, _UNIT[6]) for k in rows.first.tolist()]
    factors += [gtsam.JacobianFactor(i, Ai, j, Aj, zero, _UNIT[6])
                for i, Ai, j, Aj in zip(rows.src.tolist(), list(rows.A_src), rows.dst.tolist(),
                                        list(rows.A_dst), strict=True)]
    graph = gtsam.GaussianFactorGraph()
    for factor in factors:
        graph.push_back(gtsam.HessianFactor(factor))
    return graph


def elimination_ordering(n_points: int) -> gtsam.Ordering:
    """Chain positions first (0..N-1), the pose (key N) last."""
    ordering = gtsam.Ordering()
    for key in range(n_points + 1):
        ordering.push_back(key)
    return ordering


PROGRAM_FIELDS: tuple[str, ...] = ("p_wobj", "feature", "arclength", "placement_sigma",
                                   "deviation_sigma", "correlation_length")
"""The problem fields that fix the prior graph (the same for every run of a program)."""


@dataclass(frozen=True)
class PriorGraph:
    """The part of the estimation that depends only on the robot program.

    Built once by :func:`prepare_prior` and passed to every run's :func:`estimate`: the
    OU chain, the GTSAM prior graph (placement prior, chain priors and links), the
    elimination ordering and the pose correction's linearisation at the nominal pose
    (``theta = 0``, where every run's first solve linearises). ``program`` holds the fields
    it was built from. It also keeps the
    whitening rows of the last run (:meth:`whitening`): a program measured with one training
    has the same noise model run after run.
    """

    chain: Chain
    graph: gtsam.GaussianFactorGraph
    ordering: gtsam.Ordering
    nominal: PoseLinearisation
    program: tuple[np.ndarray, ...]
    _rows: list[Whitening] = field(default_factory=list, repr=False, compare=False)
    _groups: list[tuple[np.ndarray, FactorGroups]] = field(default_factory=list, repr=False,
                                                           compare=False)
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

    def factor_groups(self, meas: Measurements) -> FactorGroups:
        """:func:`factor_groups` of ``meas``, kept while the measured points stay the same."""
        return _kept(self._groups, meas.index, lambda: factor_groups(meas, self.chain))

    def variable_index(self, graph: gtsam.GaussianFactorGraph,
                       measured: np.ndarray) -> gtsam.VariableIndex:
        """GTSAM's index of ``graph`` (this prior followed by the measurement factors of the
        points ``measured``, :func:`factor_groups` order), kept while the measured points
        stay the same."""
        return _kept(self._index, measured, lambda: gtsam.VariableIndex(graph))

    def check(self, problem: EstimationProblem) -> None:
        """Raise :class:`EstimationError` unless ``problem`` has this prior's program fields."""
        for name, value in zip(PROGRAM_FIELDS, self.program, strict=True):
            if not np.array_equal(getattr(problem, name), value):
                raise EstimationError(f"prepared prior does not fit the problem: {name} "
                                      "differs (prepare_prior(problem) for a new program)")


def _kept(slot: list, measured: np.ndarray, make: Callable[[], Kept]) -> Kept:
    """The value kept in ``slot`` for the measured points ``measured``, or a new one from
    ``make()`` that replaces it (one read of the slot: other threads may replace it too)."""
    kept = slot[0] if slot else None
    if kept is None or not np.array_equal(kept[0], measured):
        kept = (measured, make())
        slot[:] = [kept]
    return kept[1]


def _read_only(pose: PoseLinearisation) -> PoseLinearisation:
    """``pose`` with its arrays made read-only (it is shared by every run of a program)."""
    for array in (pose.theta, pose.c, pose.C):
        array.flags.writeable = False
    return pose


def prepare_prior(problem: EstimationProblem) -> PriorGraph:
    """Build the program-only part of the estimation of ``problem`` (see :class:`PriorGraph`)."""
    chain = build_chain(problem)
    return PriorGraph(chain=chain, graph=prior_graph(problem, chain),
                      ordering=elimination_ordering(problem.n_points),
                      nominal=_read_only(linearise_pose(np.zeros(6), problem.p_wobj)),
                      program=tuple(getattr(problem, name) for name in PROGRAM_FIELDS))


@dataclass(frozen=True)
class FactorGroups:
    """The measured points that share a measurement factor (indices into the M measured points).

    Group g holds ``first[g]`` and, where ``second[g] >= 0``, the next point on its feature
    (the next chain position); ``group`` (M,) is the group of each measured point.
    """

    first: np.ndarray
    second: np.ndarray
    group: np.ndarray


def factor_groups(meas: Measurements, chain: Chain) -> FactorGroups:
    """Pair the measured points along the chain: within each run of consecutive measured
    neighbours on one feature, positions 1-2, 3-4, ...; a point left over stands alone."""
    keys = chain.key[meas.index]
    by_key = np.argsort(keys)
    k = keys[by_key]
    # Sorted positions p, p + 1 are neighbours on one feature (the chain links position
    # k to k + 1 exactly when the next point of its feature follows it).
    pairable = (k[1:] == k[:-1] + 1) & (chain.next_point[chain.order[k[:-1]]] >= 0)
    idx = np.arange(pairable.size)
    starts = pairable & ~np.r_[False, pairable[:-1]]
    run_start = np.maximum.accumulate(np.where(starts, idx, 0)) if idx.size else idx
    take = pairable & ((idx - run_start) % 2 == 0)
    second_of = np.flatnonzero(take) + 1  # sorted positions that join their left neighbour
    alone = np.ones(k.size, dtype=bool)
    alone[second_of] = False
    first = np.flatnonzero(alone)
    second = np.full(first.size, -1, dtype=np.int64)
    joined = ~alone[np.minimum(first + 1, k.size - 1)] & (first + 1 < k.size)
    second[joined] = first[joined] + 1
    group = np.empty(k.size, dtype=np.int64)
    group[first] = np.arange(first.size)
    group[second[joined]] = np.flatnonzero(joined)
    return FactorGroups(first=by_key[first], second=np.where(second >= 0, by_key[second], -1),
                        group=group[np.argsort(by_key)])


def measurement_factors(meas: Measurements, lin: LinearisedMeasurements, chain: Chain,
                        key_T: int, groups: FactorGroups,
                        subset: np.ndarray) -> list[gtsam.JacobianFactor]:
    """Factors of the groups ``subset`` (indices into ``groups``), in ``subset`` order: on
    ``(theta, d_i)`` with the point's ``rows`` whitened rows, or on ``(theta, d_i, d_j)``
    with the pair's rows stacked (``i`` first)."""
    factors: list[gtsam.JacobianFactor | None] = [None] * subset.size
    first, second = groups.first[subset], groups.second[subset]
    rows_a = meas.rows[first]
    rows_b = np.where(second >= 0, meas.rows[second], 0)
    key_a = chain.key[meas.index[first]]
    for pattern in np.unique(rows_a * 7 + rows_b):
        sel = np.flatnonzero(rows_a * 7 + rows_b == pattern)
        ka, kb = divmod(int(pattern), 7)
        a = first[sel]
        A_T = lin.A_T[a, :ka]
        b = lin.b[a, :ka]
        model = _UNIT[ka + kb]
        if kb == 0:
            for slot, At, i, Ai, bi in zip(sel.tolist(), list(A_T), key_a[sel].tolist(),
                                           list(np.ascontiguousarray(lin.A_d[a, :ka])), list(b),
                                           strict=True):
                factors[slot] = gtsam.JacobianFactor(key_T, At, i, Ai, bi, model)
            continue
        c = second[sel]
        A_T = np.concatenate([A_T, lin.A_T[c, :kb]], axis=1)
        b = np.concatenate([b, lin.b[c, :kb]], axis=1)
        A_a = np.zeros((sel.size, ka + kb, 6))
        A_a[:, :ka] = lin.A_d[a, :ka]
        A_c = np.zeros((sel.size, ka + kb, 6))
        A_c[:, ka:] = lin.A_d[c, :kb]
        for slot, At, i, Ai, Ac, bi in zip(sel.tolist(), list(A_T), key_a[sel].tolist(),
                                           list(A_a), list(A_c), list(b), strict=True):
            factors[slot] = gtsam.JacobianFactor(key_T, At, i, Ai, i + 1, Ac, bi, model)
    return factors


@dataclass(frozen=True)
class GraphSolution:
    """Solution of one linear graph and its square-root information (Bayes net).

    Attributes:
        theta: (6,) pose correction vector ``[t, r]``.
        deviations: (N, 6) deviations in the problem's point order.
        bayes_net: GTSAM's eliminated :class:`gtsam.GaussianBayesNet`.
        blocks: its 6x6 blocks (:func:`estimation.bayes_net.square_root_blocks`).
    """

    theta: np.ndarray
    deviations: np.ndarray
    bayes_net: gtsam.GaussianBayesNet
    blocks: SquareRootBlocks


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
    """Eliminate ``graph`` sequentially in ``ordering`` (GTSAM) and back-substitute on the
    Bayes net's blocks.

    ``variable_index`` must be GTSAM's index of a graph with the same factor structure
    (every iteration's graph has the same factors on the same keys in the same order).
    """
    bayes_net = graph.eliminateSequential(ordering, variableIndex=variable_index)
    blocks = square_root_blocks(bayes_net, chain.order.size)
    theta, deviations = back_substitute(blocks, chain)
    return GraphSolution(theta=theta, deviations=deviations, bayes_net=bayes_net, blocks=blocks)
