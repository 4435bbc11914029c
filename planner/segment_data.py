"""The data of one segment QP of the planner, in limit units (:mod:`planner.segment_qp`).

Shared by the solvers (:mod:`planner.segment_qp`) and their retries
(:mod:`planner.segment_rescue`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Packed:
    """The data of one segment QP of ``m`` points, limit units (see module docstring).

    ``G`` (m, 6, 6), ``c`` (m, 6), ``box`` (m, 6), ``rate`` (m - 1,), ``a_prev``/``a_next``
    (m, 3), ``b_prev``/``b_next`` (m,).
    """

    G: np.ndarray
    c: np.ndarray
    box: np.ndarray
    rate: np.ndarray
    a_prev: np.ndarray
    b_prev: np.ndarray
    a_next: np.ndarray
    b_next: np.ndarray

    @property
    def m(self) -> int:
        """Number of points."""
        return self.c.shape[0]
