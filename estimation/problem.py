"""The input of the joint estimation: one measurement run, and the settings of the solve.

:class:`EstimationProblem` is the contract between the pipeline (per-point corrections,
paper eq. 8) and the factor graph. All arrays are SI (m, rad), one row per correction
point; positions in the work-object frame, the measured corrections in each point's
training-frame axes or in work-object axes (``R_wobj_train``). The instance validates
itself, stores float64 / bool / int64 copies that are read-only, and raises
:class:`EstimationError` naming the field and the shape or value expected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pathcorr.errors import EstimationError, unknown_choice

ROBUST_LOSSES: tuple[str, ...] = ("none", "huber", "cauchy")
"""Valid values of :attr:`EstimationSettings.robust`."""


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _as_array(name: str, value: object, shape: tuple[int | None, ...], dtype: type) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise EstimationError(f"EstimationProblem.{name}: not convertible to {dtype.__name__}: "
                              f"{exc}") from exc
    expected = "(" + ", ".join("N" if s is None else str(s) for s in shape) \
        + ("," if len(shape) == 1 else "") + ")"
    if a.ndim != len(shape) or any(s is not None and s != n
                                   for s, n in zip(shape, a.shape, strict=True)):
        raise EstimationError(f"EstimationProblem.{name}: expected shape {expected}, "
                              f"got {a.shape}")
    return a


@dataclass(frozen=True)
class EstimationProblem:
    """One measurement run as seen by the joint estimation (N correction points).

    Attributes:
        p_wobj: (N, 3) m, nominal position of each correction point (its feature point),
            work-object frame.
        feature: (N,) int >= 0, index of the feature (edge, seam) each point lies on.
        arclength: (N,) m, position of the point along its feature; distinct within a feature.
        dof_mask: (N, 6) bool, trained DOFs ``[x, y, z, rx, ry, rz]`` of each point (same
            axes as ``dx``).
        dx: (N, 6) m / rad, measured per-point correction (paper eq. 8) in the axes of
            ``R_wobj_train`` (work-object axes by default); entries outside ``dof_mask``
            must be 0. Rows with ``valid`` False are ignored
            (may be NaN).
        valid: (N,) bool, False where the feature was not found (no measurement).
        cov: (N, 6, 6) m^2 / rad^2, noise covariance of ``dx``; only the trained block of
            valid points is used and must be symmetric positive definite.
        placement_sigma: (6,) 1-sigma prior of the work-object pose correction T as a
            correction ``[t, r]`` (m, m, m, rad, rad, rad), zero mean (placement tolerance).
        deviation_sigma: (6,) stationary 1-sigma of the local deviations (production
            tolerance), m and rad.
        correlation_length: m, length L of the exponential (Ornstein-Uhlenbeck) correlation
            ``sigma^2 exp(-|s_i - s_j| / L)`` along a feature: a float for all features or an
            (F,) array indexed by feature index (F > max(feature)).
        R_wobj_train: (N, 3, 3) rotation from the axes in which ``dof_mask``, ``dx`` and
            ``cov`` of each point are given (its training frame) to work-object axes;
            None (default) means they are in work-object axes. Outputs are always in
            work-object axes.
        seam_crossing: (N,) bool, the points that measure where their seam (the line along
            their training frame's x through the point) crosses their plane x = 0, so their
            measured y, z carry the second-order term of :mod:`estimation.seam`; such a
            point's x must not be measured. None (default): no point.
    """

    p_wobj: np.ndarray
    feature: np.ndarray
    arclength: np.ndarray
    dof_mask: np.ndarray
    dx: np.ndarray
    valid: np.ndarray
    cov: np.ndarray
    placement_sigma: np.ndarray
    deviation_sigma: np.ndarray
    correlation_length: float | np.ndarray
    R_wobj_train: np.ndarray | None = None
    seam_crossing: np.ndarray | None = None

    def __post_init__(self) -> None:
        p = _as_array("p_wobj", self.p_wobj, (None, 3), float)
        n = p.shape[0]
        if n == 0:
            raise EstimationError("EstimationProblem.p_wobj: at least one correction point needed")
        feature = _as_array("feature", self.feature, (n,), np.int64)
        if not np.array_equal(feature, np.asarray(self.feature)):
            raise EstimationError("EstimationProblem.feature: expected integer feature indices")
        arclength = _as_array("arclength", self.arclength, (n,), float)
        dof_mask = _as_array("dof_mask", self.dof_mask, (n, 6), bool)
        dx = _as_array("dx", self.dx, (n, 6), float)
        valid = _as_array("valid", self.valid, (n,), bool)
        cov = _as_array("cov", self.cov, (n, 6, 6), float)
        placement = _as_array("placement_sigma", self.placement_sigma, (6,), float)
        deviation = _as_array("deviation_sigma", self.deviation_sigma, (6,), float)
        length = np.asarray(self.correlation_length, dtype=float)
        if self.R_wobj_train is None:
            frames = np.broadcast_to(np.eye(3), (n, 3, 3))
        else:
            frames = _as_array("R_wobj_train", self.R_wobj_train, (n, 3, 3), float)
            error = np.abs(frames @ np.swapaxes(frames, 1, 2) - np.eye(3)).max(axis=(1, 2))
            bad = ~(error < 1e-6) | ~(np.linalg.det(frames) > 0.0)
            if np.any(bad):
                raise EstimationError(f"EstimationProblem.R_wobj_train: matrix of point "
                                      f"{int(np.argmax(bad))} is not a rotation")

        for name, a in (("p_wobj", p), ("arclength", arclength)):
            if not np.all(np.isfinite(a)):
                raise EstimationError(f"EstimationProblem.{name}: non-finite value at point "
                                      f"{int(np.argwhere(~np.isfinite(a))[0, 0])}")
        if np.any(feature < 0):
            raise EstimationError("EstimationProblem.feature: indices must be >= 0")
        for name, a in (("placement_sigma", placement), ("deviation_sigma", deviation)):
            if not np.all(np.isfinite(a) & (a > 0.0)):
                raise EstimationError(f"EstimationProblem.{name}: every 1-sigma must be finite "
                                      f"and > 0, got {a.tolist()}")
        if length.ndim == 0:
            lengths_ok = bool(np.isfinite(length) and length > 0.0)
        elif length.ndim == 1:
            if length.shape[0] <= int(feature.max()):
                raise EstimationError("EstimationProblem.correlation_length: per-feature array "
                                      f"needs length > max(feature) = {int(feature.max())}, "
                                      f"got shape {length.shape}")
            lengths_ok = bool(np.all(np.isfinite(length) & (length > 0.0)))
        else:
            raise EstimationError("EstimationProblem.correlation_length: expected a float or an "
                                  f"(F,) array, got shape {length.shape}")
        if not lengths_ok:
            raise EstimationError("EstimationProblem.correlation_length: must be finite and > 0")

        order = np.lexsort((arclength, feature))
        same = (np.diff(feature[order]) == 0) & (np.diff(arclength[order]) == 0.0)
        if np.any(same):
            i, j = order[np.argmax(same)], order[np.argmax(same) + 1]
            raise EstimationError(f"EstimationProblem.arclength: points {i} and {j} of feature "
                                  f"{feature[i]} share arclength {arclength[i]}; they must be "
                                  "distinct within a feature")

        seam = (np.zeros(n, dtype=bool) if self.seam_crossing is None
                else _as_array("seam_crossing", self.seam_crossing, (n,), bool))
        if np.any(seam & dof_mask[:, 0]):
            i = int(np.argmax(seam & dof_mask[:, 0]))
            raise EstimationError(f"EstimationProblem.seam_crossing: point {i} measures x, so it "
                                  "measures no seam crossing")
        measured = valid[:, None] & dof_mask
        if not np.all(np.isfinite(dx[measured])):
            i = int(np.argwhere(measured & ~np.isfinite(dx))[0, 0])
            raise EstimationError(f"EstimationProblem.dx: non-finite trained entry at valid "
                                  f"point {i}")
        leak = valid[:, None] & ~dof_mask & (dx != 0.0)
        if np.any(leak):
            i, k = np.argwhere(leak)[0]
            raise EstimationError(f"EstimationProblem.dx: point {i} has a non-zero value in "
                                  f"untrained DOF {k}; untrained entries must be 0")
        block = measured[:, :, None] & measured[:, None, :]
        if not np.all(np.isfinite(cov[block])):
            raise EstimationError("EstimationProblem.cov: non-finite entry in a trained block")
        asym = np.where(block, np.abs(cov - np.swapaxes(cov, 1, 2)), 0.0)
        scale = np.where(block, np.abs(cov), 0.0).max(axis=(1, 2)) + 1e-300
        if np.any(asym.max(axis=(1, 2)) > 1e-9 * scale):
            i = int(np.argmax(asym.max(axis=(1, 2)) / scale))
            raise EstimationError(f"EstimationProblem.cov: trained block of point {i} is not "
                                  "symmetric")

        for name, a in (("p_wobj", p), ("feature", feature), ("arclength", arclength),
                        ("dof_mask", dof_mask), ("dx", np.where(measured, dx, 0.0)),
                        ("valid", valid), ("cov", cov), ("placement_sigma", placement),
                        ("deviation_sigma", deviation), ("correlation_length", length),
                        ("R_wobj_train", frames), ("seam_crossing", seam)):
            object.__setattr__(self, name, _frozen(a))

    @property
    def n_points(self) -> int:
        """Number N of correction points."""
        return int(self.p_wobj.shape[0])

    @property
    def measured(self) -> np.ndarray:
        """(N, 6) bool: DOFs that carry a measurement (trained and the point valid)."""
        return self.valid[:, None] & self.dof_mask

    def length_of(self, feature: np.ndarray) -> np.ndarray:
        """Correlation length (m) of each feature index in ``feature`` (any shape)."""
        feature = np.asarray(feature, dtype=np.int64)
        if self.correlation_length.ndim == 0:
            return np.full(feature.shape, float(self.correlation_length))
        n_features = self.correlation_length.shape[0]
        if np.any((feature < 0) | (feature >= n_features)):
            raise EstimationError(f"feature index out of range: correlation_length is given for "
                                  f"features 0..{n_features - 1}")
        return self.correlation_length[feature]


@dataclass(frozen=True)
class EstimationSettings:
    """How the joint estimate is solved.

    Attributes:
        robust: loss on each point's whitened residual norm: "none" (Gaussian), "huber"
            or "cauchy" (iteratively reweighted least squares, one weight per point).
        robust_k: loss threshold in whitened units (sigmas of the residual norm).
        outlier_threshold: predictive (leave-one-out) whitened residual norm above which a
            measured point is an outlier and loses its vote; the norm is chi-distributed with
            the point's DOFs: 5.0 ~ 99.99 % for 3 DOFs (a false rejection costs a good point).
        max_iterations: GTSAM calls at most (eliminations and simplified Gauss-Newton
            steps, see :func:`estimation.estimate`).
        tol: convergence tolerance in whitened units (measurement sigmas): iteration stops
            when the linearisation error of the iterate (or the predicted next step) and
            the change of every robust weight are below ``tol``.
    """

    robust: str = "huber"
    robust_k: float = 3.0
    outlier_threshold: float = 5.0
    max_iterations: int = 20
    tol: float = 1e-2

    def __post_init__(self) -> None:
        if self.robust not in ROBUST_LOSSES:
            raise EstimationError(unknown_choice("EstimationSettings.robust", self.robust,
                                                 ROBUST_LOSSES))
        for name in ("robust_k", "outlier_threshold", "tol"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise EstimationError(f"EstimationSettings.{name}: must be finite and > 0, "
                                      f"got {value!r}")
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise EstimationError("EstimationSettings.max_iterations: must be an integer >= 1, "
                                  f"got {self.max_iterations!r}")
