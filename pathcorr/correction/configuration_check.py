"""Training and run in the same robot configuration, or the point's measurement is not trusted.

Paper eq. 8 cancels the measurement robot's kinematic errors between a point's training
and its run only when both reach the point with the same joints' branch: a point trained
in one configuration (shoulder, elbow, wrist, turns) and measured in another sees other
errors, silently. Such a point is flagged :data:`CONFIG_CHANGED` and treated as a failed
point: its feature is marked not found with that reason, so the joint estimate fills it
from its neighbours with an honest sigma and no table row relying on it goes out ``ok``
(the pipeline's path for a missing feature, :class:`pathcorr.correction.pipeline.Features`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pathcorr.correction.pipeline import Features
from pathcorr.kinematics.configuration import Configuration

CONFIG_CHANGED = "config-changed"
"""The feature reason of a point whose run configuration differs from its training's."""


def changed_points(trained: Sequence[Configuration | None],
                   run: Sequence[Configuration | None]) -> np.ndarray:
    """Which points (N,) bool were run in another branch (shoulder, elbow, wrist) than they
    were trained in.

    A point whose training or run configuration is unknown (None: not reported) cannot be
    compared and is not flagged. Turns are not compared: a joint a full turn away puts every
    link where it was, so the arm meets the point with the same kinematic errors and eq. 8
    still cancels them (flagging it would throw a good measurement away).
    """
    if len(trained) != len(run):
        raise ValueError(f"{len(trained)} trained configurations for {len(run)} run configurations")
    return np.array([t is not None and r is not None and t.flags != r.flags
                     for t, r in zip(trained, run, strict=True)], dtype=bool)


def mark_failed(features: Features, failed: np.ndarray, reason: str) -> Features:
    """``features`` with the points ``failed`` (N,) bool marked not found because of ``reason``."""
    failed = np.asarray(failed, dtype=bool)
    if not np.any(failed):
        return features
    values = np.where(failed[:, None], np.nan, features.values)
    reasons = tuple(reason if f else r for f, r in zip(failed, features.reason, strict=True))
    return Features(values, features.ok & ~failed, reasons, features.rms)
