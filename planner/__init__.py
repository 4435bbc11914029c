"""The planner: correction limits, kinematic feasibility, the safety rule and one correction
table per application program (``planner.points``: where to put correction points).

The face: :func:`plan_cell` once per cell and training, then :func:`distribute` per run.
"""

from .distribute import CellPlan, distribute, plan_cell, point_estimates
from .limits import LimitsProblem
from .safety import apply_on_reject
from .table import STATUSES, CorrectionRow, CorrectionTable

__all__ = [
    "STATUSES",
    "CellPlan",
    "CorrectionRow",
    "CorrectionTable",
    "LimitsProblem",
    "apply_on_reject",
    "distribute",
    "plan_cell",
    "point_estimates",
]
