"""The self-contained HTML page of one run (no script, no network: inline CSS and SVG).

Sections: the run's verdict (points, flags, consistency, the work-object pose correction
with its 1-sigma), the 3-D figure (:mod:`pathcorr.report.figure3d`), the points that need
attention with their reasons, per application program a pass / fail table against its
robot's tolerance, and one row of numbers per correction point (anchor ``pt-<name>``: the
figure's points link there) with its training's condition. mm and degrees on the page.
"""

from __future__ import annotations

from collections.abc import Sequence
from html import escape

import numpy as np

from pathcorr import __version__
from pathcorr.geometry import correction_to_mm_deg
from pathcorr.report.figure3d import figures
from pathcorr.report.view import ProgramView, RunView

CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em 0;font-size:90%}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:right}
th{background:#eee}td.l,th.l{text-align:left}
tr.fail td{background:#fde2e2}tr.warn td{background:#fff4d6}
.view{border:1px solid #ddd;margin:4px;background:#fff}
.seam{fill:none;stroke:#bbb;stroke-width:6;stroke-linecap:round}
.path{fill:none;stroke:#5a8;stroke-width:1}
.row{fill:#5a8}.rowmark{fill:none;stroke:#d22;stroke-width:1.5}
.arrow{stroke-width:1.6}.pt{stroke:#000;stroke-width:.5}
.flag{fill:none;stroke:#d22;stroke-width:2}
.caption{font-size:12px;fill:#444}
.bad{color:#b00;font-weight:bold}.good{color:#070}
"""


def _mm_deg(v: np.ndarray) -> list[str]:
    return [("-" if not np.isfinite(x) else f"{x:+.3f}") for x in correction_to_mm_deg(v)]


def html_table(headers: Sequence[str], rows: Sequence[Sequence[object]],
               row_attrs: Sequence[str] | None = None, left: int = 1) -> str:
    """An HTML table; the first ``left`` columns left-aligned; ``row_attrs`` raw attributes per row."""
    head = "".join(f'<th class="l">{escape(h)}</th>' if j < left else f"<th>{escape(h)}</th>"
                   for j, h in enumerate(headers))
    body = []
    for i, r in enumerate(rows):
        attrs = f" {row_attrs[i]}" if row_attrs and row_attrs[i] else ""
        cells = "".join(f'<td class="l">{escape(str(v))}</td>' if j < left else f"<td>{escape(str(v))}</td>"
                        for j, v in enumerate(r))
        body.append(f"<tr{attrs}>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _verdict(view: RunView) -> list[str]:
    flagged = sum(bool(r) for r in view.reasons)
    c = view.consistency
    if c is None:
        cons = "consistency: not checked"
    else:
        scale = "-" if c.get("scale") is None else f"{c['scale']:.2f}"
        cons = (f'consistency: residual scale {scale} (p = {c.get("p_value") or 0:.3g}, '
                f'{c.get("measured")} measured, {c.get("outliers")} outliers): '
                f'<span class="{"bad" if c.get("flagged") else "good"}">'
                f'{escape(str(c.get("message")))}</span>')
    sig = [s.lstrip("+") for s in _mm_deg(view.theta_sigma)]
    pose = " ".join(f"{n} {v} &plusmn; {s}" for n, v, s in zip(
        ("x", "y", "z", "rx", "ry", "rz"), _mm_deg(view.theta), sig, strict=True))
    failing = [pv.table.program for pv in view.programs if not pv.passed.all()]
    return [f"<p>{len(view.point_names)} correction points, "
            f'<span class="{"bad" if flagged else "good"}">{flagged} with flags</span>; programs '
            + ", ".join(f'<a href="#prog-{escape(pv.table.program)}">{escape(pv.table.program)}</a>'
                        for pv in view.programs)
            + (f' (<span class="bad">not all rows pass: {escape(", ".join(failing))}</span>)'
               if failing else "")
            + "</p>",
            f"<p>{cons}</p>",
            f"<p>work-object pose correction [mm | deg], 1-sigma: {pose}</p>"]


def _attention(view: RunView) -> str:
    items = [f'<li><a href="#pt-{escape(n)}">{escape(n)}</a>: {escape("; ".join(r))}</li>'
             for n, r in zip(view.point_names, view.reasons, strict=True) if r]
    for pv in view.programs:
        items += [f"<li>{escape(pv.table.program)} {escape(row.name)}: {escape('; '.join(why))}</li>"
                  for row, why in zip(pv.table.rows, pv.reasons, strict=True) if why]
    return "<h2>Needs attention</h2>" + (f'<ul id="attention">{"".join(items)}</ul>' if items
                                         else '<p id="attention">nothing: every point and row is ok</p>')


def _program(pv: ProgramView) -> str:
    t, o, ok = pv.table, pv.outcome, pv.passed
    rows, attrs = [], []
    for row, good, why in zip(t.rows, ok, pv.reasons, strict=True):
        rows.append([row.name, row.status, *_mm_deg(row.correction), f"{row.sigma * 1e3:.3f}",
                     "pass" if good else "FAIL", "; ".join(why) or "-"])
        attrs.append("" if good else 'class="fail"')
    head = (f'<h3 id="prog-{escape(t.program)}">{escape(t.program)} (robot {escape(t.robot)}, '
            f"{escape(t.frame)} axes, on_reject = {escape(o.on_reject)}, "
            f"1-sigma tolerance {o.tolerance_mm:.3f} mm): "
            f'<span class="{"good" if ok.all() else "bad"}">{int(ok.sum())} of {len(ok)} pass</span>'
            + (' <span class="bad">STOP</span>' if o.stop else "") + "</h3>")
    return head + html_table(["point", "status", "dx [mm]", "dy [mm]", "dz [mm]", "drx [deg]", "dry [deg]",
                              "drz [deg]", "1-sigma [mm]", "tolerance", "reasons"], rows, attrs, left=2)


def _points(view: RunView) -> str:
    rows, attrs = [], []
    for i, name in enumerate(view.point_names):
        c = view.condition[i]
        rows.append([name, view.features_of[i], ",".join(view.dofs[i]), *_mm_deg(view.correction[i]),
                     f"{view.sigma[i] * 1e3:.3f}", "untrained" if not np.isfinite(c) else f"{c:.1f}",
                     "; ".join(view.reasons[i]) or "-"])
        attrs.append(f'id="pt-{escape(name)}"' + (' class="warn"' if view.reasons[i] else ""))
    return ("<h2>Correction points</h2><p>the joint estimate's correction in work-object axes; the "
            "training's condition number (of S scaled by the elemental moves)</p>"
            + html_table(["point", "feature", "DOFs", "x [mm]", "y [mm]", "z [mm]", "rx [deg]", "ry [deg]",
                          "rz [deg]", "1-sigma [mm]", "condition", "flags"], rows, attrs, left=3))


def run_page(view: RunView) -> str:
    """The whole page of ``view`` as one HTML document."""
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        '<link rel="icon" href="data:,">', f"<title>pathcorr: {escape(view.title)}</title>",
        f"<style>{CSS}</style></head><body>", f"<h1>{escape(view.title)}</h1>", *_verdict(view),
        '<div id="figures">', figures(view), "</div>", _attention(view),
        "<h2>Application programs</h2>", *(_program(pv) for pv in view.programs), _points(view),
        f"<p><small>pathcorr {escape(__version__)}</small></p>", "</body></html>", ""])
