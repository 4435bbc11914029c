"""The trend report of an archive: its control charts as an HTML page (inline SVG) and a CSV.

One small chart per series (a point's trained DOF, the pose's components): the values over
the runs, the centre and the individuals limits, the EWMA with its limits; runs out of
control are red circles (class ``ooc``). Series out of control come first. Per point the
rate of runs in which it failed (no feature) and was an outlier.
"""

from __future__ import annotations

import csv
import io
from html import escape

import numpy as np

from pathcorr.report.page import CSS, html_table
from pathcorr.report.trend import Chart
from pathcorr.report.trend_data import TrendData

W, H, P = 360.0, 120.0, 24.0


def trend_csv(data: TrendData, chart: Chart) -> str:
    """One line per series: its baseline, limits, runs out of control, the point's rates."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["series", "unit", "point", "runs", "baseline_runs", "centre", "sigma", "sigma_mr", "L",
                "ewma_lambda", "out_of_control_runs", "first_out_of_control", "failed_rate", "outlier_rate"])
    first = chart.first_out()
    out = chart.out.sum(axis=0)
    for s, name in enumerate(chart.names):
        i = int(data.point_of[s])
        rates = ("", "") if i < 0 else (f"{data.failed[:, i].mean():.4f}", f"{data.outlier[:, i].mean():.4f}")
        w.writerow([name, chart.unit[s], "" if i < 0 else data.point_names[i], len(data.run_ids),
                    chart.baseline, f"{chart.centre[s]:.6f}", f"{chart.sigma[s]:.6f}",
                    f"{chart.sigma_mr[s]:.6f}", f"{chart.L:.3f}", chart.lam, int(out[s]),
                    data.run_ids[first[s]] if first[s] >= 0 else "", *rates])
    return buf.getvalue()


def series_svg(chart: Chart, s: int, run_ids: tuple[str, ...]) -> str:
    """The chart of series ``s``: values, centre, individuals limits, EWMA and its limits."""
    x, c, sig, L = chart.values[:, s], chart.centre[s], chart.sigma[s], chart.L
    T = len(x)
    band = np.concatenate([x[np.isfinite(x)], [c - L * sig, c + L * sig] if np.isfinite(sig) else []])
    lo, hi = (float(band.min()), float(band.max())) if len(band) else (0.0, 1.0)
    lo, hi = (lo - 0.5, hi + 0.5) if hi - lo < 1e-12 else (lo, hi)

    def X(t):
        return P + (W - 2 * P) * t / max(T - 1, 1)

    def Y(v):
        return H - P - (H - 2 * P) * (v - lo) / (hi - lo)

    def line(vals, cls):
        pts = " ".join(f"{X(t):.1f},{Y(v):.1f}" for t, v in enumerate(vals) if np.isfinite(v))
        return f'<polyline class="{cls}" points="{pts}"/>'
    out = [f'<svg class="chart" xmlns="http://www.w3.org/2000/svg" width="{W:.0f}" height="{H:.0f}" '
           f'data-series="{escape(chart.names[s])}">',
           f'<text x="{P}" y="14" class="caption">{escape(chart.names[s])} [{chart.unit[s]}]</text>']
    if np.isfinite(sig):
        for v, cls in ((c, "centre"), (c + L * sig, "limit"), (c - L * sig, "limit")):
            out.append(f'<line class="{cls}" x1="{P}" x2="{W - P}" y1="{Y(v):.1f}" y2="{Y(v):.1f}"/>')
        half = chart.ewma_halfwidth[:, s]
        out += [line(c + half, "elimit"), line(c - half, "elimit"), line(chart.ewma[:, s], "ewma")]
    out.append(line(x, "value"))
    for t in np.flatnonzero(chart.out[:, s]):
        out.append(f'<circle class="ooc" cx="{X(t):.1f}" cy="{Y(x[t]):.1f}" r="3.5">'
                   f"<title>{escape(run_ids[t])}: out of control</title></circle>")
    out.append("</svg>")
    return "".join(out)


TREND_CSS = CSS + """
.chart{border:1px solid #ddd;margin:3px}.value{fill:none;stroke:#246;stroke-width:1.2}
.ewma{fill:none;stroke:#e80;stroke-width:1.2}.centre{stroke:#888}.limit{stroke:#d22;stroke-dasharray:4 3}
.elimit{fill:none;stroke:#e80;stroke-dasharray:2 3}.ooc{fill:#d22}
"""


def trend_page(title: str, data: TrendData, chart: Chart) -> str:
    """The trend report as one HTML document."""
    first = chart.first_out()
    order = sorted(range(len(chart.names)), key=lambda s: (first[s] < 0, first[s], s))
    bad = [s for s in order if first[s] >= 0]
    rows = [[chart.names[s], chart.unit[s], f"{chart.centre[s]:+.3f}", f"{chart.sigma[s]:.3f}",
             int(chart.out[:, s].sum()), data.run_ids[first[s]]] for s in bad]
    rates = [[n, f"{100 * data.failed[:, i].mean():.1f}", f"{100 * data.outlier[:, i].mean():.1f}"]
             for i, n in enumerate(data.point_names) if data.failed[:, i].any() or data.outlier[:, i].any()]
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8"><link rel="icon" href="data:,">',
        f"<title>pathcorr trend: {escape(title)}</title><style>{TREND_CSS}</style></head><body>",
        f"<h1>{escape(title)}</h1>",
        f"<p>{len(data.run_ids)} runs ({escape(data.run_ids[0])} .. {escape(data.run_ids[-1])}), "
        f"{len(chart.names)} series; baseline: the first {chart.baseline} runs; limits at {chart.L:.2f} "
        "sigma (false-alarm probability of the whole chart set about 5 % on a stable line); EWMA lambda "
        f"{chart.lam}</p>",
        *(f"<p>left out: {escape(s)}</p>" for s in data.skipped),
        "<h2>Out of control</h2>",
        html_table(["series", "unit", "centre", "sigma", "runs out", "first out"], rows) if rows
        else '<p id="in-control">every series in control</p>',
        "<h2>Failed and outlier rates per point [%]</h2>",
        html_table(["point", "failed", "outlier"], rates) if rates else "<p>no failed or outlier points</p>",
        "<h2>Charts</h2>", '<div id="charts">', *(series_svg(chart, s, data.run_ids) for s in order),
        "</div>",
        "</body></html>", ""])
