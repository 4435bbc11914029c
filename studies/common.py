"""What every study shares: its arguments, progress bars, scoring at application points and
the output folder (CSV + Markdown table, PNG figure, Markdown question/setup/answer).

A study is ``run(quick, seed) -> StudyResult`` (pure computation, seeded) plus
``main(argv)`` = :func:`study_cli`. Figures are built on :class:`matplotlib.figure.Figure`
with the Agg canvas, never pyplot's global state.
"""

from __future__ import annotations

import argparse
import csv
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter
from tqdm import tqdm

from pathcorr.places import check_folder

STUDY_SEED = 20261213
"""Default seed of every study (the default cell's)."""
FIGURE_DPI = 100


@dataclass(frozen=True)
class StudyResult:
    """A finished study: its text (``answer`` generated from the numbers), one table and a figure.

    ``rows`` hold plain numbers and strings; ``headers`` name them with units.
    """

    name: str
    title: str
    question: str
    setup: str
    answer: tuple[str, ...]
    headers: tuple[str, ...]
    rows: tuple[tuple, ...]
    figure: Figure
    quick: bool
    seed: int

    def column(self, header: str) -> list:
        """The values of one column of the table."""
        k = self.headers.index(header)
        return [r[k] for r in self.rows]


def new_figure(width: float, height: float) -> Figure:
    """A figure (inches) on the Agg canvas."""
    fig = Figure(figsize=(width, height), dpi=FIGURE_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plain_log_axes(ax) -> None:
    """Tick labels of log axes as plain numbers (0.2, not 2 x 10^-1)."""
    fmt = FuncFormatter(lambda v, _: f"{v:g}")
    for axis, scale in ((ax.xaxis, ax.get_xscale()), (ax.yaxis, ax.get_yscale())):
        if scale == "log":
            axis.set_major_formatter(fmt)
            axis.set_minor_formatter(FuncFormatter(lambda v, _: f"{v:g}" if f"{v:.0e}"[0] in "25" else ""))


def progress(total: int, desc: str) -> tqdm:
    """A progress bar on stderr (silent when stderr is not a terminal)."""
    return tqdm(total=total, desc=desc, unit="run", disable=None, leave=False)


def _cell(v: object) -> str:
    if isinstance(v, float | np.floating):
        return "" if not math.isfinite(v) else f"{v:.4g}"
    return str(v)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub Markdown table (``tabulate``); floats with 4 significant digits, NaN as empty."""
    from tabulate import tabulate

    return tabulate([[_cell(v) for v in r] for r in rows], headers=list(headers), tablefmt="github",
                    disable_numparse=True)


def write_outputs(result: StudyResult, out: Path) -> list[Path]:
    """Write ``table.csv``, ``table.md``, ``figure.png`` and ``README.md`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "table.csv", out / "table.md", out / "figure.png", out / "README.md"]
    with paths[0].open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(result.headers)
        writer.writerows([[_cell(v) for v in r] for r in result.rows])
    table = markdown_table(result.headers, result.rows)
    paths[1].write_text(table + "\n", encoding="utf-8")
    result.figure.savefig(paths[2], dpi=FIGURE_DPI)
    command = f"pathcorr study {result.name}{' --quick' if result.quick else ''} --seed {result.seed}"
    text = [f"# {result.title}", "", f"Command: `{command}` (table: `table.csv`, `table.md`).", "",
            "## Question", "", result.question, "", "## Setup", "", result.setup, "", "## Answer", "",
            *[f"- {s}" for s in result.answer], "", "![figure](figure.png)", "", "## Table", "", table, ""]
    paths[3].write_text("\n".join(text), encoding="utf-8")
    return paths


def study_cli(name: str, run: Callable[[bool, int], StudyResult], argv: list[str] | None) -> int:
    """``main(argv)`` of a study: ``[--quick] [--out DIR] [--seed N]``; prints the answer."""
    parser = argparse.ArgumentParser(prog=f"pathcorr study {name}")
    parser.add_argument("--quick", action="store_true", help="a small version (seconds)")
    parser.add_argument("--out", default=None, help="output folder (default: study-results/NAME[-quick])")
    parser.add_argument("--seed", type=int, default=STUDY_SEED, help=f"random seed (default {STUDY_SEED})")
    args = parser.parse_args(argv)
    out = check_folder(args.out or f"study-results/{name}{'-quick' if args.quick else ''}", "--out")
    result = run(args.quick, args.seed)
    write_outputs(result, out)
    print(f"{result.title}\n")
    print("\n".join(f"- {s}" for s in result.answer))
    print(f"\nwrote {out}/README.md, table.csv, table.md, figure.png")
    return 0


def cell_facts(cell) -> str:
    """The cell's size and tolerances in one phrase (for a study's setup text)."""
    wobj = cell.workobject
    features = ", ".join(f.name for f in wobj.features)
    programs = ", ".join(a.name for a in cell.applications)
    return (f"cell {cell.name!r} ({len(cell.measurement.points)} correction points on {features}; "
            f"programs {programs} with {sum(len(a.points) for a in cell.applications)} application "
            f"points; placement {wobj.placement_sigma[0] * 1e3:g} mm / "
            f"{math.degrees(wobj.placement_sigma[3]):g} deg and production deviations "
            f"{wobj.production_sigma[0] * 1e3:g} mm 1-sigma, Ornstein-Uhlenbeck along each feature)")


def change(new: float, old: float) -> str:
    """``new`` against ``old`` in words to put before the reference: "22 % lower than",
    "3 % higher than", "within 1 % of"."""
    r = 100.0 * (new / old - 1.0)
    if abs(r) < 1.0:
        return "within 1 % of"
    return f"{abs(r):.0f} % {'lower' if r < 0 else 'higher'} than"


def stack_needed(cell, truth) -> np.ndarray:
    """Needed corrections (Q, 6) at every application point, program order, wobj axes."""
    return np.concatenate([truth.applications[p.name] for p in cell.applications])


def judged_error(req, corrections: np.ndarray, needed: np.ndarray) -> np.ndarray:
    """Norm (Q,) m of the translation error of TCP corrections (Q, 6) in the judged axes of
    :class:`planner.points.Requirements` (across the seam), wobj axes in."""
    e = corrections[:, :3] - needed[:, :3]
    return np.linalg.norm(np.einsum("qij,qi->qj", req.axes, e), axis=1)


def at_tcp(req, corrections: np.ndarray) -> np.ndarray:
    """Corrections (Q, 6) at the requirement points' feature points -> at their TCPs."""
    return np.einsum("qij,qj->qi", req.lever, corrections)


def eq8_at(cell, corrections, req, interpolate: bool) -> np.ndarray:
    """The per-point eq. 8 corrections (wobj axes) carried to the application points' TCPs:
    the nearest measured correction point's on the same feature, or linear interpolation
    along the arclength between the measured neighbours (the nearest one beyond the ends)."""
    c_wobj = corrections.in_wobj(np.nan_to_num(corrections.eq8))
    ok = np.all(np.isfinite(corrections.eq8), axis=1)
    feature = np.array([cell.workobject.feature_index(p.feature) for p in cell.measurement.points])
    at = np.array([p.at for p in cell.measurement.points])
    out = np.zeros((len(req.feature), 6))
    for f in np.unique(req.feature):
        q = req.feature == f
        m = np.flatnonzero(ok & (feature == f))
        if not m.size:
            continue
        m = m[np.argsort(at[m])]
        if interpolate:
            out[q] = np.column_stack([np.interp(req.arclength[q], at[m], c_wobj[m, k]) for k in range(6)])
        else:
            nearest = np.argmin(np.abs(req.arclength[q][:, None] - at[m][None, :]), axis=1)
            out[q] = c_wobj[m[nearest]]
    return at_tcp(req, out)
