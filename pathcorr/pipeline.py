"""The correction pipeline, from profiles and reported poses to per-point corrections.

The same functions run on the simulator, on a live cell through the robot interface, and
on an archived run: they take what a cell reports (profiles, reported poses) and the cell
model, never the truth.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from pathcorr.cell import Cell
from pathcorr.correction import CorrectionModel, apply
from pathcorr.errors import TrainingError
from pathcorr.features import extract, extract_batch
from pathcorr.geometry import correction_between, rotate_correction
from pathcorr.training import PointTraining, train_point

ProfileSource = Callable[[np.ndarray], np.ndarray]
"""``measure(offset (6,)) -> profile (n, 2)`` at one correction point."""


@dataclass(frozen=True)
class Features:
    """Feature values of the N correction points of a run.

    ``values`` (N, 3) in the sensor frame (m, rad), NaN where ``ok`` is False; ``reason``
    says why a feature was not found; ``rms`` (N,) fit residual in m.
    """

    values: np.ndarray
    ok: np.ndarray
    reason: tuple[str, ...]
    rms: np.ndarray


@dataclass(frozen=True)
class PointCorrections:
    """Per-point corrections of one run (paper eq. 7 and 8), (N, 6) each.

    All in each point's training frame (see :class:`pathcorr.cell.CorrectionPoint`):
    ``robot_offset`` is ``x - x0`` at the triggers; rows of points whose feature was not
    found are NaN. :meth:`in_wobj` expresses a result in work-object axes.
    """

    features: Features
    robot_offset: np.ndarray
    eq7: np.ndarray
    eq8: np.ndarray
    R_wobj_train: np.ndarray

    def in_wobj(self, dx_train: np.ndarray) -> np.ndarray:
        """Corrections (N, 6) in training frames -> work-object axes."""
        return np.einsum("nij,nkj->nki", self.R_wobj_train, dx_train.reshape(-1, 2, 3)).reshape(-1, 6)


def _section_kind(cell: Cell, i: int) -> tuple[str, dict]:
    feature = cell.workobject.feature(cell.measurement.points[i].feature)
    return feature.section.kind, dict(feature.section.params)


def extract_features(cell: Cell, profiles: np.ndarray) -> Features:
    """Extract the features of all correction points from their profiles (N, n, 2)."""
    n = len(cell.measurement.points)
    if profiles.shape[0] != n:
        raise TrainingError(f"got {profiles.shape[0]} profiles for {n} correction points")
    values, ok, rms = np.full((n, 3), np.nan), np.zeros(n, bool), np.full(n, np.nan)
    reason = [""] * n
    kinds: dict[str, list[int]] = {}
    for i in range(n):
        kinds.setdefault(_section_kind(cell, i)[0], []).append(i)
    for kind, idx in kinds.items():
        batch = extract_batch(profiles[idx], kind)
        values[idx], ok[idx], rms[idx] = batch.values, batch.ok, batch.rms
        for j, i in enumerate(idx):
            reason[i] = str(batch.reason[j])
    return Features(values, ok, tuple(reason), rms)


def train_cell(cell: Cell, sources: Sequence[ProfileSource]) -> tuple[PointTraining, ...]:
    """Train every correction point (paper sec. 3) from its profile source.

    ``sources[i](offset)`` returns the profile with the robot displaced by ``offset`` from
    point ``i``'s nominal pose. A point whose feature is lost during training raises
    :class:`TrainingError` naming it.
    """
    out = []
    for i, (point, source) in enumerate(zip(cell.measurement.points, sources, strict=True)):
        kind, _ = _section_kind(cell, i)

        def measure(offset: np.ndarray, source: ProfileSource = source, kind: str = kind) -> np.ndarray:
            f = extract(source(offset), kind)
            return f.values if f.ok else np.full(3, np.nan)

        steps = dict(zip(point.dofs, point.steps, strict=True))
        try:
            out.append(train_point(measure, point.dofs, steps))
        except TrainingError as exc:
            raise TrainingError(f"correction point {point.name}: {exc}") from exc
    return tuple(out)


def correct_run(cell: Cell, model: CorrectionModel, profiles: np.ndarray,
                T_wobj_tcp_reported: np.ndarray) -> PointCorrections:
    """Corrections of one run from its profiles (N, n, 2) and reported TCP poses (N, 4, 4)."""
    features = extract_features(cell, profiles)
    points = cell.measurement.points
    R = np.stack([p.R_wobj_train for p in points])
    offsets = np.stack([
        rotate_correction(p.R_wobj_train.T, correction_between(p.T_wobj_tcp, T))
        for p, T in zip(points, T_wobj_tcp_reported, strict=True)
    ])
    s = features.values
    return PointCorrections(features, offsets, apply(model, s), apply(model, s, offsets), R)
