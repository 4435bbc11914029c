"""Training and run in the same robot configuration, or the point's measurement is not trusted.

Paper eq. 8 cancels the measurement robot's kinematic errors between a point's training
and its run only when both reach the point with the same joints' branch: a point trained
in one configuration (shoulder, elbow, wrist, turns) and measured in another sees other
errors, silently. Such a point is flagged :data:`CONFIG_CHANGED` and treated as a failed
point: the station hands it to the pipeline as failed with that reason
(:func:`pathcorr.correction.isolation.mark_failed`), so the joint estimate fills it from its
neighbours with an honest sigma and no table row relying on it goes out ``ok``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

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
