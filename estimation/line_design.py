"""Choosing a station's re-finds: experiment design on the pose covariance.

For a set of candidate re-finds (feature point, kind, rows, noise) the station's pose
information is :func:`estimation.line.pose_information` (rows whitened by their noise and
the carried shape's uncertainty); the posterior pose covariance is
``(diag(placement_sigma)^-2 + I)^-1``. The choice is greedy D-optimal: each step adds the
candidate that most increases ``log det`` of the posterior information in fixture-prior
units (so metres and radians do not compete), which names the weakest direction first.
The result reports, for every count, the pose 1-sigma and the predicted RMS 1-sigma of the
pose part of the correction at given points (the accuracy the station's robots can expect,
before their own accuracy).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .line import RefindSet, StationPrior, pose_information, prepare_station
from .line_shape import CarriedShape
from .model import pose_correction_jacobian


@dataclass(frozen=True)
class RefindPlan:
    """The greedy order of the candidates and what each count achieves.

    Attributes:
        order: (k,) candidate indices in the order chosen.
        pose_sigma: (k, 6) [m, rad] the pose 1-sigma with the first ``i + 1`` re-finds.
        point_sigma: (k,) m RMS over the evaluation points of the pose part's 3-D 1-sigma.
        unseen: (k,) number of directions the first ``i + 1`` re-finds see less than the fixture.
    """

    order: np.ndarray
    pose_sigma: np.ndarray
    point_sigma: np.ndarray
    unseen: np.ndarray


def _point_sigma(T_cov: np.ndarray, p_eval: np.ndarray) -> float:
    C = pose_correction_jacobian(np.zeros(6), p_eval)[:, :3, :]
    return float(np.sqrt(np.mean(np.einsum("nij,jk,nik->n", C, T_cov, C))))


def plan_refinds(shape: CarriedShape, candidates: RefindSet, placement_sigma: np.ndarray,
                 count: int, p_eval: np.ndarray) -> RefindPlan:
    """Greedily choose up to ``count`` of ``candidates`` (module docstring).

    ``p_eval`` (Q, 3) m: the points whose predicted accuracy is reported (e.g. the station's
    application points' feature points).
    """
    prior: StationPrior = prepare_station(shape, candidates)
    sigma = np.asarray(placement_sigma, dtype=float)
    D = np.diag(sigma)
    chosen: list[int] = []
    pose_sigma, point_sigma, unseen = [], [], []
    for _ in range(min(count, len(candidates.names))):
        best, best_value = -1, -np.inf
        for j in range(len(candidates.names)):
            if j in chosen:
                continue
            info = D @ pose_information(prior, np.array(chosen + [j])) @ D
            value = float(np.linalg.slogdet(np.eye(6) + info)[1])
            if value > best_value:
                best, best_value = j, value
        chosen.append(best)
        info = pose_information(prior, np.array(chosen))
        cov = np.linalg.inv(np.diag(sigma**-2.0) + info)
        pose_sigma.append(np.sqrt(np.diag(cov)))
        point_sigma.append(_point_sigma(cov, p_eval))
        unseen.append(int(np.sum(np.linalg.eigvalsh(D @ info @ D) < 1.0)))
    return RefindPlan(np.array(chosen), np.array(pose_sigma), np.array(point_sigma), np.array(unseen))
