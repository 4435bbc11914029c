"""The safety rule: statuses of a program's points and what a robot gets for a bad one.

Statuses (:data:`planner.table.STATUSES`), decided in this order:

1. ``unavailable``: the estimate has no finite correction for the point.
2. ``flagged``: the predicted 1-sigma exceeds the robot's ``process_tolerance``; such a
   point takes no part in the limits (it breaks the rate chain) and carries zeros.
3. ``rejected``: the limits or the kinematics could not produce a correction (solver or
   NLP failure), they took off more than the process accepts (more than the robot's
   ``process_tolerance`` of translation, or more than its rotation limit of rotation: the
   estimate asked for over twice the allowed rotation), or the final check
   (:func:`judge`) finds the correction beyond a limit by more than :data:`VERIFY`.
4. ``clipped``: a limit or a kinematic rule moved the correction (the row says which
   and by how much).
5. ``predicted``: a correction point the point relies on was not measured in this run.
6. ``ok``.

Then the robot's ``on_reject`` decides what a rejected, flagged or unavailable row
carries: ``"nominal"`` zeros (status kept), ``"stop"`` zeros with status rejected (flagged
rows too: the robot stops; unavailable rows stay unavailable, which the robot treats as
rejected), ``"last_good"`` the previous run's row of that point when it was applied
(marked ``held``) and holding it is honest (:mod:`planner.hold`: its sigma includes the
variation between work objects and must be within the tolerance, and it must keep the rate
limit with its applied neighbours), zeros otherwise. Nothing beyond a limit is ever in an
applied row.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pathcorr.cell.model import ON_REJECT, Limits
from pathcorr.errors import PlanningError, unknown_choice

from .hold import HoldCheck, hold_rows
from .table import APPLIED, CorrectionRow, CorrectionTable

MOVED = 1e-9
"""m or rad: a correction that differs from its estimate by more than this was clipped."""
VERIFY = 1e-9
"""m or rad: largest excess over a limit an applied row may show (solver tolerance)."""


def judge(c: np.ndarray, x: np.ndarray, sigma: np.ndarray, finite: np.ndarray,
          failed: np.ndarray, predicted: np.ndarray, labels: list[str], tolerance: float,
          limits: Limits, rate_bound: np.ndarray) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Status (n,) of every point (module docstring), its limit label and ``clipped_by``.

    ``c`` estimated and ``x`` limited corrections (n, 6), table frame, m, rad; ``sigma``
    (n,) m; ``finite``, ``failed``, ``predicted`` (n,) bool; ``labels`` (n,) what bounded
    each point (or made it fail); ``rate_bound`` (n - 1,) m. ``clipped_by`` (n,) is the
    rotation (rad) taken off for "rotation" and the translation (m) otherwise.
    """
    off = x - c
    off_t, off_r = np.linalg.norm(off[:, :3], axis=1), np.linalg.norm(off[:, 3:], axis=1)
    moved = np.abs(off).max(axis=1) > MOVED
    label = np.array(labels, dtype=object).reshape(-1)
    label[~(moved | failed)] = ""
    rotational = label == "rotation"
    amount = np.where(moved, np.where(rotational, off_r, off_t), 0.0)
    status = np.where(moved, "clipped", np.where(predicted, "predicted", "ok")).astype(object)
    over = np.maximum.reduce([np.linalg.norm(x[:, :3], axis=1) - limits.translation,
                              np.linalg.norm(x[:, 3:], axis=1) - limits.rotation,
                              np.max(np.abs(x) - limits.dof, axis=1)])
    status[failed | (off_t > tolerance) | (off_r > limits.rotation) | (over > VERIFY)] = "rejected"
    status[sigma > tolerance] = "flagged"
    status[~finite] = "unavailable"
    untouched = ~finite | (sigma > tolerance)  # took no part in the limits
    amount[untouched] = 0.0
    label[untouched] = ""
    labels = label.tolist()
    # The rate limit between applied neighbours (a rejected point breaks the path).
    steep = np.linalg.norm(np.diff(x[:, :3], axis=0), axis=1) - rate_bound > VERIFY
    for i in np.flatnonzero(steep):
        if status[i] in APPLIED and status[i + 1] in APPLIED:
            status[i + 1], labels[i + 1] = "rejected", "rate"
    return status, labels, amount


def rows(names: tuple[str, ...], status: np.ndarray, x: np.ndarray, sigma: np.ndarray,
         labels: list[str], amount: np.ndarray) -> list[CorrectionRow]:
    """The rows: applied ones carry ``x`` and ``sigma``, flagged ones zeros and ``sigma``,
    rejected and unavailable ones zeros and 0."""
    applied = np.isin(status, APPLIED)
    x = np.where(applied[:, None], x, 0.0)
    sigma = np.where(applied | (status == "flagged"), sigma, 0.0)
    return CorrectionRow.many(names, status.tolist(), x, sigma.tolist(), labels, amount.tolist())


def apply_on_reject(rows: list[CorrectionRow], on_reject: str,
                    last: CorrectionTable | None, check: HoldCheck | None = None) -> list[CorrectionRow]:
    """What the robot gets for rejected, flagged and unavailable rows (module docstring).

    ``last`` is the previous run's table of the same program (for ``"last_good"``); its
    rows are matched by index and name; ``check`` (required for ``"last_good"``) is what a
    held row is checked against (:func:`planner.hold.hold_rows`).
    """
    if on_reject not in ON_REJECT:
        raise PlanningError(unknown_choice("on_reject", on_reject, ON_REJECT))
    if on_reject == "last_good":
        if check is None:
            raise PlanningError("on_reject 'last_good' needs the hold check (planner.hold.HoldCheck)")
        return hold_rows(list(rows), last, check)
    out = list(rows)
    if on_reject == "stop":
        for i, row in enumerate(rows):
            if row.status == "flagged":
                out[i] = replace(row, status="rejected", sigma=0.0)
    return out
