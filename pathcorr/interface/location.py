"""LOCATION: a run's work-object pose correction as the frame shift a robot applies to its program.

The pre-locating design (docs/cells.md, frame-rail-kr210): the measurement robot measures the
work object once at the taught poses, asks for LOCATION, moves its measurement program's frame
by it and measures the run that counts there. Eq. 8's ``P (x - x0)`` carries the shift because
the robot reports where it was.

Wire: ``shift_mm_deg`` = ``correction_to_mm_deg(theta)`` of the estimate's ``T =
correction_pose(theta)``: a translation ``d`` (mm) and a rotation vector ``r`` (deg) about the
work-object origin, work-object axes; a taught pose ``(p, R)`` moves to ``(Rot(r) p + d, Rot(r) R)``,
i.e. ``T @ T_wobj_tcp``. ``sigma_mm_deg``: the square roots of ``T_cov``'s diagonal.
"""

from __future__ import annotations

import numpy as np

from pathcorr.geometry import correction_from_mm_deg, correction_pose, correction_to_mm_deg
from pathcorr.interface import messages as m

_ZERO = (0.0,) * 6


def _text(text: str) -> str:
    """``text`` as a wire ``text`` field: printable ASCII, at most 80 characters."""
    return "".join(c if " " <= c <= "~" else "?" for c in text)[:80]


def location_of(run) -> m.Location:
    """The LOCATION reply of a finished run (a :class:`pathcorr.correction.pipeline.RunResult`).

    UNUSABLE (zeros) when the run was refused by its consistency check or its pose estimate
    or sigma is not finite; FLAGGED when the consistency check flagged the run or the estimate
    did not converge (the values are the estimate); else OK.
    """
    est, cons = run.estimate, getattr(run, "consistency", None)
    shift = correction_to_mm_deg(np.asarray(est.theta, dtype=float))
    sigma = correction_to_mm_deg(np.sqrt(np.clip(np.diag(np.asarray(est.T_cov, dtype=float)), 0.0, None)))
    if not (np.all(np.isfinite(shift)) and np.all(np.isfinite(sigma))):
        return m.Location(run.workobject, run.run_id, m.LocationStatus.UNUSABLE, _ZERO, _ZERO,
                          "work-object pose estimate not finite")
    if cons is not None and cons.action == "refuse":
        return m.Location(run.workobject, run.run_id, m.LocationStatus.UNUSABLE, _ZERO, _ZERO,
                          _text(f"run refused: {cons.message}"))
    status, reason = m.LocationStatus.OK, ""
    if cons is not None and cons.flagged:
        status, reason = m.LocationStatus.FLAGGED, _text(cons.message)
    elif not est.converged:
        status, reason = m.LocationStatus.FLAGGED, "joint estimate did not converge"
    return m.Location(run.workobject, run.run_id, status, tuple(float(v) for v in shift),
                      tuple(float(v) for v in sigma), reason)


def location_reply(hub, req: m.LocationRequest) -> m.Location:
    """The LOCATION reply of ``hub``'s run of ``req.workobject`` ("" = the latest); NO_RUN and
    BUSY as for CORRECTIONS_REQUEST (:meth:`pathcorr.interface.hub.Hub.finished_run`)."""
    return location_of(hub.finished_run(req.workobject))


def usable(loc: m.Location) -> bool:
    """Whether a robot shifts its program by ``loc``: OK and FLAGGED (logged) are, UNUSABLE not."""
    return loc.status != m.LocationStatus.UNUSABLE


def shift_pose(loc: m.Location) -> np.ndarray:
    """The frame shift (4, 4) of a LOCATION (identity when UNUSABLE): taught ``T_wobj_tcp`` ->
    ``shift_pose(loc) @ T_wobj_tcp`` (m, rad inside)."""
    if not usable(loc):
        return np.eye(4)
    return correction_pose(correction_from_mm_deg(np.array(loc.shift_mm_deg, dtype=float)))
