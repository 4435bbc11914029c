"""Do a robot's correction limits admit what the work object's tolerances ask of it?

Each application robot's limits (``[robots.NAME.limits]``) bound the correction of every
path point. Over work objects the needed correction at a path point varies with the
placement and the production deviations (:func:`planner.hold.between_bodies`, first order,
in the robot's table frame). Where a limit is tighter than that variation, the line clips or
rejects rows on ordinary bodies, and a robot with ``on_reject = "stop"`` stops them: the
limit then protects nothing, it stops production.

:func:`limit_doubts` names, per application program, the worst path point and limit whose
:data:`SIGMAS`-sigma correction exceeds it, and the share of bodies at least that point
alone sends beyond the limit (its axis Gaussian; the share over all points is larger). A
warning of ``pathcorr cell check`` (``--strict``: an error). Pure: a cell in, doubts out
(m and rad inside, mm and deg in the messages).
"""

from __future__ import annotations

import numpy as np
from scipy.special import erfc

from pathcorr.cell.model import ApplicationProgram, Cell
from pathcorr.cell.plausibility import Doubt
from pathcorr.geometry import inverse

from .hold import between_bodies

SIGMAS = 3.0
"""How far into the tolerances a body is expected to go (1-sigma multiples)."""


def correction_sigmas(cell: Cell, program: ApplicationProgram) -> tuple[np.ndarray, np.ndarray]:
    """1-sigma over bodies of the needed correction at each path point of ``program``, in its
    robot's table frame: per translation axis (n, 3) m and its largest axis (n,) m."""
    robot = cell.robot(program.robot)
    T_base_wobj = inverse(robot.T_world_base) @ cell.workobject.T_world_wobj
    R_frame_wobj = T_base_wobj[:3, :3] if robot.frame == "base" else np.eye(3)
    B = between_bodies(cell.workobject, program.points, R_frame_wobj)
    return np.sqrt(np.diagonal(B, axis1=1, axis2=2)), np.sqrt(np.linalg.eigvalsh(B)[:, -1])


def _beyond(limit: float, sigma: float) -> float:
    """Share of a zero-mean Gaussian of 1-sigma ``sigma`` beyond +-``limit``."""
    return float(erfc(limit / (np.sqrt(2.0) * sigma))) if sigma > 0 else 0.0


def limit_doubts(cell: Cell) -> tuple[Doubt, ...]:
    """One doubt per application program whose limits its tolerances exceed (module doc)."""
    wobj = cell.workobject
    rotation = np.hypot(wobj.placement_sigma[3:], wobj.production_sigma[3:]).max()
    out = []
    for program in cell.applications:
        robot = cell.robot(program.robot)
        lim = robot.limits
        axes, largest = correction_sigmas(cell, program)
        worst = []  # (ratio of the 3-sigma correction to the limit, limit field, limit, sigma, point)
        k = int(np.argmax(largest))
        worst.append((SIGMAS * largest[k] / lim.translation, "translation_mm", lim.translation, largest[k],
                      k))
        for a in range(3):
            k = int(np.argmax(axes[:, a]))
            worst.append((SIGMAS * axes[k, a] / lim.dof[a], f"dof_mm[{a}]", lim.dof[a], axes[k, a], k))
        ratio, name, limit, sigma, k = max(worst)
        if ratio > 1.0:
            stop = " (on_reject = stop: those bodies stop the line)" if robot.on_reject == "stop" else ""
            out.append(Doubt(
                f"robots.{robot.name}.limits.{name}",
                f"at {SIGMAS:g} sigma of the work object's placement and production tolerances program "
                f"{program.name!r} needs {SIGMAS * sigma * 1e3:.1f} mm at point {program.points[k].name!r} "
                f"against the limit {limit * 1e3:.1f} mm: at least {100 * _beyond(limit, sigma):.1f} % of "
                f"bodies get rows clipped or rejected{stop}. Widen the limit to at least "
                f"{SIGMAS * sigma * 1e3:.1f} mm or tighten the fixture"))
        rot_lim = min(lim.rotation, float(lim.dof[3:].min()))
        if SIGMAS * rotation > rot_lim:
            out.append(Doubt(
                f"robots.{robot.name}.limits.rotation_deg",
                f"at {SIGMAS:g} sigma the work object's rotation tolerances need "
                f"{np.degrees(SIGMAS * rotation):.2f} deg of program {program.name!r} against the limit "
                f"{np.degrees(rot_lim):.2f} deg: at least {100 * _beyond(rot_lim, rotation):.1f} % of bodies "
                "get rows clipped or rejected"))
    return tuple(out)
