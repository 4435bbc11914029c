"""Frozen results of feature extraction."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Feature:
    """Features of one profile, sensor frame.

    ``values`` (3,) = (y, z, angle): the feature point (m) and the reference-surface angle
    (rad, in (-pi/2, pi/2]); NaN unless ``ok``. ``reason`` says why not ("" when ok),
    ``rms`` (m) is the rms residual of the inliers to their lines, ``inliers`` their number.
    Quality (docs/sensor.md): ``sigma`` (m) the predicted rms error of the feature point,
    ``angle_sigma`` (rad) of the angle, ``support`` the inliers within 1 mm of the feature
    point; NaN / 0 where the kernel stopped before computing them.
    """

    values: np.ndarray
    ok: bool
    reason: str
    rms: float
    inliers: int
    sigma: float = float("nan")
    angle_sigma: float = float("nan")
    support: int = 0


@dataclass(frozen=True, eq=False)
class FeatureBatch:
    """Features of N profiles: ``values`` (N, 3), ``ok`` (N,), ``reason`` (N,) str,
    ``rms`` (N,) m, ``inliers`` (N,), ``sigma`` (N,) m, ``angle_sigma`` (N,) rad, ``support``
    (N,); row i means what :class:`Feature` means."""

    values: np.ndarray
    ok: np.ndarray
    reason: tuple[str, ...]
    rms: np.ndarray
    inliers: np.ndarray
    sigma: np.ndarray
    angle_sigma: np.ndarray
    support: np.ndarray

    def __len__(self) -> int:
        return int(self.ok.shape[0])

    def __getitem__(self, i: int) -> Feature:
        return Feature(values=self.values[i].copy(), ok=bool(self.ok[i]), reason=self.reason[i],
                       rms=float(self.rms[i]), inliers=int(self.inliers[i]),
                       sigma=float(self.sigma[i]), angle_sigma=float(self.angle_sigma[i]),
                       support=int(self.support[i]))
