"""The ``last_good`` rule: a rejected row holds the previous work object's row, honestly.

A held row is the previous run's applied correction put on a *new* body. That body's needed
correction differs from the previous body's by the variation between work objects
(placement and production deviation, independent draws from the cell's tolerances), so the
error of a held row is ``c_new - c_prev + e_prev`` with covariance ``2 B + C_prev``, where
``B`` (:func:`between_bodies`) is the covariance of the needed correction at the path point
over work objects and ``C_prev`` the previous row's own error. Its 1-sigma (largest axis) is

    sigma_held = sqrt(sigma_prev^2 + 2 lambda_max(B))

(``sigma_prev`` of a fresh row covers ``C_prev`` and the robot's accuracy; a row held twice
keeps its held sigma: its error is still ``c_new - c_origin + e_origin``). The row is held
only when that sigma is within the robot's ``process_tolerance`` and it keeps the rate limit
with every applied neighbour (fresh or held); otherwise the row stays as the safety rule
made it (rejected, flagged or unavailable, with zeros).

Under the cell's own model (work objects independent around the nominal) a held row is
never better than no correction (``2 B`` against ``B``); it is right where bodies really
repeat (a fixture offset the prior does not know), and this rule keeps it honest where they
do not. The alternative, holding the previous body's local deviation on top of this run's
pose correction (error ``2 B_production + C``), needs the previous estimate's split into pose
and deviation at every path point, which a correction table does not carry; not done.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from pathcorr.cell.model import PathPoint, WorkObjectConfig
from pathcorr.geometry import skew

from .table import APPLIED, CorrectionRow, CorrectionTable

VERIFY = 1e-9
"""m: excess over the rate bound a held pair may show (as :data:`planner.safety.VERIFY`)."""


def between_bodies(wobj: WorkObjectConfig, points: Sequence[PathPoint],
                   R_frame_wobj: np.ndarray) -> np.ndarray:
    """Covariance (n, 3, 3) m^2 of the needed translation correction at each TCP over bodies.

    First order in the placement ``[t, r]`` (about the work-object origin) and the local
    deviation ``[d_t, d_r]`` at the point's feature point ``p_f`` (work-object axes):
    ``dt = t + r x p_tcp + d_t + d_r x (p_tcp - p_f)``; in the table frame's axes
    (``R_frame_wobj`` (3, 3)).
    """
    p_tcp = np.array([p.T_wobj_tcp[:3, 3] for p in points]).reshape(-1, 3)
    p_f = np.array([p.T_wobj_feature[:3, 3] for p in points]).reshape(-1, 3)
    out = np.zeros((len(p_tcp), 3, 3))
    for arm, sigma in ((p_tcp, wobj.placement_sigma), (p_tcp - p_f, wobj.production_sigma)):
        A = np.concatenate([np.broadcast_to(np.eye(3), (len(arm), 3, 3)), -skew(arm)], axis=2)
        out += A @ np.diag(np.asarray(sigma, dtype=float) ** 2) @ np.swapaxes(A, 1, 2)
    return R_frame_wobj @ out @ R_frame_wobj.T


@dataclass(frozen=True)
class HoldCheck:
    """What a held row is checked against: ``between`` (n, 3, 3) m^2 (:func:`between_bodies`,
    table frame), ``rate_bound`` (n - 1,) m between neighbours, ``tolerance`` m (the robot's
    process tolerance)."""

    between: np.ndarray
    rate_bound: np.ndarray
    tolerance: float

    def held_sigma(self, i: int, previous: CorrectionRow) -> float:
        """1-sigma (m) of ``previous`` applied to this body at point ``i`` (module docstring)."""
        if previous.held:
            return previous.sigma
        return float(np.sqrt(previous.sigma**2 + 2.0 * np.linalg.eigvalsh(self.between[i])[-1]))


def hold_rows(rows: list[CorrectionRow], last: CorrectionTable | None,
              check: HoldCheck) -> list[CorrectionRow]:
    """``rows`` with rejected, flagged and unavailable rows held from ``last`` where honest.

    ``last`` is the previous run's table of the program (matched by index and name). A held
    row carries the previous correction with :meth:`HoldCheck.held_sigma`; it is dropped (the
    row stays as it was) when that sigma exceeds the tolerance or when it breaks the rate
    limit with an applied neighbour (dropped in path order until every applied pair keeps it).
    """
    out = list(rows)
    if last is None:
        return out
    for i, row in enumerate(rows):
        if row.status in APPLIED or i >= len(last.rows):
            continue
        previous = last.rows[i]
        if previous.name != row.name or previous.status not in APPLIED:
            continue
        sigma = check.held_sigma(i, previous)
        if sigma <= check.tolerance:
            out[i] = replace(previous, sigma=sigma, held=True)
    while True:
        applied = np.array([r.status in APPLIED for r in out])
        x = np.array([r.correction[:3] for r in out]).reshape(-1, 3)
        steep = np.linalg.norm(np.diff(x, axis=0), axis=1) - check.rate_bound > VERIFY
        broken = [i for i in np.flatnonzero(steep & applied[:-1] & applied[1:])
                  if out[i].held or out[i + 1].held]
        if not broken:
            return out
        i = int(broken[0])
        k = i + 1 if out[i + 1].held else i  # drop the later held row of the pair
        out[k] = rows[k]
