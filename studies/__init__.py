"""Reproducible planning studies (paper sec. 6): each is a module with ``main(argv)``.

``pathcorr study NAME [--quick] [--out DIR] [--seed N]`` runs one; every study writes a
table (CSV and Markdown), a figure (PNG) and a Markdown file stating its question, its
setup and its answer (generated from the computed numbers) to its output folder
(:mod:`studies.common`). The full runs' outputs are committed under ``studies/results/``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from pathcorr.errors import PathcorrError, unknown_choice

STUDIES: dict[str, str] = {
    "density": "error at the application points vs correction points per metre (planner, even, 10 ms)",
    "compensation": "approximate positioning with and without eq. 8 vs zone, speed, jitter; run time",
    "robots": "corrections applied by the measuring robot vs by other robots, eq. 8 vs joint",
    "estimators": "per-point eq. 8 vs joint estimate vs frame shift only vs the bound",
    "line": "a line: re-finds against the carried shape vs carrying vs a full re-measurement per station",
}
"""Study name -> what it answers (module ``studies.<name>``)."""


def study_main(name: str) -> Callable[[list[str] | None], int]:
    """The ``main(argv)`` of study ``name``; unknown names list the valid ones."""
    if name not in STUDIES:
        raise PathcorrError(unknown_choice("study", name, list(STUDIES)))
    return importlib.import_module(f"studies.{name}").main
