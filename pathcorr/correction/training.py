"""Self-calibration of a correction point: sensitivity matrix S and its inverse J (paper sec. 3).

At the nominal pose x0 the sensor gives the nominal feature values s0 (m,). Elemental moves
of the robot along each trained DOF (default -d and +d, paper Fig. 3) give the slope of every
sensor value per DOF by a least-squares line fit over that DOF's samples (the nominal sample
shared by all DOFs; paper eq. 2). The slopes form the sensitivity matrix S (m, k) (eq. 3);
its SVD pseudo-inverse is the Jacobian J (k, m) (eq. 4-5), never computed as
``(S^T S)^-1 S^T``.

Offsets are 6-vectors ``[x, y, z, rx, ry, rz]`` (m, rad) of the robot from the nominal pose,
in the training frame; trained DOFs are a subset of :data:`pathcorr.geometry.DOF_NAMES` in
that order. Units of rank and condition: the SVD is taken of ``S @ diag(steps)``, the change
of the sensor values per elemental move, so they do not depend on how metres and radians
compare (see :func:`pseudo_inverse`); with full column rank J is exactly ``S^+``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pathcorr.correction.observability import WEAK_SHARE, named, weak_directions
from pathcorr.errors import TrainingError, unknown_choice
from pathcorr.geometry import DOF_NAMES

ILL_POSED_CONDITION: float = 1e3
"""Condition number (of S per elemental move) above which a training counts as ill-posed."""

DEFAULT_PATTERN: tuple[float, ...] = (-1.0, 1.0)
"""Elemental moves per DOF as multiples of its step (with the shared nominal: paper Fig. 3)."""


def _readonly(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


def _fmt_offset(offset: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in np.asarray(offset, dtype=float)) + "]"


@dataclass(frozen=True, eq=False)
class SvdReport:
    """What the SVD of a sensitivity matrix says about it.

    Attributes:
        singular_values: (min(m, k),) of ``S @ diag(column_scale)``, descending.
        condition: largest / smallest kept singular value; ``inf`` if rank < k.
        rank: number of singular values kept (above ``rcond * max``).
        null_space: (k, k - rank) orthonormal directions in DOF space with ``S @ n = 0``
            (to the truncation): moves the sensor cannot see.
        column_scale: (k,) the column scale the SVD was taken with (ones if none).
        right_vectors: (k, k) right singular vectors (columns, in ``singular_values`` order,
            the null ones last) of the scaled S: DOF-space directions per elemental move.
    """

    singular_values: np.ndarray
    condition: float
    rank: int
    null_space: np.ndarray
    column_scale: np.ndarray
    right_vectors: np.ndarray

    def null_dofs(self, names: Sequence[str], share: float = WEAK_SHARE) -> tuple[str, ...]:
        """Names of the DOFs the sensor cannot see (rank-deficient S), in ``names`` order.

        A DOF is named when more than ``share`` of its elemental move lies in the null space
        (:mod:`pathcorr.correction.observability`). ``names`` (k,) names the columns of S.
        """
        k = self.null_space.shape[0]
        if len(names) != k:
            raise TrainingError(f"null_dofs: got {len(names)} DOF names for {k} columns of S")
        return named(names, self.right_vectors[:, self.rank:], share)

    def weak_dofs(self, names: Sequence[str], condition_limit: float,
                  share: float = WEAK_SHARE) -> tuple[str, ...]:
        """Names of the DOFs in the kept directions weaker than ``max sv / condition_limit``."""
        _, weak = weak_directions(self.singular_values, self.right_vectors, self.rank,
                                  condition_limit)
        return named(names, weak, share)


def pseudo_inverse(
    S: np.ndarray,
    rcond: float | None = None,
    column_scale: np.ndarray | None = None,
    row_weight: np.ndarray | None = None,
) -> tuple[np.ndarray, SvdReport]:
    """Moore-Penrose pseudo-inverse J (k, m) of S (m, k) by SVD, with its :class:`SvdReport`.

    Singular values below ``rcond * max(sv)`` are truncated (default ``max(m, k) * eps`` like
    numpy; ``rcond=0`` keeps every nonzero one). ``column_scale`` (k,) > 0, ``D``, takes the
    SVD of ``S D`` instead and returns ``J = D (S D)^+``: identical to ``S^+`` when S has full
    column rank, while rank, condition and truncation refer to ``S D`` (columns in chosen
    units, e.g. per elemental move). With rank < k, J is then the minimum-norm inverse in the
    ``D^-1``-weighted norm. ``row_weight`` (m,) > 0, ``W``, weighs the sensor values (e.g. by
    their inverse noise 1-sigma): ``J = D (W S D)^+ W``, the weighted least-squares inverse,
    so a value that is noisy and barely sensitive does not leak its noise into J.
    """
    S = np.asarray(S, dtype=float)
    if S.ndim != 2 or 0 in S.shape:
        raise TrainingError(f"sensitivity matrix must be 2-D (m, k) and non-empty; got {S.shape}")
    if not np.all(np.isfinite(S)):
        raise TrainingError("sensitivity matrix has non-finite entries")
    m, k = S.shape
    d = np.ones(k) if column_scale is None else np.asarray(column_scale, dtype=float)
    if d.shape != (k,) or not np.all(np.isfinite(d) & (d > 0.0)):
        raise TrainingError(f"column_scale must be ({k},) finite and > 0; got {d!r}")
    w = np.ones(m) if row_weight is None else np.asarray(row_weight, dtype=float)
    if w.shape != (m,) or not np.all(np.isfinite(w) & (w > 0.0)):
        raise TrainingError(f"row_weight must be ({m},) finite and > 0; got {w!r}")
    if rcond is None:
        rcond = max(m, k) * np.finfo(float).eps
    if not (np.isfinite(rcond) and rcond >= 0.0):
        raise TrainingError(f"rcond must be finite and >= 0; got {rcond!r}")
    try:
        U, sv, Vt = np.linalg.svd(w[:, None] * S * d, full_matrices=True)
    except np.linalg.LinAlgError as exc:
        raise TrainingError(f"SVD of the sensitivity matrix failed: {exc}") from exc
    s_max = sv[0]
    rank = int(np.count_nonzero(sv > rcond * s_max))
    J = d[:, None] * ((Vt[:rank].T / sv[:rank]) @ U[:, :rank].T) * w[None, :]
    null_space = np.linalg.qr(d[:, None] * Vt[rank:].T)[0] if rank < k else np.zeros((k, 0))
    condition = float(s_max / sv[rank - 1]) if rank == k else float("inf")
    report = SvdReport(
        singular_values=_readonly(sv),
        condition=condition,
        rank=rank,
        null_space=_readonly(null_space),
        column_scale=_readonly(d),
        right_vectors=_readonly(Vt.T),
    )
    return J, report


@dataclass(frozen=True, eq=False)
class TrainingSamples:
    """The raw samples of a training run, as an archive keeps them.

    Attributes:
        offsets: (n, 6) robot offsets from the nominal pose, m and rad, training frame.
        values: (n, m) feature values measured at those offsets.
    """

    offsets: np.ndarray
    values: np.ndarray


@dataclass(frozen=True, eq=False)
class PointTraining:
    """Result of training one correction point (paper sec. 3): s0, S, J and their diagnosis.

    Attributes:
        dofs: trained DOF names (k), in :data:`DOF_NAMES` order.
        s0: (m,) nominal feature values at the nominal pose x0.
        S: (m, k) sensitivity matrix, sensor value units per m or rad.
        J: (k, m) its pseudo-inverse (:func:`pseudo_inverse` with the steps as column scale).
        singular_values: (min(m, k),) of ``S @ diag(steps)``.
        condition: condition number of ``S @ diag(steps)``; ``inf`` if rank < k.
        rank: numerical rank of S.
        null_space: (k, k - rank) orthonormal DOF-space directions the sensor cannot see.
        unobservable: names of the DOFs mostly in the null space
            (:mod:`pathcorr.correction.observability`); see also :attr:`ill_posed_dofs`.
        linearity_residual: (m,) max abs deviation of the samples from the fitted lines.
        steps: (k,) largest elemental move per DOF, m or rad.
        samples: the raw samples the fit was made from.
        value_sigma: (m,) the feature-value noise J was weighted by, or None (plain S+);
            with the samples it reproduces J exactly.
        dropped: indices into ``samples`` of the moves left out of the fit (feature not
            found there), with the reason of each in ``dropped_reasons``.
    """

    dofs: tuple[str, ...]
    s0: np.ndarray
    S: np.ndarray
    J: np.ndarray
    singular_values: np.ndarray
    condition: float
    rank: int
    null_space: np.ndarray
    unobservable: tuple[str, ...]
    linearity_residual: np.ndarray
    steps: np.ndarray
    samples: TrainingSamples
    value_sigma: np.ndarray | None = None
    dropped: tuple[int, ...] = ()
    dropped_reasons: tuple[str, ...] = ()

    @property
    def is_ill_posed(self) -> bool:
        """True if a trained DOF is unobservable or the condition exceeds the limit."""
        return self.rank < len(self.dofs) or self.condition > ILL_POSED_CONDITION

    @cached_property
    def ill_conditioned(self) -> tuple[str, ...]:
        """Observable DOFs of the weak directions (condition above :data:`ILL_POSED_CONDITION`)."""
        w = np.ones(len(self.s0)) if self.value_sigma is None else 1.0 / self.value_sigma
        _, sv, Vt = np.linalg.svd(w[:, None] * self.S * self.steps)
        _, weak = weak_directions(sv, Vt.T, self.rank, ILL_POSED_CONDITION)
        return tuple(d for d in named(self.dofs, weak) if d not in self.unobservable)

    @property
    def ill_posed_dofs(self) -> tuple[str, ...]:
        """Trained DOFs without information: unobservable or ill-conditioned, DOF order.

        The joint estimate leaves them out of this point's measurement (the prior and the
        neighbours decide them); their eq. 8 value is no measurement.
        """
        bad = set(self.unobservable) | set(self.ill_conditioned)
        return tuple(d for d in self.dofs if d in bad)

    @property
    def observable_projector(self) -> np.ndarray:
        """(k, k) ``J @ S``: the part of a DOF-space move the sensor sees (I at full rank)."""
        k = len(self.dofs)
        return np.eye(k) if self.rank == k else self.J @ self.S

    def summary(self, name: str) -> str:
        """One line for humans, e.g. ``"P07: rank 2/3, cond inf, unobservable: x"``."""
        line = f"{name}: rank {self.rank}/{len(self.dofs)}, cond {self.condition:.1e}"
        if self.unobservable:
            line += f", unobservable: {', '.join(self.unobservable)}"
        if self.ill_conditioned:
            line += f", ill-conditioned: {', '.join(self.ill_conditioned)}"
        if self.dropped:
            line += f", {len(self.dropped)} sample(s) dropped"
        if self.is_ill_posed:
            line += ", ILL-POSED"
        return line


def _validate_dofs(dofs: Sequence[str]) -> tuple[str, ...]:
    dofs = tuple(dofs)
    if not dofs:
        raise TrainingError(f"no DOFs to train; valid choices: {', '.join(DOF_NAMES)}")
    for d in dofs:
        if d not in DOF_NAMES:
            raise TrainingError(unknown_choice("DOF", d, DOF_NAMES))
    ordered = tuple(d for d in DOF_NAMES if d in dofs)
    if dofs != ordered:
        raise TrainingError(
            f"DOFs {dofs} must be distinct and in the order {', '.join(DOF_NAMES)}; "
            f"expected {ordered}"
        )
    return dofs


def _dof_of_sample(offsets: np.ndarray, dofs: tuple[str, ...]) -> np.ndarray:
    """Index into ``dofs`` of each sample's moved DOF; -1 for the nominal sample."""
    moved = offsets != 0.0
    owner = np.full(len(offsets), -1)
    for i, row in enumerate(moved):
        axes = np.flatnonzero(row)
        if len(axes) > 1 or (len(axes) == 1 and DOF_NAMES[axes[0]] not in dofs):
            raise TrainingError(
                f"sample {i} offset {_fmt_offset(offsets[i])} (m, rad) is not a move along "
                f"one trained DOF; trained DOFs: {', '.join(dofs)}"
            )
        if len(axes) == 1:
            owner[i] = dofs.index(DOF_NAMES[axes[0]])
    n_nominal = int(np.count_nonzero(owner == -1))
    if n_nominal != 1:
        raise TrainingError(f"training needs exactly one nominal sample (zero offset); got "
                            f"{n_nominal}")
    for j, d in enumerate(dofs):
        if not np.any(owner == j):
            raise TrainingError(f"no training sample moves DOF {d!r}")
    return owner


