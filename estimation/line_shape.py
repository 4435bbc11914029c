"""The carried shape: the measurement station's local deviations as a downstream station sees them.

At the measurement station the joint estimate gives the posterior of the pose correction
``theta_0`` and of the local deviations ``d`` at the correction points. The work object then
moves on and is clamped again: its pose there is new (a new ``theta``, independent of
``theta_0``), while its shape travels with it. What a downstream station carries is the
*marginal* of the deviations (``theta_0`` integrated out) plus the shape change since the
measurement, an OU field ``e`` along each feature (1-sigma ``deformation_sigma``, correlation
length ``deformation_length``, independent of everything measured):

    g(s) = d(s) + e(s),   d(s) = k_l d_l + k_r d_r + b(s)   (OU bridge, :func:`estimation.prior.bridge`)

All covariances are exact for the linearised model of the measurement estimate:

* ``cov(d_l, d_r)`` for any two correction points from the joint blocks alone: given
  ``theta_0`` the posterior of the deviations is a Gauss-Markov chain along each feature (the
  prior is one, and every measurement factor touches ``theta_0`` and one point), so with the
  conditional blocks ``P_k = Sigma_kk - Sigma_kT Sigma_TT^-1 Sigma_Tk`` and
  ``N_k = Sigma_k,k+1 - Sigma_kT Sigma_TT^-1 Sigma_T,k+1``

      Sigma_{k,b|T} = N_k P_{k+1}^-1 Sigma_{k+1,b|T}           (k < b)
      Sigma_{k,b|T} = N_{k-1}^T P_{k-1}^-1 Sigma_{k-1,b|T}     (k > b)

  (zero between features) and ``Sigma_{a,b} = Sigma_{a,b|T} + Sigma_aT Sigma_TT^-1 Sigma_Tb``;
* the bridge terms ``b`` of two queries are correlated only inside one interval between
  correction points (the prior OU conditioned on the interval's ends);
* the deformation adds ``sigma_e^2 exp(-|s_a - s_b| / L_e)`` on one feature.

Units: m, rad; work-object axes; 6-vectors ``[x, y, z, rx, ry, rz]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .blocks6 import mul
from .estimate import Estimate
from .prior import Bridge, bridge, ou_correlation


@dataclass(frozen=True)
class ShapePoints:
    """Query points on the features: ``feature`` (Q,) int, ``arclength`` (Q,) m, their bridge."""

    feature: np.ndarray
    arclength: np.ndarray
    bridge: Bridge


def _conditional_blocks(est: Estimate) -> tuple[np.ndarray, np.ndarray]:
    """``P`` (N, 6, 6) and ``N`` (N, 6, 6): the deviations' posterior blocks given ``theta_0``."""
    joint = est.joint
    TT_inv_Td = np.linalg.solve(joint.T, np.swapaxes(joint.dT, 1, 2))  # (N, 6, 6): S_TT^-1 S_Td
    P = joint.dd - joint.dT @ TT_inv_Td
    nxt = est.chain.next_point
    N = np.zeros_like(P)
    has = nxt >= 0
    N[has] = joint.d_next[has] - joint.dT[has] @ TT_inv_Td[nxt[has]]
    return 0.5 * (P + np.swapaxes(P, 1, 2)), N


