"""What each robot gets, point by point: the rows of a table that need a person's attention.

From a program's :class:`~planner.table.CorrectionTable`, its robot's tolerance and its
``on_reject`` rule: which rows were clipped (by which limit and how much), rejected, flagged,
held from the previous work object, predicted (no measurement of their own) and out of
tolerance (predicted 1-sigma above the robot's ``process_tolerance``), and whether the line
must stop (``on_reject = "stop"`` and a row rejected or out of tolerance). Pure: reports and
exit codes are built from it (``pathcorr run``, ``pathcorr runs show``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from pathcorr.cell.model import Cell
from planner.table import CorrectionTable

STOP_EXIT = 4
"""Exit code of ``pathcorr run`` when a program whose robot has ``on_reject = "stop"`` got a
rejected row or a row out of tolerance (docs/run-json.md)."""


@dataclass(frozen=True)
class ProgramOutcome:
    """The rows of one program that need attention (names in program order).

    ``clipped``: (name, limit, amount) with amount in mm (deg for the rotation limit);
    ``out_of_tolerance``: (name, predicted 1-sigma mm); ``stop``: the robot's rule says stop.
    """

    program: str
    robot: str
    on_reject: str
    tolerance_mm: float
    clipped: tuple[tuple[str, str, float], ...]
    rejected: tuple[str, ...]
    flagged: tuple[str, ...]
    held: tuple[str, ...]
    predicted: tuple[str, ...]
    out_of_tolerance: tuple[tuple[str, float], ...]

    @property
    def stop(self) -> bool:
        """True when the robot's ``on_reject = "stop"`` and a row is rejected or out of tolerance."""
        return self.on_reject == "stop" and bool(self.rejected or self.out_of_tolerance)


def program_outcome(table: CorrectionTable, tolerance: float, on_reject: str) -> ProgramOutcome:
    """The :class:`ProgramOutcome` of ``table``; ``tolerance`` (m) the robot's 1-sigma tolerance."""
    rows = table.rows
    clipped = tuple((r.name, r.limit, r.clipped_by * (math.degrees(1.0) if r.limit == "rotation" else 1e3))
                    for r in rows if r.status == "clipped")
    return ProgramOutcome(
        program=table.program, robot=table.robot, on_reject=on_reject, tolerance_mm=tolerance * 1e3,
        clipped=clipped,
        rejected=tuple(r.name for r in rows if r.status == "rejected"),
        flagged=tuple(r.name for r in rows if r.status == "flagged"),
        held=tuple(r.name for r in rows if r.held),
        predicted=tuple(r.name for r in rows if r.status == "predicted"),
        out_of_tolerance=tuple((r.name, r.sigma * 1e3) for r in rows if r.sigma > tolerance),
    )


def run_outcomes(cell: Cell, tables: Mapping[str, CorrectionTable]) -> list[ProgramOutcome]:
    """The :class:`ProgramOutcome` of each table of a run, judged with ``cell``'s robots."""
    out = []
    for table in tables.values():
        robot = cell.robot(table.robot)
        out.append(program_outcome(table, robot.process_tolerance, robot.on_reject))
    return out


def _names(names: tuple[str, ...], most: int = 12) -> str:
    more = f" ... (+{len(names) - most})" if len(names) > most else ""
    return ", ".join(names[:most]) + more


def outcome_lines(o: ProgramOutcome) -> list[str]:
    """Lines for people: one per kind of row that needs attention; "all ok" when none does."""
    head = f"{o.program} ({o.robot}, on_reject = {o.on_reject}):"
    lines = []
    if o.clipped:
        lines.append(f"  clipped {len(o.clipped)}: " + _names(tuple(
            f"{n} by {lim} {v:.3f} {'deg' if lim == 'rotation' else 'mm'}" for n, lim, v in o.clipped), 6))
    for what, names in (("rejected", o.rejected), ("flagged", o.flagged), ("held", o.held),
                        ("predicted (no measurement of their own)", o.predicted)):
        if names:
            lines.append(f"  {what} {len(names)}: {_names(names)}")
    if o.out_of_tolerance:
        lines.append(f"  out of tolerance ({o.tolerance_mm:.3f} mm 1-sigma) {len(o.out_of_tolerance)}: "
                     + _names(tuple(f"{n} {s:.3f} mm" for n, s in o.out_of_tolerance), 6))
    if o.stop:
        lines.append("  STOP: this robot's rule is on_reject = stop")
    return [head + (" all ok" if not lines else ""), *lines]
