"""Profiles stored at the sensor's cost: coordinates as scaled integers, y from the rays.

A profile (n, 2) [y, z] m in the sensor frame is stored the way a sensor delivers it
(docs/archive.md, "Profiles"):

* z, and y where it is needed, as integer multiples of ``step`` (the sensor's resolution,
  :data:`PROFILE_STEP` by default), coded along the profile as the difference to the
  previous delivered value, zigzagged to uint32 (0, -1, 1, -2, ... -> 0, 1, 2, 3, ...),
  :data:`MISSING` where the sensor delivered nothing;
* y not at all when every point lies on its ray of a regular fan (``y = z * slope_j``,
  ``slope_j = a + b j``, as a laser stripe sensor's rays are): the fan is two attributes;
* large integer arrays go through blosc zstd with byte shuffle (:mod:`pathcorr.archive.arrays`).

The encoder checks what it stores: every decoded coordinate lies within ``step / 2`` (plus
1e-12 m of float rounding) of the original, else it falls back (y stored too; float64 as
before when the values do not fit int32 or a row is half missing). Decoding is
deterministic and storing a stored profile again is exact (:func:`as_stored`), so features
extracted from a profile as stored are what the stored profile gives, bit for bit.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from pathcorr.errors import ArchiveError

PROFILE_STEP = 1e-6
"""Default resolution profiles are stored at, m (1 um: a laser profiler of a 40 mm fan
resolves z to 1-2 um; the default sensor's range noise is 20 um, so the rounding's 0.29 um
RMS adds 0.01 % to its variance)."""
MISSING = 0xFFFFFFFF
"""Code of a coordinate the sensor did not deliver (NaN)."""
PROFILE_ARRAYS = ("profiles", "profile_z", "profile_y")
"""Array names a run's profiles may be stored under (float64 ``profiles`` before the step)."""
STEP_ATTR, FAN_ATTR = "profile_step", "profile_fan"
"""Run attributes: the step (m), the fan ``[a, b]`` of the rays' slopes (null: y stored)."""
_ROUNDING = 1e-12
_LIMIT = 2**30 - 1
"""Largest |multiple of the step| stored (a difference of two then fits the uint32 code)."""


def _quantise(v: np.ndarray, step: float) -> np.ndarray | None:
    """(N, n) values m -> (N, n) uint32 codes (None: a value too large for the code)."""
    k = np.round(v / step)
    missing = ~np.isfinite(k)
    if np.abs(k[~missing]).max(initial=0.0) > _LIMIT:
        return None
    k = np.where(missing, 0, k).astype(np.int64)
    held = np.maximum.accumulate(np.where(missing, 0, np.arange(k.shape[-1])), axis=-1)
    k = np.take_along_axis(k, held, axis=-1)  # a missing value repeats the previous one
    d = np.diff(k, axis=-1, prepend=0)
    code = ((d << 1) ^ (d >> 63)).astype(np.uint32)
    code[missing] = MISSING
    return code.astype("<u4")


def _values(code: np.ndarray, step: float) -> np.ndarray:
    """The values (N, n) m of :func:`_quantise`'s codes, NaN where missing."""
    missing = code == MISSING
    c = np.where(missing, 0, code).astype(np.int64)
    k = np.cumsum((c >> 1) ^ -(c & 1), axis=-1)
    return np.where(missing, np.nan, k.astype(np.float64) * step)


def _fan(y: np.ndarray, z: np.ndarray, z_stored: np.ndarray, step: float) -> list[float] | None:
    """``[a, b]`` with ``y = z_stored * (a + b j)`` within ``step / 2`` everywhere, or None."""
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = y / z
    ok = np.isfinite(slope)
    cols = np.flatnonzero(ok.any(axis=0))
    if len(cols) < 2:
        return None
    per_col = np.nanmedian(np.where(ok, slope, np.nan)[:, cols], axis=0)
    b, a = (float(f"{v:.12g}") for v in np.polyfit(cols.astype(float), per_col, 1))  # the same fan
    y_back = z_stored * (a + b * np.arange(y.shape[1]))
    err = np.abs(y_back - y)[np.isfinite(y)]
    return [float(a), float(b)] if err.max(initial=0.0) <= step / 2 + _ROUNDING else None


def encode(profiles: np.ndarray, step: float | None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays and attributes ``profiles`` (N, n, 2) [y, z] m are stored as at ``step`` m
    (None: float64 ``profiles`` as they are, bit for bit)."""
    p = np.asarray(profiles, dtype=np.float64)
    if step is None:
        return {"profiles": p}, {}
    if not (np.isfinite(step) and step > 0):
        raise ArchiveError(f"profile step {step!r} must be a resolution > 0 m")
    y, z = p[..., 0], p[..., 1]
    kz = _quantise(z, step)
    if kz is None or not np.array_equal(np.isnan(y), np.isnan(z)):
        return {"profiles": p}, {}
    z_back = _values(kz, step)
    fan = _fan(y, z, z_back, step) if p.shape[1] >= 2 else None
    if fan is not None:
        return {"profile_z": kz}, {STEP_ATTR: float(step), FAN_ATTR: fan}
    ky = _quantise(y, step)
    if ky is None:
        return {"profiles": p}, {}
    return {"profile_z": kz, "profile_y": ky}, {STEP_ATTR: float(step), FAN_ATTR: None}


def decode(arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> np.ndarray | None:
    """The profiles (N, n, 2) [y, z] m of a stored run, or None if it holds none (never had
    them, or they were pruned)."""
    if "profiles" in arrays:
        return arrays["profiles"]
    if "profile_z" not in arrays:
        return None
    step = float(attrs[STEP_ATTR])
    z = _values(arrays["profile_z"], step)
    fan = attrs.get(FAN_ATTR)
    if fan is None:
        y = _values(arrays["profile_y"], step)
    else:
        y = z * (fan[0] + fan[1] * np.arange(z.shape[1]))
    return np.stack([y, z], axis=-1)


def as_stored(profiles: np.ndarray, step: float | None = PROFILE_STEP) -> np.ndarray:
    """``profiles`` (N, n, 2) exactly as the archive will give them back at ``step``: what a
    station extracts features from, so that the stored profiles give its features bit for bit
    (storing them again changes nothing)."""
    return decode(*encode(profiles, step))


def max_error(original: np.ndarray, stored: np.ndarray) -> float:
    """Largest coordinate difference (m) between two profile arrays (NaN where both are NaN:
    ignored; NaN in one only: inf)."""
    a, b = np.asarray(original, float), np.asarray(stored, float)
    if not np.array_equal(np.isnan(a), np.isnan(b)):
        return float("inf")
    d = np.abs(a - b)[~np.isnan(a)]
    return float(d.max(initial=0.0))
