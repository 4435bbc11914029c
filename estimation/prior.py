"""The correlation prior of the local deviations along a feature (Ornstein-Uhlenbeck).

Each of the six components of the deviation ``d(s)`` along one feature is an independent
stationary Gauss-Markov process in arclength ``s`` (m) with covariance

    cov(d_c(s), d_c(s')) = sigma_c^2 exp(-|s - s'| / L)                     (:func:`ou_correlation`)

It is first-order Markov, so the prior of the points of a feature sorted by arclength is
exactly the chain (:func:`build_chain`)

    d_first ~ N(0, sigma^2),   d_next = a d + w,   a = exp(-ds / L),   var(w) = sigma^2 (1 - a^2)

and a point between two neighbours ``l`` and ``r`` depends on the rest only through them
(:func:`bridge`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import EstimationProblem


def ou_correlation(s_a: np.ndarray, s_b: np.ndarray, length: float) -> np.ndarray:
    """Correlation matrix ``exp(-|s_a[i] - s_b[j]| / length)`` (A, B) of arclengths (m)."""
    return np.exp(-np.abs(np.subtract.outer(s_a, s_b)) / length)


@dataclass(frozen=True)
class Chain:
    """The Markov chain of the deviations (point indices in the problem's order).

    Attributes:
        order: (N,) point indices sorted by (feature, arclength); position in this array is
            the point's chain position (its elimination position; GTSAM variable
            ``position // 2``, :mod:`estimation.graph`).
        position: (N,) chain position of each point (inverse of ``order``).
        next_point: (N,) index of the next point on the same feature, -1 for the last.
        link_a: (N,) ``a = exp(-ds / L)`` to the next point, 0 where there is none.
    """

    order: np.ndarray
    position: np.ndarray
    next_point: np.ndarray
    link_a: np.ndarray

    @property
    def first(self) -> np.ndarray:
        """(N,) bool: the point is the first of its feature (carries the stationary prior)."""
        first = np.ones(self.order.size, dtype=bool)
        first[self.next_point[self.next_point >= 0]] = False
        return first


def build_chain(problem: EstimationProblem) -> Chain:
    """Sort the points along their features and compute the OU link coefficients."""
    order = np.lexsort((problem.arclength, problem.feature))
    position = np.empty_like(order)
    position[order] = np.arange(order.size)
    linked = np.diff(problem.feature[order]) == 0
    next_point = np.full(order.size, -1, dtype=np.int64)
    next_point[order[:-1][linked]] = order[1:][linked]
    ds = problem.arclength[order[1:]] - problem.arclength[order[:-1]]
    length = problem.length_of(problem.feature[order[:-1]])
    link_a = np.zeros(order.size)
    link_a[order[:-1][linked]] = np.exp(-ds[linked] / length[linked])
    return Chain(order=order, position=position, next_point=next_point, link_a=link_a)


@dataclass(frozen=True)
class Bridge:
    """Coefficients of a deviation at a query arclength given its two neighbours.

    ``d(s) = k_left d_left + k_right d_right + e``, ``e ~ N(0, q diag(sigma^2))``
    independent of the data. A missing neighbour has coefficient 0 (index -1).
    """

    left: np.ndarray
    right: np.ndarray
    k_left: np.ndarray
    k_right: np.ndarray
    q: np.ndarray


def bridge(problem: EstimationProblem, chain: Chain, feature: np.ndarray,
           arclength: np.ndarray) -> Bridge:
    """OU bridge (or one-sided extrapolation, or the prior) for query points (Q,).

    Between neighbours at distances ``u`` (left) and ``v`` (right) with ``a_l = exp(-u/L)``,
    ``a_r = exp(-v/L)``: ``k_left = a_l (1 - a_r^2) / (1 - a_l^2 a_r^2)``, ``k_right``
    symmetric, ``q = (1 - a_l^2)(1 - a_r^2) / (1 - a_l^2 a_r^2)``. Beyond the last point:
    ``k = a``, ``q = 1 - a^2``. On a feature without points: ``k = 0``, ``q = 1``.
    """
    feature = np.asarray(feature, dtype=np.int64)
    arclength = np.asarray(arclength, dtype=float)
    sorted_feature = problem.feature[chain.order]
    sorted_s = problem.arclength[chain.order]
    start = np.searchsorted(sorted_feature, feature, side="left")
    stop = np.searchsorted(sorted_feature, feature, side="right")
    pos = np.empty(feature.size, dtype=np.int64)
    for f in np.unique(feature):
        sel = feature == f
        lo, hi = start[sel][0], stop[sel][0]
        pos[sel] = lo + np.searchsorted(sorted_s[lo:hi], arclength[sel], side="right")
    has_left = pos > start
    has_right = pos < stop
    left = np.where(has_left, chain.order[np.maximum(pos - 1, 0)], -1)
    right = np.where(has_right, chain.order[np.minimum(pos, chain.order.size - 1)], -1)
    length = problem.length_of(feature)
    u = np.where(has_left, arclength - sorted_s[np.maximum(pos - 1, 0)], np.inf)
    v = np.where(has_right, sorted_s[np.minimum(pos, chain.order.size - 1)] - arclength, np.inf)
    a_l, a_r = np.exp(-u / length), np.exp(-v / length)
    den = 1.0 - a_l**2 * a_r**2
    return Bridge(left=left, right=right,
                  k_left=a_l * (1.0 - a_r**2) / den, k_right=a_r * (1.0 - a_l**2) / den,
                  q=(1.0 - a_l**2) * (1.0 - a_r**2) / den)


@dataclass(frozen=True)
class ChainRows:
    """Whitened rows of the chain prior, in chain positions, zero right-hand side.

    Attributes:
        first: (F,) positions of the first point of each feature, rows ``A_first d = 0``.
        A_first: (6, 6) ``diag(1 / sigma)``.
        src, dst: (L,) positions of each link's point and of the next point on its feature.
        A_src, A_dst: (L, 6, 6) link rows ``A_src d_src + A_dst d_dst = 0``:
            ``diag(1 / (sigma sqrt(1 - a^2))) (d_dst - a d_src)``.
    """

    first: np.ndarray
    A_first: np.ndarray
    src: np.ndarray
    dst: np.ndarray
    A_src: np.ndarray
    A_dst: np.ndarray


def chain_rows(problem: EstimationProblem, chain: Chain) -> ChainRows:
    """The OU chain prior of ``problem`` as whitened rows."""
    sigma = problem.deviation_sigma
    src = np.flatnonzero(chain.next_point >= 0)
    a = chain.link_a[src]
    A_dst = (1.0 / (sigma[None, :] * np.sqrt(1.0 - a**2)[:, None]))[:, :, None] * np.eye(6)
    return ChainRows(first=chain.position[chain.first], A_first=np.diag(1.0 / sigma),
                     src=chain.position[src], dst=chain.position[chain.next_point[src]],
                     A_src=-a[:, None, None] * A_dst, A_dst=A_dst)
