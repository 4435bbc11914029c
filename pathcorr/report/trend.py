"""Control charts over work objects: Shewhart individuals with moving range, and an EWMA.

Pure functions over a matrix of series ``values`` (T runs, S series; NaN where a run has no
value, e.g. a failed point). Phase I / phase II as quality engineers run them: the first
``baseline`` runs fix each series' centre (their mean) and sigma (their sample standard
deviation); every run, baseline included, is then judged against those limits.

Many series are charted at once (every trained DOF of every correction point, and the
work-object pose): with plain 3-sigma limits a chart of 100 series over 50 runs raises about
a dozen false alarms on a stable line. The limits are therefore at ``L`` sigma with ``L``
chosen so that the whole chart (S series x T runs) has a false-alarm probability of about
``alpha`` on a stable, normal line (Bonferroni: ``L = Phi^-1(1 - alpha / (2 S T))``, never
below 3). The same ``L`` is used by the three charts of a series:

* individuals: ``|x - centre| > L sigma``;
* moving range ``|x_t - x_(t-1)|`` (``sqrt(2) sigma`` on a stable line): above
  ``L sqrt(2) sigma``; its mean over the baseline divided by d2 = 1.128 is reported beside
  the sample sigma (a large gap between the two says the baseline itself drifted);
* EWMA ``z_t = lam x_t + (1 - lam) z_(t-1)`` (``z_0`` = centre): outside
  ``centre +- L sigma sqrt(lam / (2 - lam) (1 - (1 - lam)^(2 t)))``.

A missing value (NaN) is not judged and leaves the EWMA where it was.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import norm

from pathcorr.errors import PathcorrError

D2 = 1.128
"""Mean moving range of two normal values in units of their sigma."""
LAMBDA = 0.3
"""EWMA weight of the newest value (0.3: a sustained shift of 3 sigma is seen within a few runs)."""
ALPHA = 0.05
"""False-alarm probability of a whole chart set on a stable line."""
BASELINE = 30
"""Runs of the baseline (phase I) by default; fewer when the archive has fewer."""
MIN_BASELINE = 5
"""Fewest baseline values with which a series' limits are computed."""


class TrendError(PathcorrError):
    """A trend that cannot be computed (too few runs, bad parameters)."""


@dataclass(frozen=True)
class Chart:
    """The control charts of S series over T runs.

    Attributes:
        names: (S,) series names (e.g. ``"S01 y"``, ``"pose rx"``).
        unit: (S,) each series' unit (``"mm"`` or ``"deg"``); values are in it.
        values: (T, S) the charted values (NaN: none in that run).
        centre, sigma: (S,) the baseline's mean and sample standard deviation (NaN when
            the baseline has fewer than :data:`MIN_BASELINE` values).
        sigma_mr: (S,) the baseline's mean moving range / :data:`D2`.
        L: the limits' width in sigma (module docstring).
        lam: the EWMA weight.
        baseline: the number of baseline runs.
        ewma: (T, S) the EWMA; ``ewma_halfwidth`` (T, S) its limit's half width.
        moving_range: (T, S) ``|x_t - x_(t-1)|`` (NaN in the first run or after a gap).
        out_individual, out_mr, out_ewma: (T, S) bool, the value beyond each chart's limits.
    """

    names: tuple[str, ...]
    unit: tuple[str, ...]
    values: np.ndarray
    centre: np.ndarray
    sigma: np.ndarray
    sigma_mr: np.ndarray
    L: float
    lam: float
    baseline: int
    ewma: np.ndarray
    ewma_halfwidth: np.ndarray
    moving_range: np.ndarray
    out_individual: np.ndarray
    out_mr: np.ndarray
    out_ewma: np.ndarray

    @property
    def out(self) -> np.ndarray:
        """(T, S) bool: out of control on any of the three charts."""
        return self.out_individual | self.out_mr | self.out_ewma

    def first_out(self) -> np.ndarray:
        """(S,) index of the first run out of control per series, -1 where none is."""
        o = self.out
        return np.where(o.any(axis=0), np.argmax(o, axis=0), -1)


def limit_width(series: int, runs: int, alpha: float = ALPHA) -> float:
    """``L`` (sigma) for ``series`` x ``runs`` judged values at a false-alarm probability ``alpha``."""
    if not 0.0 < alpha < 1.0:
        raise TrendError(f"alpha must be a probability in (0, 1), got {alpha:g}")
    return max(3.0, float(norm.isf(alpha / (2.0 * max(series * runs, 1)))))


def control_chart(values: np.ndarray, names: Sequence[str], unit: Sequence[str], *,
                  baseline: int | None = None, lam: float = LAMBDA, alpha: float = ALPHA) -> Chart:
    """The :class:`Chart` of ``values`` (T, S); ``baseline`` runs (default ``min(30, T)``)."""
    x = np.asarray(values, dtype=float)
    if x.ndim != 2 or x.shape[1] != len(names) or len(unit) != len(names):
        raise TrendError(f"values must be (runs, {len(names)}) for {len(names)} names, got {x.shape}")
    T, S = x.shape
    if T < MIN_BASELINE:
        raise TrendError(f"a trend needs at least {MIN_BASELINE} runs, got {T}")
    b = min(BASELINE, T) if baseline is None else baseline
    if not MIN_BASELINE <= b <= T:
        raise TrendError(f"the baseline must be {MIN_BASELINE}..{T} runs (the runs charted), got {b}")
    if not 0.0 < lam <= 1.0:
        raise TrendError(f"the EWMA weight must be in (0, 1], got {lam:g}")
    base = x[:b]
    enough = np.sum(np.isfinite(base), axis=0) >= MIN_BASELINE
    with np.errstate(invalid="ignore", divide="ignore"):
        centre = np.where(enough, np.nanmean(np.where(enough, base, 0.0), axis=0), np.nan)
        sigma = np.where(enough, np.nanstd(np.where(enough, base, 0.0), axis=0, ddof=1), np.nan)
    mr = np.full_like(x, np.nan)
    mr[1:] = np.abs(np.diff(x, axis=0))
    mr_base = mr[1:b]
    has_mr = np.sum(np.isfinite(mr_base), axis=0) > 0
    sigma_mr = np.full(S, np.nan)
    sigma_mr[has_mr] = np.nanmean(mr_base[:, has_mr], axis=0) / D2
    L = limit_width(S, T, alpha)
    z, ewma, half = centre.copy(), np.full_like(x, np.nan), np.full_like(x, np.nan)
    seen = np.zeros(S)
    for t in range(T):
        ok = np.isfinite(x[t]) & enough
        z = np.where(ok, lam * x[t] + (1.0 - lam) * z, z)
        seen += ok
        ewma[t] = np.where(enough, z, np.nan)
        half[t] = L * sigma * np.sqrt(lam / (2.0 - lam) * (1.0 - (1.0 - lam) ** (2.0 * np.maximum(seen, 1))))
    with np.errstate(invalid="ignore"):
        out_i = np.abs(x - centre) > L * sigma
        out_mr = mr > L * np.sqrt(2.0) * sigma
        out_e = (np.abs(ewma - centre) > half) & np.isfinite(x)
    return Chart(tuple(names), tuple(unit), x, centre, sigma, sigma_mr, L, lam, b, ewma, half, mr,
                 out_i, out_mr, out_e)
