"""What a correction-point plan achieves against what was asked, and a best effort where
the tolerance cannot be met.

An application point whose robot's accuracy alone exceeds its tolerance at the confidence
(:attr:`PointsDesign.reachable` false) can never meet it, whatever the correction points.
It is not dropped: :func:`best_effort` plans it for an error within :data:`BEST_EFFORT`
of its robot's accuracy alone, the best that correction points can do for it.
:func:`shortfalls` says, per program, which points a plan leaves outside the tolerance
asked and why. Units: SI (m) inside.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .design import PointsDesign
from .selection import PointsPlan

BEST_EFFORT = 1.1
"""A point that cannot meet its tolerance is planned for an error of at most this times its
robot's accuracy alone at the confidence (the correction's own error then ~46 % of it)."""


def robot_floor(design: PointsDesign) -> np.ndarray:
    """(Q,) m: the error at the confidence of each application point's robot alone."""
    return design.quantile * design.requirements.robot_sigma


def best_effort(design: PointsDesign) -> PointsDesign:
    """The design with every unreachable point's target raised to :data:`BEST_EFFORT` times
    its robot's accuracy alone (:func:`robot_floor`); reachable points keep theirs."""
    raised = np.where(design.reachable, design.requirements.target, BEST_EFFORT * robot_floor(design))
    return replace(design, requirements=replace(design.requirements, target=raised))


@dataclass(frozen=True)
class Shortfall:
    """The application points of one program a plan leaves outside the tolerance asked.

    ``points``: their names; ``tolerance`` / ``floor`` / ``worst`` (m): the largest tolerance
    asked, robot-alone error and planned error among them; ``reason``: a sentence.
    """

    program: str
    points: tuple[str, ...]
    tolerance: float
    floor: float
    worst: float
    reason: str


def shortfalls(plan: PointsPlan, asked: PointsDesign) -> tuple[Shortfall, ...]:
    """Per program, the points of ``plan`` whose planned error exceeds the tolerance in
    ``asked`` (the design before :func:`best_effort`), and why: the robot's accuracy alone
    exceeds it (planned as a best effort), or no correction point on the candidate grid
    brings the point inside it (given up by the selection), or the plan misses it."""
    req, ev = asked.requirements, plan.evaluation
    floor = robot_floor(asked)
    short = ev.error > req.target * (1 + 1e-9)
    programs = np.array(req.program)
    out = []
    for prog in dict.fromkeys(req.program):
        m = short & (programs == prog)
        if not m.any():
            continue
        unreachable = m & ~asked.reachable
        given_up = m & asked.reachable & ~plan.attained
        parts = []
        if unreachable.any():
            alone = floor[unreachable].max() * 1e3
            why = (f"the robot's accuracy alone ({alone:.3f} mm at the confidence) exceeds the tolerance; "
                   f"planned as a best effort, within {BEST_EFFORT:g} x the robot alone")
            parts.append((unreachable, why))
        if given_up.any():
            parts.append((given_up, "no correction points on the candidate grid bring them inside it "
                                    "(given up)"))
        rest = m & ~unreachable & ~given_up
        if rest.any():
            parts.append((rest, "missed by the plan"))
        reason = parts[0][1] if len(parts) == 1 else \
            "; ".join(f"{int(which.sum())} of them: {why}" for which, why in parts)
        out.append(Shortfall(prog, tuple(np.array(req.name)[m]), float(req.target[m].max()),
                             float(floor[m].max()), float(ev.error[m].max()), reason))
    return tuple(out)


def met_as_asked(plan: PointsPlan, asked: PointsDesign) -> np.ndarray:
    """(Q,) bool: every application point's planned error inside the tolerance asked."""
    return plan.evaluation.error <= asked.requirements.target * (1 + 1e-9)