def _gains(P: np.ndarray, N: np.ndarray, next_point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Walking gains (N, 6, 6): ``up[k] = N_k P_next^-1`` (towards the start), ``down[k] = N_k^T P_k^-1``."""
    up, down = np.zeros_like(P), np.zeros_like(P)
    has = next_point >= 0
    up[has] = np.swapaxes(np.linalg.solve(P[next_point[has]], np.swapaxes(N[has], 1, 2)), 1, 2)
    down[has] = np.swapaxes(np.linalg.solve(P[has], N[has]), 1, 2)
    return up, down


@numba.njit(cache=True)
def _walk(order: np.ndarray, at: np.ndarray, P: np.ndarray, up: np.ndarray, down: np.ndarray,
          cols: np.ndarray) -> np.ndarray:
    """``Sigma_{k,b|T}`` (n_f, B, 6, 6) along one feature (points ``order``) for the columns at
    feature positions ``at`` (B,) of points ``cols`` (B,)."""
    n, nb = order.size, at.size
    out = np.zeros((n, nb, 6, 6))
    for c in range(nb):
        out[at[c], c] = P[cols[c]]
        for k in range(at[c] - 1, -1, -1):  # out is zero: mul's "+=" is "="
            mul(out[k, c], up[order[k]], out[k + 1, c], 1.0)
        for k in range(at[c] + 1, n):
            mul(out[k, c], down[order[k - 1]], out[k - 1, c], 1.0)
    return out


@dataclass(frozen=True)
class CarriedShape:
    """The shape a downstream station carries (see the module docstring).

    Attributes:
        estimate: the measurement station's joint estimate.
        deformation_sigma: (6,) [m, rad] 1-sigma of the shape change since the measurement.
        deformation_length: m, its correlation length along a feature.
    """

    estimate: Estimate
    deformation_sigma: np.ndarray
    deformation_length: float
    _P: np.ndarray
    _up: np.ndarray
    _down: np.ndarray

    def points(self, feature: np.ndarray, arclength: np.ndarray) -> ShapePoints:
        """Query points (Q,) on features (indices of the measurement problem's features)."""
        feature = np.atleast_1d(np.asarray(feature, dtype=np.int64))
        arclength = np.atleast_1d(np.asarray(arclength, dtype=float))
        est = self.estimate
        return ShapePoints(feature, arclength, bridge(est.problem, est.chain, feature, arclength))

    def mean(self, q: ShapePoints) -> np.ndarray:
        """E[g] (Q, 6) at the query points (the deformation has mean zero)."""
        br, dev = q.bridge, self.estimate.deviations
        return (br.k_left[:, None] * dev[np.maximum(br.left, 0)]
                + br.k_right[:, None] * dev[np.maximum(br.right, 0)])

    def marginal(self, q: ShapePoints) -> np.ndarray:
        """cov(g) (Q, 6, 6) at each query point (neighbour blocks of the joint estimate)."""
        est, br = self.estimate, q.bridge
        joint = est.joint
        left, right = np.maximum(br.left, 0), np.maximum(br.right, 0)
        k_l, k_r = br.k_left[:, None, None], br.k_right[:, None, None]
        cross = joint.d_next[left] * (k_l * k_r)
        return (k_l**2 * joint.dd[left] + k_r**2 * joint.dd[right] + cross + np.swapaxes(cross, 1, 2)
                + br.q[:, None, None] * np.diag(est.problem.deviation_sigma**2)
                + np.diag(self.deformation_sigma**2))

    def columns(self, cols: np.ndarray) -> np.ndarray:
        """``cov(d_k, d_b)`` (N, B, 6, 6) of every correction point ``k`` with the points ``cols`` (B,)."""
        est = self.estimate
        joint, chain, feature = est.joint, est.chain, est.problem.feature
        cols = np.asarray(cols, dtype=np.int64)
        TT_inv_Td = np.linalg.solve(joint.T, np.swapaxes(joint.dT[cols], 1, 2))  # (B, 6, 6)
        out = np.einsum("kij,bjl->kbil", joint.dT, TT_inv_Td)  # through theta_0, all pairs
        for f in np.unique(feature[cols]):
            on = np.flatnonzero(feature[cols] == f)
            order = chain.order[feature[chain.order] == f]  # the feature's points in chain order
            at = np.searchsorted(chain.position[order], chain.position[cols[on]])
            block = _walk(order, at, self._P, self._up, self._down, cols[on])
            out[order[:, None], on[None, :]] += block
        return out

    def neighbours(self, b: ShapePoints) -> tuple[np.ndarray, np.ndarray]:
        """The correction points next to ``b`` (nb,) and their :meth:`columns` (N, nb, 6, 6)."""
        bb = b.bridge
        nb = np.unique(np.concatenate([bb.left[bb.left >= 0], bb.right[bb.right >= 0]]))
        return nb, self.columns(nb)

    def cross(self, a: ShapePoints, b: ShapePoints,
              cache: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """``cov(g_a, g_b)`` (A, B, 6, 6) between two sets of query points (B small).

        ``cache``: :meth:`neighbours` of ``b`` or of a superset of ``b``'s points.
        """
        est = self.estimate
        ba, bb = a.bridge, b.bridge
        out = np.zeros((a.feature.size, b.feature.size, 6, 6))
        nb, col = self.neighbours(b) if cache is None else cache
        if nb.size:
            slot = np.searchsorted(nb, np.maximum(np.stack([bb.left, bb.right]), 0))  # (2, B)
            k_b = np.stack([np.where(bb.left >= 0, bb.k_left, 0.0), np.where(bb.right >= 0, bb.k_right, 0.0)])
            k_a = np.stack([np.where(ba.left >= 0, ba.k_left, 0.0), np.where(ba.right >= 0, ba.k_right, 0.0)])
            pts_a = np.maximum(np.stack([ba.left, ba.right]), 0)
            for x in range(2):
                for y in range(2):
                    out += ((k_a[x][:, None] * k_b[y][None, :])[:, :, None, None]
                            * col[pts_a[x][:, None], slot[y][None, :]])
        same = a.feature[:, None] == b.feature[None, :]
        length = est.problem.length_of(a.feature)[:, None]
        interval = same & (ba.left[:, None] == bb.left[None, :]) & (ba.right[:, None] == bb.right[None, :])
        if interval.any():
            s_point = est.problem.arclength
            for i, j in zip(*np.nonzero(interval), strict=True):
                ends = [s_point[e] for e in (ba.left[i], ba.right[i]) if e >= 0]
                out[i, j] += (_bridge_covariance(a.arclength[i], b.arclength[j], np.array(ends),
                                                 float(length[i, 0]))
                              * np.diag(est.problem.deviation_sigma**2))
        deform = np.where(same, ou_correlation(a.arclength, b.arclength, self.deformation_length), 0.0)
        return out + deform[:, :, None, None] * np.diag(self.deformation_sigma**2)


def _bridge_covariance(s_a: float, s_b: float, ends: np.ndarray, length: float) -> float:
    """Correlation-scale covariance of the OU at ``s_a``, ``s_b`` given its values at ``ends``."""
    k_ab = float(np.exp(-abs(s_a - s_b) / length))
    if ends.size == 0:
        return k_ab
    k_ae = ou_correlation(np.array([s_a]), ends, length)[0]
    k_be = ou_correlation(np.array([s_b]), ends, length)[0]
    K = ou_correlation(ends, ends, length)
    return k_ab - float(k_ae @ np.linalg.solve(K, k_be))


def carry_shape(est: Estimate, deformation_sigma: np.ndarray, deformation_length: float) -> CarriedShape:
    """The shape that ``est`` (the measurement station's joint estimate) hands down the line.

    ``deformation_sigma`` (6,) [m, rad] is the accumulated 1-sigma of the shape change up to
    the station that carries it, ``deformation_length`` (m) its correlation length.
    """
    P, N = _conditional_blocks(est)
    up, down = _gains(P, N, est.chain.next_point)
    return CarriedShape(est, np.asarray(deformation_sigma, dtype=float), float(deformation_length),
                        P, up, down)
