"""Per-point corrections from measured features (paper sec. 4, eq. 6-8).

For a trained point, measured features s (m,) and the robot's displacement
``robot_offset = x - x0`` (6,) from the nominal pose at the trigger (approximate positioning;
m, rad, training frame) give the correction 6-vector ``[x, y, z, rx, ry, rz]``::

    dx = J (s0 - s) + P (x - x0)          (eq. 8; eq. 7 without the second term)

P keeps the trained DOFs and, of those, the part the sensor sees (``J S``; the identity at
full rank). So untrained DOFs come back exactly 0, and the robot's displacement along an
untrained or unobservable direction never leaks into a correction. Sign: a feature displaced
by delta seen from ``x0 + offset`` gives ``s = s0 + S (offset - delta)``, hence dx = delta.

A whole run is one :class:`CorrectionModel` (built once per training set) and one einsum in
:func:`apply`; :func:`correct` is the same computation for a single point. Points whose
features are not finite come back as NaN rows: flagged, never a made-up number.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pathcorr.correction.training import PointTraining
from pathcorr.errors import EstimationError
from pathcorr.geometry import dof_indices


def _check_shape(name: str, a: np.ndarray, expected: tuple[int, ...], meaning: str) -> None:
    if a.shape != expected:
        raise EstimationError(f"{name} has shape {a.shape}; expected {expected} ({meaning})")


@dataclass(frozen=True, eq=False)
class CorrectionModel:
    """Stacked trainings of N points, padded to 6 DOFs and m_max sensor values.

    Attributes:
        J: (N, 6, m_max) Jacobians, zero rows for untrained DOFs, zero padded columns.
        P: (N, 6, 6) robot-offset projectors (trained and observable part; zero elsewhere).
        s0: (N, m_max) nominal feature values, zero padded.
        dof_mask: (N, 6) True for trained DOFs.
        value_mask: (N, m_max) True for a point's real sensor values (False = padding).
        observed: (N, 6) True for trained DOFs that carry information: not unobservable or
            ill-conditioned (:attr:`PointTraining.ill_posed_dofs`); ``dof_mask`` if None.
            Elsewhere a correction's value is no measurement (the joint estimate leaves it out).
        steps: (N, 6) each trained DOF's largest elemental move (m, rad; 0 untrained), or
            None: the trained range of :func:`range_ratio`.
    """

    J: np.ndarray
    P: np.ndarray
    s0: np.ndarray
    dof_mask: np.ndarray
    value_mask: np.ndarray
    gain: np.ndarray = field(init=False, repr=False)
    """(N, 6, m_max + 6) ``[J | P]``, applied to ``[s0 - s, x - x0]`` in one einsum."""
    observed: np.ndarray | None = None
    steps: np.ndarray | None = None

    def __post_init__(self) -> None:
        J = np.asarray(self.J, dtype=float)
        if J.ndim != 3 or J.shape[1] != 6:
            raise EstimationError(f"J must have shape (N, 6, m); got {J.shape}")
        n, _, m = J.shape
        arrays = {"J": J}
        for name, shape, dtype in (("P", (n, 6, 6), float), ("s0", (n, m), float),
                                   ("dof_mask", (n, 6), bool), ("value_mask", (n, m), bool)):
            arrays[name] = np.array(getattr(self, name), dtype=dtype)
            _check_shape(name, arrays[name], shape, f"{n} points, {m} sensor values")
        arrays["observed"] = arrays["dof_mask"].copy() if self.observed is None else (
            np.array(self.observed, dtype=bool) & arrays["dof_mask"])
        _check_shape("observed", arrays["observed"], (n, 6), f"{n} points, 6 DOFs")
        if self.steps is not None:
            arrays["steps"] = np.array(self.steps, dtype=float)
            _check_shape("steps", arrays["steps"], (n, 6), f"{n} points, 6 DOFs")
        arrays["gain"] = np.concatenate([arrays["J"], arrays["P"]], axis=2)
        for name, a in arrays.items():
            a = np.array(a)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n_points(self) -> int:
        """Number of points N."""
        return self.J.shape[0]

    @classmethod
    def from_trainings(cls, trainings: Sequence[PointTraining | None]) -> CorrectionModel:
        """Stack the trainings of a run's points (any mix of DOFs and sensor value counts).

        ``None`` is an untrained point (its training failed): its nominal values are NaN, so
        its correction is always a NaN row (no measurement).
        """
        if not any(t is not None for t in trainings):
            raise EstimationError("a correction model needs at least one trained point")
        n, m = len(trainings), max(t.S.shape[0] for t in trainings if t is not None)
        J = np.zeros((n, 6, m))
        P = np.zeros((n, 6, 6))
        s0 = np.zeros((n, m))
        dof_mask = np.zeros((n, 6), dtype=bool)
        value_mask = np.zeros((n, m), dtype=bool)
        observed = np.zeros((n, 6), dtype=bool)
        steps = np.zeros((n, 6))
        for i, t in enumerate(trainings):
            if t is None:
                s0[i], value_mask[i] = np.nan, True
                continue
            axes = dof_indices(t.dofs)
            mi = t.S.shape[0]
            J[i, axes, :mi] = t.J
            P[i, axes[:, None], axes] = t.observable_projector
            s0[i, :mi] = t.s0
            dof_mask[i, axes] = True
            steps[i, axes] = t.steps
            value_mask[i, :mi] = True
            observed[i, dof_indices(tuple(d for d in t.dofs if d not in t.ill_posed_dofs))] = True
        return cls(J=J, P=P, s0=s0, dof_mask=dof_mask, value_mask=value_mask, observed=observed,
                   steps=steps)


def apply(
    model: CorrectionModel, s_meas: np.ndarray, robot_offsets: np.ndarray | None = None
) -> np.ndarray:
    """Corrections (N, 6) ``[x, y, z, rx, ry, rz]`` (m, rad, training frame) of a run.

    Args:
        model: the run's :class:`CorrectionModel`.
        s_meas: (N, m_max) measured feature values; padding entries are ignored. A point with
            a non-finite value gets a NaN row.
        robot_offsets: (N, 6) robot displacement ``x - x0`` at each trigger (m, rad), or None
            for the paper's eq. 7 (robot exactly at the nominal pose). Entries of untrained
            DOFs are ignored; a non-finite entry of a trained DOF gives a NaN row.
    """
    n, m = model.s0.shape
    s_meas = np.asarray(s_meas, dtype=float)
    _check_shape("s_meas", s_meas, (n, m), "one row of sensor values per point")
    offsets = np.zeros((n, 6)) if robot_offsets is None else np.asarray(robot_offsets, float)
    _check_shape("robot_offsets", offsets, (n, 6), "one x - x0 per point, m and rad")
    u = np.concatenate([np.where(model.value_mask, model.s0 - s_meas, 0.0),
                        np.where(model.dof_mask, offsets, 0.0)], axis=1)
    bad = ~np.all(np.isfinite(u), axis=1)
    u[bad] = 0.0
    dx = np.where(model.dof_mask, np.einsum("nij,nj->ni", model.gain, u), 0.0)
    dx[bad] = np.nan
    return dx


BEYOND_TRAINING: float = 1.0
"""Largest excursion, in training steps, inside the trained range (the elemental moves reach
one step): beyond it a point is flagged ``beyond-training``, its linear model extrapolated
(docs/estimation.md, "Beyond the trained range")."""

EXTRAPOLATION_LIMIT: float = 3.0
"""Largest excursion, in training steps, whose measurement the estimate still uses: beyond it
the point fails (:func:`pathcorr.correction.isolation.gate_range`) and is filled from its
neighbours (docs/estimation.md, "Beyond the trained range")."""


def range_ratio(model: CorrectionModel, eq7: np.ndarray) -> np.ndarray:
    """Excursion (N,) of each point from its training, in elemental steps.

    ``eq7`` (N, 6) is ``J (s0 - s)`` (:func:`apply` without robot offsets): the displacement
    between sensor and feature that the measured feature change ``s - s0`` stands for, which
    the linear model extrapolates. The ratio is its largest ``|eq7_j| / step_j`` over the
    point's observed DOFs (NaN where the feature was not found, 0 without ``model.steps``).
    """
    eq7 = np.asarray(eq7, dtype=float)
    _check_shape("eq7", eq7, model.dof_mask.shape, "one J (s0 - s) per point")
    if model.steps is None:
        return np.where(np.all(np.isfinite(eq7), axis=1), 0.0, np.nan)
    ratio = np.abs(eq7) / np.where(model.observed, model.steps, np.inf)
    return ratio.max(axis=1)


def correct_batch(
    trainings: Sequence[PointTraining] | CorrectionModel,
    s_meas: np.ndarray,
    robot_offsets: np.ndarray | None = None,
) -> np.ndarray:
    """Corrections (N, 6) of a run from its trainings (or a prebuilt model); see :func:`apply`."""
    model = trainings if isinstance(trainings, CorrectionModel) else (
        CorrectionModel.from_trainings(trainings))
    return apply(model, s_meas, robot_offsets)


def correct(
    training: PointTraining, s: np.ndarray, robot_offset: np.ndarray | None = None
) -> np.ndarray:
    """Correction (6,) of one point (paper eq. 8; eq. 7 with ``robot_offset=None``).

    ``s`` (m,) measured feature values; ``robot_offset`` (6,) ``x - x0`` at the trigger (m,
    rad, training frame). Untrained DOFs are exactly 0; non-finite ``s`` gives NaN.
    """
    s = np.asarray(s, dtype=float)
    _check_shape("s", s, training.s0.shape, "the training's sensor values")
    if robot_offset is not None:
        robot_offset = np.asarray(robot_offset, dtype=float)
        _check_shape("robot_offset", robot_offset, (6,), "x - x0, m and rad")
        robot_offset = robot_offset[None]
    return apply(CorrectionModel.from_trainings([training]), s[None], robot_offset)[0]
