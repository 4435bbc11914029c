"""The work object in 3-D as inline SVG: seams, application paths, correction points, arrows.

An isometric projection (azimuth -45 deg, elevation 35.26 deg) and a top view (x-y), drawn in
mm of the work-object frame. Each correction point is a circle (class ``pt``) linked to its
row of numbers (``#pt-<name>``), coloured by the 1-sigma of its correction; its correction is
an arrow of the same colour, scaled by the factor in the legend (corrections are mm on a part
of metres); a point with flags gets a red ring (class ``flag``) whose tooltip gives the
reasons. Application path points are small squares (class ``row``), rows that need attention
are ringed (class ``rowmark``) with the reasons. No script: the page opens anywhere.
"""

from __future__ import annotations

from html import escape

import numpy as np

from pathcorr.report.view import RunView

VIRIDIS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)
"""Five stops of matplotlib's viridis (low sigma dark blue, high yellow)."""
WIDTH, HEIGHT, PAD = 620.0, 460.0, 40.0


def colours(values: np.ndarray, low: float, high: float) -> list[str]:
    """``#rrggbb`` of each value on viridis over ``low..high`` (grey for NaN)."""
    span = max(high - low, 1e-12)
    u = np.clip((np.asarray(values, dtype=float) - low) / span, 0.0, 1.0)
    pos = u * (len(VIRIDIS) - 1)
    i = np.minimum(pos.astype(int), len(VIRIDIS) - 2)
    f = (pos - i)[:, None]
    rgb = VIRIDIS[i] * (1 - f) + VIRIDIS[i + 1] * f
    return ["#999999" if not np.isfinite(v) else "#" + "".join(f"{int(round(c)):02x}" for c in col)
            for v, col in zip(values, rgb, strict=True)]


def isometric(p: np.ndarray) -> np.ndarray:
    """(n, 3) mm -> (n, 2) screen coordinates (x right, y up) of the isometric view."""
    az, el = np.radians(-45.0), np.arctan(1 / np.sqrt(2))
    right = np.array([np.cos(az), -np.sin(az), 0.0])
    up = np.array([-np.sin(el) * np.sin(az), -np.sin(el) * np.cos(az), np.cos(el)])
    return np.stack([p @ right, p @ up], axis=-1)


def top(p: np.ndarray) -> np.ndarray:
    """(n, 3) mm -> (n, 2) the top view (x right, y up)."""
    return p[..., :2]


def _fit(all_points: np.ndarray):
    lo, hi = all_points.min(axis=0), all_points.max(axis=0)
    scale = min((WIDTH - 2 * PAD) / max(hi[0] - lo[0], 1e-9), (HEIGHT - 2 * PAD) / max(hi[1] - lo[1], 1e-9))

    def to_screen(q: np.ndarray) -> np.ndarray:
        s = (q - lo) * scale
        return np.stack([PAD + s[..., 0], HEIGHT - PAD - s[..., 1]], axis=-1)
    return to_screen


def _poly(xy: np.ndarray, cls: str, extra: str = "") -> str:
    pts = " ".join(f"{x:.1f},{y:.1f}" for x, y in xy)
    return f'<polyline class="{cls}" points="{pts}"{extra}/>'


def arrow_scale(view: RunView, span_mm: float) -> float:
    """The factor arrows are drawn at: the longest correction 8 % of the part's span."""
    longest = float(np.nanmax(np.linalg.norm(view.correction[:, :3], axis=1), initial=0.0)) * 1e3
    return 1.0 if longest <= 0 else float(np.round(0.08 * span_mm / longest, -1) or 0.08 * span_mm / longest)


