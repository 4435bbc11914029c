"""Does a run's data fit its noise model? A consistency check that needs no truth.

**The statistic (innovation form).** In whitened units the linearised run is
``z = H x + e`` with ``e ~ N(0, I_m)`` (m measured rows), ``x = [theta, d]`` with the
Gaussian prior ``N(0, P0)`` (placement and OU chain). The cost the estimate minimises,
measurement rows plus prior rows, has at its minimum

    q = min_x |z - H x|^2 + x^T P0^-1 x = z^T (I + H P0 H^T)^-1 z = z^T S^-1 z

(completing the square; ``S = cov(z)``), so ``q ~ chi2(m)`` *exactly*: ``E[q] = m``, the
number of measured rows, whatever the prior. :func:`check` evaluates the cost at the
estimate: the whitened measurement residuals ``r_i^T C_i^-1 r_i`` of the points kept plus
the prior rows (placement and OU chain, computed here from the problem, not from GTSAM).

The measurement part alone has ``E[|r|^2] = tr(S^-1) = m - tr(H P_post H^T)`` (the trace
of the residual-maker), which the hat blocks would give; it is *not* used: where the
production tolerance is wide compared with the noise the deviations absorb almost every row
(the default cell: 3.1 of 104 rows remain), so it has hardly any power, and its
distribution is a weighted chi-square whose weights need the cross-point covariances.

**Per feature kind** the run-level ``q`` does not split, so each kind uses the sum of its
points' squared predictive (leave-one-out) norms (:mod:`estimation.predictive`): each is
``chi2(k_i)`` exactly, so the sum's expectation is the kind's measured rows exactly; the
terms are correlated (shared pose, neighbours), so its chi-square p-value is approximate
(anti-conservative: the sum's variance is larger). A kind is flagged at the threshold
divided by the number of kinds.

**Outliers.** Points the estimate flags as outliers (or rejected with the outlier weight)
are left out of both sums and their rows out of the degrees of freedom: a wrong feature is
that point's failure, not the noise model's, so a few of them do not fail a good run. So
that they cannot hide a bad run, a run whose outliers exceed
:data:`MAX_OUTLIER_FRACTION` of its measured points is flagged as a mismatch too.

Residual scale ``sqrt(q / dof)``: the factor by which the modelled noise would have to be
larger to explain the residuals (``1`` when consistent).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import special

from pathcorr.errors import EstimationError

from .estimate import OUTLIER_WEIGHT, Estimate
from .marginals import JointBlocks
from .model import Whitening, whiten_measurements

ON_MISMATCH: tuple[str, ...] = ("flag", "inflate", "refuse")
"""What a run flagged as inconsistent does: report only, inflate its covariances by
``scale^2``, or have all its table rows rejected."""

MAX_OUTLIER_FRACTION = 0.2
"""More outliers than this fraction of the measured points flags the run."""


@dataclass(frozen=True)
class KindConsistency:
    """The check of one feature kind: ``nis`` (sum of squared predictive norms), ``dof``
    (its measured rows), ``scale`` ``sqrt(nis / dof)``, approximate ``p_value``, ``points``
    kept, ``outliers`` left out, ``flagged``."""

    kind: str
    nis: float
    dof: int
    scale: float
    p_value: float
    points: int
    outliers: int
    flagged: bool


@dataclass(frozen=True)
class Consistency:
    """Whether one run's residuals fit its noise model (see the module docstring).

    Attributes:
        nis: the cost at the estimate (measurement rows of the kept points + prior rows),
            chi2(dof) when the model holds.
        dof: measured rows of the kept points.
        scale: ``sqrt(nis / dof)`` (NaN without measurements).
        p_value: ``P(chi2(dof) >= nis)``.
        outliers: measured points left out as outliers; ``measured``: measured points.
        per_kind: one :class:`KindConsistency` per feature kind (sorted by name).
        p_threshold: the run is flagged below it (a kind below ``p_threshold / kinds``).
        flagged: the residuals do not fit the noise model.
        message: one line for people, e.g. ``"model mismatch: residual scale 3.7x the
            modelled noise (p = 1e-09)"``.
        action: what the run did about it: ``"none"`` (consistent, or not acted on yet) or
            one of :data:`ON_MISMATCH` (set by the caller that applies the cell's setting).
        training_scale, training_p: the run's training checked against the same noise model
            (:mod:`pathcorr.correction.training_check`; NaN: not checked), set with
            :meth:`with_training`; a flagged training flags every run made with it.
    """

    nis: float
    dof: int
    scale: float
    p_value: float
    outliers: int
    measured: int
    per_kind: tuple[KindConsistency, ...]
    p_threshold: float
    flagged: bool
    message: str
    action: str = "none"
    training_scale: float = float("nan")
    training_p: float = float("nan")

    def with_training(self, scale: float, p_value: float, flagged: bool, message: str) -> Consistency:
        """This run's check joined with its training's (``message`` names the training's
        reasons): flagged when either is."""
        if not flagged:
            return replace(self, training_scale=float(scale), training_p=float(p_value))
        text = message if not self.flagged else f"{message}; {self.message.removeprefix('model mismatch: ')}"
        return replace(self, training_scale=float(scale), training_p=float(p_value), flagged=True,
                       message=text)

    @property
    def inflation(self) -> float:
        """Covariance factor of ``on_mismatch = "inflate"``: the square of the largest residual
        scale, of the run or of a flagged kind (conservative for the others), at least 1."""
        scales = [self.scale, *(k.scale for k in self.per_kind if k.flagged)]
        return max([1.0, *(s for s in scales if np.isfinite(s))]) ** 2

    def line(self) -> str:
        """One report line: the message, the scale per kind and what the run did."""
        kinds = ", ".join(f"{k.kind} {k.scale:.2f}x" + (" (mismatch)" if k.flagged else "")
                          for k in self.per_kind)
        done = {"inflate": f"; covariances inflated by {np.sqrt(self.inflation):.2f}^2",
                "refuse": "; run refused: every table row rejected"}.get(self.action, "")
        return f"{self.message}" + (f"; per kind: {kinds}" if kinds else "") + done

    def summary(self) -> dict:
        """JSON-ready dict (docs/run-json.md ``estimate.consistency``); NaN as None."""
        def num(x: float) -> float | None:
            return float(x) if np.isfinite(x) else None
        return {
            "flagged": self.flagged, "message": self.message, "action": self.action,
            "scale": num(self.scale), "nis": num(self.nis), "dof": self.dof,
            "p_value": num(self.p_value), "p_threshold": self.p_threshold,
            "outliers": self.outliers, "measured": self.measured, "inflation": self.inflation,
            "training_scale": num(self.training_scale), "training_p": num(self.training_p),
            "per_kind": {k.kind: {"scale": num(k.scale), "nis": num(k.nis), "dof": k.dof,
                                  "p_value": num(k.p_value), "points": k.points,
                                  "outliers": k.outliers, "flagged": k.flagged}
                         for k in self.per_kind},
        }


def prior_cost(est: Estimate) -> float:
    """Whitened prior rows at the estimate: placement ``|theta / sigma|^2`` plus the OU chain
    (first point of each feature ``|d / sigma|^2``, each link
    ``|(d_next - a d) / (sigma sqrt(1 - a^2))|^2``)."""
    problem, chain, d = est.problem, est.chain, est.deviations
    sigma = problem.deviation_sigma
    cost = float(np.sum((est.theta / problem.placement_sigma) ** 2))
    cost += float(np.sum((d[chain.first] / sigma) ** 2))
    src = np.flatnonzero(chain.next_point >= 0)
    a = chain.link_a[src][:, None]
    link = (d[chain.next_point[src]] - a * d[src]) / (sigma * np.sqrt(1.0 - a**2))
    return cost + float(np.sum(link**2))


def _p_text(p: float) -> str:
    return f"{p:.2g}" if p >= 1e-300 else "< 1e-300"


def _chi2_sf(x: float, dof: int) -> float:
    return float(special.chdtrc(dof, x)) if dof else 1.0


def check(est: Estimate, kinds: np.ndarray | None = None, p_threshold: float = 1e-3,
          rows: Whitening | None = None) -> Consistency:
    """The consistency of one joint estimate (see the module docstring).

    Args:
        est: the estimate of a run (:func:`estimation.estimate`).
        kinds: (N,) str, the feature kind of each point (the cell's section kinds); None
            groups by feature index.
        p_threshold: in (0, 1): flag the run when its p-value is below it.
        rows: the whitening rows of ``est.problem`` if at hand
            (:meth:`estimation.PriorGraph.whitening`); made here otherwise.
    """
    if not 0.0 < p_threshold < 1.0:
        raise EstimationError(f"consistency p_threshold: must be in (0, 1), got {p_threshold!r}")
    problem = est.problem
    n = problem.n_points
    kinds = problem.feature.astype(str) if kinds is None else np.asarray(kinds, dtype=str)
    if kinds.shape != (n,):
        raise EstimationError(f"consistency kinds: expected ({n},) one per point, got {kinds.shape}")
    if rows is not None and not rows.fits(problem):
        raise EstimationError("consistency rows: made for another noise model than the estimate's problem")
    meas = whiten_measurements(problem, rows, est.corrections)  # at the estimate (estimation.seam)
    idx = meas.index
    residual = np.einsum("mij,mj->mi", meas.W, est.corrections[idx]) - meas.z
    out = est.outlier[idx] | (est.weights[idx] <= 2.0 * OUTLIER_WEIGHT)
    kept = ~out
    dof = int(meas.rows[kept].sum())
    nis = float(np.sum(residual[kept] ** 2)) + prior_cost(est)
    p_value = _chi2_sf(nis, dof)
    scale = float(np.sqrt(nis / dof)) if dof else float("nan")
    names = sorted(set(kinds[idx].tolist()))
    per_kind = []
    loo = est.whitened_residual[idx] ** 2
    for kind in names:
        sel = kinds[idx] == kind
        k_dof = int(meas.rows[sel & kept].sum())
        k_nis = float(loo[sel & kept].sum())
        k_p = _chi2_sf(k_nis, k_dof)
        per_kind.append(KindConsistency(
            kind=kind, nis=k_nis, dof=k_dof, scale=float(np.sqrt(k_nis / k_dof)) if k_dof else float("nan"),
            p_value=k_p, points=int(np.sum(sel & kept)), outliers=int(np.sum(sel & out)),
            flagged=len(names) > 1 and k_p < p_threshold / len(names)))
    n_out, n_meas = int(out.sum()), int(idx.size)
    reasons = []
    if p_value < p_threshold:
        reasons.append(f"residual scale {scale:.2f}x the modelled noise (p = {_p_text(p_value)})")
    reasons += [f"{k.kind} residual scale {k.scale:.2f}x (p = {_p_text(k.p_value)})"
                for k in per_kind if k.flagged]
    if n_out > MAX_OUTLIER_FRACTION * n_meas:
        reasons.append(f"{n_out} of {n_meas} measured points are outliers")
    if reasons:
        message = "model mismatch: " + "; ".join(reasons)
    elif dof == 0:
        message = "no measurement to check the noise model with"
    else:
        message = f"consistent: residual scale {scale:.2f}x the modelled noise (p = {_p_text(p_value)})"
    return Consistency(nis=nis, dof=dof, scale=scale, p_value=p_value, outliers=n_out,
                       measured=n_meas, per_kind=tuple(per_kind), p_threshold=float(p_threshold),
                       flagged=bool(reasons), message=message)


def inflated(est: Estimate, factor: float) -> Estimate:
    """``est`` with every posterior covariance (pose, corrections, joint blocks) times
    ``factor`` (the squared residual scale). :meth:`Estimate.predict` then scales the
    estimated neighbours' part of a prediction; the OU bridge's own prior variance between
    them is a tolerance, not a measurement, and stays."""
    if not (np.isfinite(factor) and factor > 0.0):
        raise EstimationError(f"covariance inflation factor: must be finite and > 0, got {factor!r}")
    j = est.joint
    joint = JointBlocks(T=j.T * factor, dd=j.dd * factor, dT=j.dT * factor, d_next=j.d_next * factor)
    return replace(est, T_cov=est.T_cov * factor, cov=est.cov * factor, joint=joint)

