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
    """

    values: np.ndarray
    ok: bool
    reason: str
    rms: float
    inliers: int


@dataclass(frozen=True, eq=False)
class FeatureBatch:
    """Features of N profiles: ``values`` (N, 3), ``ok`` (N,), ``reason`` (N,) str,
    ``rms`` (N,) m, ``inliers`` (N,); row i means what :class:`Feature` means."""

    values: np.ndarray
    ok: np.ndarray
    reason: tuple[str, ...]
    rms: np.ndarray
    inliers: np.ndarray

    def __len__(self) -> int:
        return int(self.ok.shape[0])

    def __getitem__(self, i: int) -> Feature:
        return Feature(values=self.values[i].copy(), ok=bool(self.ok[i]), reason=self.reason[i],
                       rms=float(self.rms[i]), inliers=int(self.inliers[i]))
