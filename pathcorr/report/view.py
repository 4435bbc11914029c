"""What the page of one run shows, from an in-process job or from an archived run.

:class:`RunView` holds plain arrays in SI units (m, rad; work-object frame for positions and
the joint estimate): it is built by :func:`view_of_run` from a cell, the run's per-point
corrections, its estimate and tables (the same for ``pathcorr run`` and an archived run),
and rendered by :mod:`pathcorr.report.page`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pathcorr.cell.model import Cell
from planner.outcome import ProgramOutcome, run_outcomes
from planner.table import CorrectionTable


@dataclass(frozen=True)
class ProgramView:
    """One application program: its nominal path ``p_wobj`` (M, 3) m, its table, what needs
    attention (:class:`planner.outcome.ProgramOutcome`), each row's reasons (M,) and the
    feature each path point is on (M,)."""

    table: CorrectionTable
    p_wobj: np.ndarray
    outcome: ProgramOutcome
    reasons: tuple[tuple[str, ...], ...]
    features_of: tuple[str, ...] = ()

    @property
    def passed(self) -> np.ndarray:
        """(M,) bool: the row is applied and within the robot's 1-sigma tolerance."""
        tol = self.outcome.tolerance_mm * 1e-3
        return np.array([r.status in ("ok", "clipped", "predicted") and r.sigma <= tol
                         for r in self.table.rows], dtype=bool)


@dataclass(frozen=True)
class RunView:
    """One run as the page shows it.

    Attributes:
        title: cell and run, for the page's heading.
        point_names, features, dofs: per correction point (N).
        p_wobj: (N, 3) m nominal correction-point positions, work-object frame.
        correction: (N, 6) m, rad the joint estimate's correction, work-object axes.
        sigma: (N,) m the largest principal 1-sigma of its translation.
        condition: (N,) the training's condition number (NaN: untrained).
        reasons: (N,) the point's flags (empty: nothing to say).
        theta, theta_sigma: (6,) the work-object pose correction and its 1-sigma (m, rad).
        consistency: the run's consistency summary (:meth:`estimation.consistency.Consistency.summary`).
        features: the work object's seams: name and polyline (k, 3) m.
        programs: the application programs.
    """

    title: str
    point_names: tuple[str, ...]
    features_of: tuple[str, ...]
    dofs: tuple[tuple[str, ...], ...]
    p_wobj: np.ndarray
    correction: np.ndarray
    sigma: np.ndarray
    condition: np.ndarray
    reasons: tuple[tuple[str, ...], ...]
    theta: np.ndarray
    theta_sigma: np.ndarray
    consistency: Mapping | None
    features: tuple[tuple[str, np.ndarray], ...]
    programs: tuple[ProgramView, ...]


def row_reasons(o: ProgramOutcome, names: Sequence[str]) -> tuple[tuple[str, ...], ...]:
    """Per row of a program the reasons it needs attention (clipped by what, rejected, ...)."""
    why: dict[str, list[str]] = {n: [] for n in names}
    for n, lim, v in o.clipped:
        why[n].append(f"clipped by {lim} {v:.3f} {'deg' if lim == 'rotation' else 'mm'}")
    for what, rows in (("rejected", o.rejected), ("flagged", o.flagged), ("held from the last work object",
                                                                           o.held)):
        for n in rows:
            why[n].append(what)
    for n, s in o.out_of_tolerance:
        why[n].append(f"out of tolerance: 1-sigma {s:.3f} mm > {o.tolerance_mm:.3f} mm")
    return tuple(tuple(why[n]) for n in names)


def view_of_run(title: str, cell: Cell, estimate_corrections: np.ndarray, estimate_cov: np.ndarray,
                theta: np.ndarray, T_cov: np.ndarray, tables: Mapping[str, CorrectionTable],
                condition: np.ndarray, point_flags: Sequence[Sequence[str]],
                consistency: Mapping | None) -> RunView:
    """The :class:`RunView` of a run of ``cell``: the estimate's corrections (N, 6) and
    covariances (N, 6, 6), pose ``theta`` (6,) and ``T_cov`` (6, 6), the tables by program,
    each training's condition (N,) and each point's flags."""
    pts = cell.measurement.points
    eig = np.linalg.eigvalsh(np.asarray(estimate_cov)[:, :3, :3])
    outcomes = {o.program: o for o in run_outcomes(cell, tables)}
    programs = []
    for prog in cell.applications:
        if prog.name not in tables:
            continue
        t = tables[prog.name]
        o = outcomes[prog.name]
        programs.append(ProgramView(t, np.array([p.T_wobj_tcp[:3, 3] for p in prog.points]).reshape(-1, 3), o,
                                    row_reasons(o, [r.name for r in t.rows]),
                                    tuple(p.feature for p in prog.points)))
    return RunView(
        title=title, point_names=tuple(p.name for p in pts), features_of=tuple(p.feature for p in pts),
        dofs=tuple(tuple(p.dofs) for p in pts), p_wobj=np.array([p.T_wobj_tcp[:3, 3] for p in pts]),
        correction=np.asarray(estimate_corrections), sigma=np.sqrt(np.maximum(eig[:, -1], 0.0)),
        condition=np.asarray(condition, dtype=float), reasons=tuple(tuple(f) for f in point_flags),
        theta=np.asarray(theta), theta_sigma=np.sqrt(np.maximum(np.diag(T_cov), 0.0)),
        consistency=consistency, features=tuple((f.name, f.points) for f in cell.workobject.features),
        programs=tuple(programs))
