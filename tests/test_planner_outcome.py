"""What each robot gets, point by point (planner/outcome.py): the rows that need attention."""

import numpy as np

from planner.outcome import outcome_lines, program_outcome
from planner.table import CorrectionRow, CorrectionTable


def table(*rows: CorrectionRow) -> CorrectionTable:
    return CorrectionTable("weld1", "weld", "wobj", "kuka", tuple(rows), 0.0)


def row(name: str, i: int, status: str, sigma: float = 3e-4, **kw) -> CorrectionRow:
    return CorrectionRow(name, i, status, np.zeros(6), sigma, **kw)


ROWS = table(
    row("W01", 0, "ok"),
    row("W02", 1, "clipped", limit="translation", clipped_by=2e-4),
    row("W03", 2, "clipped", limit="rotation", clipped_by=np.radians(0.5)),
    row("W04", 3, "rejected", sigma=0.0),
    row("W05", 4, "predicted", sigma=9e-4),
    row("W06", 5, "ok", held=True),
)


def test_the_rows_that_need_attention_are_named_with_their_limit_and_amount():
    o = program_outcome(ROWS, tolerance=7e-4, on_reject="nominal")
    assert [(n, lim) for n, lim, _ in o.clipped] == [("W02", "translation"), ("W03", "rotation")]
    np.testing.assert_allclose([v for *_, v in o.clipped], [0.2, 0.5])  # mm, deg
    assert o.rejected == ("W04",) and o.predicted == ("W05",) and o.held == ("W06",)
    assert o.out_of_tolerance == (("W05", 0.9),)
    assert not o.stop
    text = "\n".join(outcome_lines(o))
    assert "W02 by translation 0.200 mm" in text and "W03 by rotation 0.500 deg" in text
    assert "rejected 1: W04" in text and "out of tolerance (0.700 mm 1-sigma) 1: W05 0.900 mm" in text


def test_stop_only_under_the_stop_rule_and_a_rejected_or_out_of_tolerance_row():
    assert program_outcome(ROWS, 7e-4, "stop").stop
    fine = table(row("W01", 0, "ok"), row("W02", 1, "predicted", sigma=5e-4))
    assert not program_outcome(fine, 7e-4, "stop").stop
    assert program_outcome(fine, 4e-4, "stop").stop  # W02's sigma is above a 0.4 mm tolerance
    assert outcome_lines(program_outcome(table(row("W01", 0, "ok")), 7e-4, "stop")) == [
        "weld (weld1, on_reject = stop): all ok"]
