"""Feature extraction from laser stripe profiles (see docs/sensor.md).

``extract(profile, kind, **params)`` and ``extract_batch(profiles, kind, **params)`` find
the feature point and reference-surface angle of a ``step``, ``lap``, ``fillet`` or
``vgroove`` profile with a compiled robust line-segmentation kernel. Parameter names and
defaults: :func:`feature_params`, documented in :mod:`pathcorr.features.params`.
"""

from __future__ import annotations

import math

import numpy as np

from pathcorr.errors import FeatureError, unknown_choice
from pathcorr.features import status
from pathcorr.features._batch import KIND_CODES, run_batch
from pathcorr.features.params import COMMON, INTEGER_PARAMS, N_PARAMS, PER_KIND
from pathcorr.features.result import Feature, FeatureBatch

FEATURE_KINDS: tuple[str, ...] = ("step", "lap", "fillet", "vgroove")
"""Kinds the extraction knows (the section kinds of :mod:`pathcorr.sensor`)."""

__all__ = ["FEATURE_KINDS", "Feature", "FeatureBatch", "extract", "extract_batch",
           "feature_params"]


def feature_params(kind: str) -> dict[str, float]:
    """Default extraction parameters of ``kind`` (SI); raises :class:`FeatureError`."""
    if kind not in PER_KIND:
        raise FeatureError(unknown_choice("feature kind", kind, FEATURE_KINDS))
    return {**COMMON, **PER_KIND[kind]}


def _param_vector(kind: str, params: dict[str, object]) -> tuple[np.ndarray, dict[str, float]]:
    full = feature_params(kind)
    for name, value in params.items():
        if name not in full:
            raise FeatureError(unknown_choice(f"{kind} extraction parameter", name, tuple(full)))
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise FeatureError(f"{kind} extraction parameter {name!r} must be a number, "
                               f"got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise FeatureError(f"{kind} extraction parameter {name!r} must be finite")
        if name in INTEGER_PARAMS and value != int(value):
            raise FeatureError(f"{kind} extraction parameter {name!r} must be an integer")
        if name == "base_side" and value not in (-1.0, 0.0, 1.0):
            raise FeatureError(f"{kind} extraction parameter 'base_side' must be -1, 0 or +1")
        if name not in ("base_side", "camera_y") and value < 0.0:
            raise FeatureError(f"{kind} extraction parameter {name!r} must be >= 0")
        full[name] = value
    if full["tukey_c"] <= 0.0 or full["sigma_min"] <= 0.0:
        raise FeatureError(f"{kind} extraction parameters 'tukey_c' and 'sigma_min' must be > 0")
    vector = np.zeros(N_PARAMS)
    vector[: len(full)] = list(full.values())
    return vector, full


def _profiles(profiles: object, batched: bool) -> np.ndarray:
    want = "(N, n, 2)" if batched else "(n, 2)"
    try:
        arr = np.asarray(profiles, dtype=float)
    except (TypeError, ValueError) as exc:
        raise FeatureError(f"profile must be a float array {want} [y, z] in m: {exc}") from None
    if arr.ndim != (3 if batched else 2) or arr.shape[-1] != 2:
        raise FeatureError(f"profile must have shape {want} [y, z] in m, got {arr.shape}")
    if arr.shape[-2] == 0:
        raise FeatureError(f"profile must hold at least one point, got shape {arr.shape}")
    if np.isinf(arr).any():
        raise FeatureError("profile holds infinite coordinates; missing points must be NaN")
    return np.ascontiguousarray(arr.reshape(-1, arr.shape[-2], 2))


def extract_batch(profiles: np.ndarray, kind: str, **params: float) -> FeatureBatch:
    """Features of profiles (N, n, 2) [y, z] m, sensor frame, NaN rows missing.

    Raises :class:`FeatureError` for bad input (shape, infinite values, unknown kind or
    parameter); profiles whose feature cannot be found come back ``ok=False`` with a reason.
    """
    if kind not in KIND_CODES:
        raise FeatureError(unknown_choice("feature kind", kind, FEATURE_KINDS))
    prm, full = _param_vector(kind, params)
    arr = _profiles(profiles, True)
    n_prof = arr.shape[0]
    values = np.empty((n_prof, 3))
    code = np.empty(n_prof, dtype=np.int64)
    detail = np.empty(n_prof)
    rms = np.empty(n_prof)
    inliers = np.empty(n_prof, dtype=np.int64)
    quality = np.empty((n_prof, 3))
    run_batch(arr, KIND_CODES[kind], prm, values, code, detail, rms, inliers, quality)
    reasons = tuple(status.reason(int(c), float(d), full)
                    for c, d in zip(code, detail, strict=True))
    return FeatureBatch(values=values, ok=code == status.OK, reason=reasons, rms=rms,
                        inliers=inliers, sigma=quality[:, 0], angle_sigma=quality[:, 1],
                        support=np.nan_to_num(quality[:, 2]).astype(np.int64))


def extract(profile: np.ndarray, kind: str, **params: float) -> Feature:
    """Features of one profile (n, 2) [y, z] m, sensor frame; see :func:`extract_batch`."""
    return extract_batch(_profiles(profile, False), kind, **params)[0]