def train_from_samples(
    offsets: np.ndarray,
    values: np.ndarray,
    dofs: Sequence[str],
    rcond: float | None = None,
    value_sigma: np.ndarray | None = None,
    reasons: Sequence[str] | None = None,
) -> PointTraining:
    """Train a point from recorded samples: one nominal (zero offset) plus moves along one DOF.

    A move whose feature was not found (non-finite values) is left out of the fit when the
    nominal and at least one move of its DOF remain (``PointTraining.dropped``); otherwise a
    :class:`TrainingError` names the DOF(s) left without samples (or the nominal) and why.

    Args:
        offsets: (n, 6) robot offsets from the nominal pose, m and rad, training frame; each
            row is zero (the nominal, exactly once) or nonzero in exactly one trained DOF.
        values: (n, m) feature values at those offsets (finite).
        dofs: trained DOF names, in :data:`DOF_NAMES` order.
        rcond: SVD truncation, see :func:`pseudo_inverse`.
        value_sigma: (m,) noise 1-sigma of each feature value (m or rad): J is then the
            noise-weighted inverse (``row_weight = 1 / value_sigma``); None weighs all alike
            (the paper's plain pseudo-inverse).
        reasons: (n,) why each sample's feature was not found ("" if it was), for messages.
    """
    dofs = _validate_dofs(dofs)
    offsets = np.asarray(offsets, dtype=float)
    values = np.asarray(values, dtype=float)
    if offsets.ndim != 2 or offsets.shape[1] != 6:
        raise TrainingError(f"offsets must have shape (n, 6); got {offsets.shape}")
    if values.ndim != 2 or values.shape[0] != offsets.shape[0] or values.shape[1] == 0:
        raise TrainingError(
            f"values must have shape ({offsets.shape[0]}, m) with m >= 1 to match offsets "
            f"{offsets.shape}; got {values.shape}"
        )
    if not np.all(np.isfinite(offsets)):
        raise TrainingError("offsets have non-finite entries")
    owner = _dof_of_sample(offsets, dofs)
    bad, why = _failed_samples(offsets, values, owner, dofs, reasons)
    axes = np.array([DOF_NAMES.index(d) for d in dofs])
    m, k = values.shape[1], len(dofs)
    S = np.empty((m, k))
    residual = np.zeros(m)
    steps = np.empty(k)
    for j in range(k):
        rows = ((owner == j) | (owner == -1)) & ~bad
        t = offsets[rows, axes[j]]
        tc = t - t.mean()
        vc = values[rows] - values[rows].mean(axis=0)
        S[:, j] = tc @ vc / (tc @ tc)
        residual = np.maximum(residual, np.abs(vc - np.outer(tc, S[:, j])).max(axis=0))
        steps[j] = np.abs(t).max()
    weight = None if value_sigma is None else 1.0 / np.asarray(value_sigma, dtype=float)
    J, report = pseudo_inverse(S, rcond=rcond, column_scale=steps, row_weight=weight)
    null_names = set(report.null_dofs(dofs))
    return PointTraining(
        dofs=dofs,
        s0=_readonly(values[owner == -1][0]),
        S=_readonly(S),
        J=_readonly(J),
        singular_values=report.singular_values,
        condition=report.condition,
        rank=report.rank,
        null_space=report.null_space,
        unobservable=tuple(d for d in dofs if d in null_names),
        linearity_residual=_readonly(residual),
        steps=_readonly(steps),
        samples=TrainingSamples(offsets=_readonly(offsets), values=_readonly(values)),
        value_sigma=None if value_sigma is None else _readonly(np.asarray(value_sigma, dtype=float)),
        dropped=tuple(int(i) for i in np.flatnonzero(bad)),
        dropped_reasons=why,
    )


