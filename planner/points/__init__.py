"""Correction-point planning: how many correction points, and where (paper sec. 6).

An offline system samples the path at discrete correction points; between them the
correction is a prediction. This package chooses the points of the measurement program so
that every application point meets its tolerance at a stated confidence with as few points,
and as short a measurement run, as it can.

:mod:`.design` states the planning problem (feature templates, requirements),
:mod:`.criterion` predicts what a layout of points achieves, :mod:`.selection` chooses the
points, :mod:`.effort` judges a plan against what was asked (a best effort where a tolerance
cannot be met), :mod:`.report` describes a plan for people and :mod:`.cellfile` writes the planned
cell file.

Units: SI (m, s) inside; the cell file written by :func:`planned_cell_data` speaks mm and deg.
"""

from .cellfile import dumps_toml, planned_cell_data, planned_cell_text
from .criterion import SETTINGS, Evaluation, evaluate, layout_cell, run_times
from .design import (
    CANDIDATE_STEP,
    DEFAULT_CONFIDENCE,
    JUDGED_DEFAULT,
    FeatureTemplate,
    PointsDesign,
    Requirements,
    feature_models,
    make_design,
    requirements,
    requirements_at,
)
from .effort import BEST_EFFORT, Shortfall, best_effort, met_as_asked, robot_floor, shortfalls
from .report import feature_profile, plan_report
from .selection import MAX_PASSES, PointsPlan, cell_plan, even_positions, plan_even, plan_points

__all__ = [
    "BEST_EFFORT",
    "CANDIDATE_STEP",
    "DEFAULT_CONFIDENCE",
    "JUDGED_DEFAULT",
    "MAX_PASSES",
    "SETTINGS",
    "Evaluation",
    "FeatureTemplate",
    "PointsDesign",
    "PointsPlan",
    "Requirements",
    "Shortfall",
    "best_effort",
    "cell_plan",
    "dumps_toml",
    "evaluate",
    "even_positions",
    "feature_models",
    "feature_profile",
    "layout_cell",
    "make_design",
    "met_as_asked",
    "plan_even",
    "plan_points",
    "plan_report",
    "planned_cell_data",
    "planned_cell_text",
    "requirements",
    "requirements_at",
    "robot_floor",
    "run_times",
    "shortfalls",
]