def panel(view: RunView, project, ident: str, title: str, sigma_range: tuple[float, float]) -> str:
    """One SVG panel of ``view`` with projection ``project`` ((n, 3) mm -> (n, 2))."""
    p = view.p_wobj * 1e3
    seams = [(name, pts * 1e3) for name, pts in view.features]
    paths = [(pv.table.program, pv.p_wobj * 1e3) for pv in view.programs]
    span = float(np.ptp(np.vstack([p, *[s for _, s in seams]]), axis=0).max()) if len(p) else 1.0
    k = arrow_scale(view, span)
    tips = p + k * view.correction[:, :3] * 1e3
    drawn = (p, tips, *[s for _, s in seams], *[q for _, q in paths])
    every = np.vstack([project(q) for q in drawn if len(q)])
    to = _fit(every)
    out = [f'<svg id="{ident}" class="view" xmlns="http://www.w3.org/2000/svg" width="{WIDTH:.0f}" '
           f'height="{HEIGHT:.0f}" viewBox="0 0 {WIDTH:.0f} {HEIGHT:.0f}" role="img">',
           f"<title>{escape(title)}</title>",
           '<defs><marker id="head-' + ident + '" viewBox="0 0 10 10" refX="8" refY="5" markerWidth="5" '
           'markerHeight="5" orient="auto-start-reverse"><path d="M0,0 L10,5 L0,10 z" fill="context-stroke"/>'
           "</marker></defs>",
           f'<text x="{PAD:.0f}" y="20" class="caption">{escape(title)}; arrows x{k:g}</text>']
    for name, s in seams:
        out.append(_poly(to(project(s)), "seam", f' data-feature="{escape(name)}"'))
    for (prog, q), pv in zip(paths, view.programs, strict=True):
        xy = to(project(q))
        f = pv.features_of or ("",) * len(xy)
        cuts = [0, *(j for j in range(1, len(xy)) if f[j] != f[j - 1]), len(xy)]
        out += [_poly(xy[a:b], "path", f' data-program="{escape(prog)}"')
                for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
        for (x, y), row, why in zip(xy, pv.table.rows, pv.reasons, strict=True):
            tip = escape(f"{prog} {row.name}: {row.status}, 1-sigma {row.sigma * 1e3:.3f} mm"
                         + (f"; {'; '.join(why)}" if why else ""))
            out.append(f'<rect class="row" x="{x - 2:.1f}" y="{y - 2:.1f}" width="4" height="4" '
                       f'data-status="{row.status}"><title>{tip}</title></rect>')
            if why:
                out.append(f'<circle class="rowmark" cx="{x:.1f}" cy="{y:.1f}" r="6" '
                           f'data-row="{escape(row.name)}"><title>{tip}</title></circle>')
    col = colours(view.sigma * 1e3, *sigma_range)
    base, head = to(project(p)), to(project(tips))
    for i in range(len(view.point_names)):
        (x, y), (hx, hy) = base[i], head[i]
        out.append(f'<line class="arrow" x1="{x:.1f}" y1="{y:.1f}" x2="{hx:.1f}" y2="{hy:.1f}" '
                   f'stroke="{col[i]}" marker-end="url(#head-{ident})"/>')
    for i, name in enumerate(view.point_names):
        (x, y), why = base[i], view.reasons[i]
        tip = escape(f"{name} ({view.features_of[i]}): 1-sigma {view.sigma[i] * 1e3:.3f} mm"
                     + (f"; {'; '.join(why)}" if why else ""))
        ring = (f'<circle class="flag" cx="{x:.1f}" cy="{y:.1f}" r="8" data-point="{escape(name)}">'
                f"<title>{tip}</title></circle>") if why else ""
        out.append(f'<a href="#pt-{escape(name)}">{ring}<circle class="pt" cx="{x:.1f}" cy="{y:.1f}" r="4" '
                   f'fill="{col[i]}" data-point="{escape(name)}"><title>{tip}</title></circle></a>')
    out.append("</svg>")
    return "\n".join(out)


def legend(sigma_range: tuple[float, float]) -> str:
    """The colour bar of the 1-sigma (mm) as inline SVG."""
    lo, hi = sigma_range
    stops = "".join(f'<stop offset="{i / (len(VIRIDIS) - 1):.2f}" stop-color="{c}"/>'
                    for i, c in enumerate(colours(np.linspace(0, 1, len(VIRIDIS)), 0, 1)))
    return ('<svg class="legend" xmlns="http://www.w3.org/2000/svg" width="320" height="44">'
            f'<defs><linearGradient id="sigma-bar">{stops}</linearGradient></defs>'
            '<rect x="10" y="6" width="300" height="14" fill="url(#sigma-bar)"/>'
            f'<text x="10" y="36">{lo:.3f} mm</text><text x="160" y="36" text-anchor="middle">1-sigma</text>'
            f'<text x="310" y="36" text-anchor="end">{hi:.3f} mm</text></svg>')


def figures(view: RunView) -> str:
    """The isometric view, the top view and the legend."""
    s = view.sigma[np.isfinite(view.sigma)] * 1e3
    rng = (float(s.min()), float(s.max())) if len(s) else (0.0, 1.0)
    return "\n".join([panel(view, isometric, "view3d", "work object, isometric (mm)", rng),
                      panel(view, top, "viewtop", "top view x-y (mm)", rng), legend(rng)])
