"""The linear Gaussian factor graph of one Gauss-Newton step, built and solved by GTSAM.

Variables: two chain positions' deviations per GTSAM variable and the pose correction vector
``theta`` last (:mod:`estimation.keys`), plain vectors in the project's
``[x, y, z, rx, ry, rz]`` / ``[t, r]`` order (no Pose3 tangent is involved). All factors are
whitened rows with unit noise, the program-only ones held as GTSAM ``HessianFactor``s
(:func:`prior_graph`):

* placement prior ``diag(1 / placement_sigma) theta = 0``;
* stationary OU prior of the first point of each feature ``diag(1 / sigma) d = 0``;
* OU link ``diag(1 / (sigma sqrt(1 - a^2))) (d_next - a d) = 0``;
* the measurement rows ``A_T theta + A_d d_i = b`` (k_i rows) of the measured points, up to
  four neighbouring positions per ``JacobianFactor`` (:mod:`estimation.factors`).

The ordering eliminates the deviations along each chain and the pose last, so every
conditional of the Bayes net is, per position, ``d_k | d_{k+1}, theta``: no fill-in, linear
in N.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import gtsam
import numpy as np

from pathcorr.errors import EstimationError

from .bayes_net import SquareRootBlocks, back_substitute, square_root_blocks
from .factors import FactorGroups, factor_groups
from .keys import UNIT, embed, pose_key, variable_dim, variable_of
from .linearised import PoseLinearisation, linearise_pose
from .model import Measurements, Whitening, whitening
from .prior import Chain, build_chain, chain_rows
from .problem import EstimationProblem

Kept = TypeVar("Kept")


def prior_graph(problem: EstimationProblem, chain: Chain) -> gtsam.GaussianFactorGraph:
    """The factors that do not change between iterations: placement prior and OU chain.

    Built as whitened rows and held in GTSAM's information form (``HessianFactor``, converted
    by GTSAM): its Cholesky elimination forms ``A^T A`` of every row factor it meets, so the
    prior's are formed once per program instead of at every elimination.
    """
    n = problem.n_points
    rows = chain_rows(problem, chain)
    zero = np.zeros(6)
    factors = [gtsam.JacobianFactor(pose_key(n), np.diag(1.0 / problem.placement_sigma), zero,
                                    UNIT[6])]
    first = embed(np.broadcast_to(rows.A_first, (rows.first.size, 6, 6)), rows.first)
    for k, A, d in zip(variable_of(rows.first).tolist(), list(first),
                       variable_dim(variable_of(rows.first), n).tolist(), strict=True):
        factors.append(gtsam.JacobianFactor(k, A[:, :d], zero, UNIT[6]))
    src, dst = embed(rows.A_src, rows.src), embed(rows.A_dst, rows.dst)
    i, j = variable_of(rows.src), variable_of(rows.dst)
    for ki, kj, Ai, Aj, di, dj in zip(i.tolist(), j.tolist(), list(src), list(dst),
                                      variable_dim(i, n).tolist(), variable_dim(j, n).tolist(),
                                      strict=True):
        if ki == kj:
            factors.append(gtsam.JacobianFactor(ki, (Ai + Aj)[:, :di], zero, UNIT[6]))
        else:
            factors.append(gtsam.JacobianFactor(ki, Ai[:, :di], kj, Aj[:, :dj], zero, UNIT[6]))
    graph = gtsam.GaussianFactorGraph()
    for factor in factors:
        graph.push_back(gtsam.HessianFactor(factor))
    return graph


def elimination_ordering(n_points: int) -> gtsam.Ordering:
    """The deviation variables in chain order, the pose last."""
    ordering = gtsam.Ordering()
    for key in range(pose_key(n_points) + 1):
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
    it was built from. It also keeps what the last run's measured points and noise model
    fixed (whitening rows, factor groups, GTSAM's ``VariableIndex``): a program measured with
    one training has them run after run.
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
        """:func:`estimation.factors.factor_groups` of ``meas``, kept while the measured
        points stay the same."""
        return _kept(self._groups, meas.index, lambda: factor_groups(meas, self.chain))

    def variable_index(self, graph: gtsam.GaussianFactorGraph,
                       measured: np.ndarray) -> gtsam.VariableIndex:
        """GTSAM's index of ``graph`` (this prior followed by the measurement factors of the
        points ``measured``, in :func:`estimation.factors.factor_groups` order), kept while
        the measured points stay the same."""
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