def _failed_samples(offsets: np.ndarray, values: np.ndarray, owner: np.ndarray,
                    dofs: tuple[str, ...], reasons: Sequence[str] | None
                    ) -> tuple[np.ndarray, tuple[str, ...]]:
    """Mask (n,) of the samples whose feature was not found, and why; raises if they are needed."""
    n = len(offsets)
    if reasons is not None and len(reasons) != n:
        raise TrainingError(f"reasons: got {len(reasons)} for {n} samples")
    bad = ~np.all(np.isfinite(values), axis=1)

    def describe(i: int) -> str:
        where = "the nominal" if owner[i] == -1 else f"DOF {dofs[owner[i]]!r}"
        why = (reasons[i] if reasons is not None and reasons[i] else "non-finite values")
        return f"feature not found at {where} offset {_fmt_offset(offsets[i])} (m, rad): {why}"

    nominal = int(np.flatnonzero(owner == -1)[0])
    if bad[nominal]:
        raise TrainingError(describe(nominal) + "; the nominal sample is needed")
    empty = [j for j in range(len(dofs)) if not np.any((owner == j) & ~bad)]
    if empty:
        lost = "; ".join(describe(i) for i in np.flatnonzero(bad & np.isin(owner, empty)))
        raise TrainingError(f"no usable sample left for DOF(s) "
                            f"{', '.join(repr(dofs[j]) for j in empty)}: {lost}")
    return bad, tuple(describe(i) for i in np.flatnonzero(bad))


