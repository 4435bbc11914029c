"""The time a call spends inside the compiled solvers (GTSAM, Clarabel), by cProfile.

What no Python-side work can remove: the floor of a design that must call these solvers.
cProfile books pybind11 constructors to their caller, so the loop that constructs GTSAM's
``JacobianFactor`` objects (``measurement_factors``) counts as GTSAM's too.
"""

from __future__ import annotations

import cProfile
import pstats
from collections.abc import Callable

NATIVE = ("gtsam", "DefaultSolver", "measurement_factors")
"""cProfile entries counted: GTSAM's compiled calls, Clarabel's solver methods, and the loop
that constructs GTSAM's factors."""


def native_seconds(fn: Callable[[], object]) -> float:
    """Seconds that cProfile attributes (own time) to :data:`NATIVE` entries while ``fn`` runs."""
    profile = cProfile.Profile()
    profile.runcall(fn)
    stats = pstats.Stats(profile).stats  # {(file, line, name): (cc, nc, tottime, cumtime, callers)}
    return sum(v[2] for k, v in stats.items() if any(n in f"{k[0]}:{k[2]}" for n in NATIVE))