def training_offsets(
    dofs: Sequence[str], steps: Mapping[str, float], pattern: Sequence[float] | None = None
) -> np.ndarray:
    """Offsets (1 + k * len(pattern), 6) of a training run: the nominal, then each DOF's moves.

    ``steps`` maps DOF name -> elemental move (m or rad, > 0); names not trained are ignored
    but must be valid DOF names. ``pattern`` holds the distinct nonzero multiples of the step
    sampled per DOF (default :data:`DEFAULT_PATTERN`).
    """
    dofs = _validate_dofs(dofs)
    for name in steps:
        if name not in DOF_NAMES:
            raise TrainingError(unknown_choice("DOF in steps", name, DOF_NAMES))
    pattern = DEFAULT_PATTERN if pattern is None else tuple(float(p) for p in pattern)
    if (not pattern or len(set(pattern)) != len(pattern)
            or not all(np.isfinite(p) and p != 0.0 for p in pattern)):
        raise TrainingError(f"pattern must be distinct, finite, nonzero multipliers; got "
                            f"{pattern}")
    offsets = [np.zeros(6)]
    for d in dofs:
        if d not in steps:
            raise TrainingError(f"no elemental step given for DOF {d!r}")
        step = float(steps[d])
        if not (np.isfinite(step) and step > 0.0):
            raise TrainingError(f"elemental step for DOF {d!r} must be finite and > 0 (m or "
                                f"rad); got {steps[d]!r}")
        for p in pattern:
            offset = np.zeros(6)
            offset[DOF_NAMES.index(d)] = p * step
            offsets.append(offset)
    return np.array(offsets)


def train_point(
    measure: Callable[[np.ndarray], np.ndarray],
    dofs: Sequence[str],
    steps: Mapping[str, float],
    pattern: Sequence[float] | None = None,
    rcond: float | None = None,
) -> PointTraining:
    """Run a training at one correction point and fit it (paper sec. 3).

    ``measure(offset)`` moves the robot to the nominal pose displaced by ``offset`` (6,) (m,
    rad, training frame) and returns the feature values (m,); non-finite values mean the
    feature was not found. The nominal is measured once, then :func:`training_offsets`.
    """
    offsets = training_offsets(dofs, steps, pattern)
    values = []
    for offset in offsets:
        v = np.asarray(measure(offset.copy()), dtype=float)
        expected = values[0].shape if values else None
        if v.ndim != 1 or v.size == 0 or (expected is not None and v.shape != expected):
            raise TrainingError(
                f"measure(offset={_fmt_offset(offset)}) returned shape {v.shape}; expected "
                f"{expected or '(m,) with m >= 1'} like the nominal measurement"
            )
        values.append(v)
    return train_from_samples(offsets, np.array(values), dofs, rcond=rcond)
