"""Plain-text reports for people: tables with units in their headers.

Pure functions from values to strings; the CLI prints them. Tables go through ``tabulate``
(alignment, Markdown and CSV for free): :func:`table` writes the format set by
:func:`table_format` (``text`` by default; ``pathcorr run --format``).
"""

from __future__ import annotations

import contextlib
import csv
import io
from collections.abc import Iterator, Sequence
from contextvars import ContextVar

import numpy as np
from tabulate import tabulate

from pathcorr.cell.model import Cell, UrdfKinematics
from pathcorr.errors import PathcorrError, unknown_choice
from pathcorr.geometry import pose_to_kuka

TABLE_FORMATS = ("text", "markdown", "csv")
"""What :func:`table` writes: fixed-width text, GitHub Markdown, CSV."""
_FORMAT: ContextVar[str] = ContextVar("table_format", default="text")


@contextlib.contextmanager
def table_format(fmt: str) -> Iterator[None]:
    """Within the block every :func:`table` is written as ``fmt`` (one of :data:`TABLE_FORMATS`)."""
    if fmt not in TABLE_FORMATS:
        raise PathcorrError(unknown_choice("table format", fmt, TABLE_FORMATS))
    token = _FORMAT.set(fmt)
    try:
        yield
    finally:
        _FORMAT.reset(token)


def _fmt(v: object) -> str:
    if isinstance(v, (float, np.floating)):
        return "nan" if not np.isfinite(v) else f"{v:.3f}"
    return str(v)


def table(headers: Sequence[str], rows: Sequence[Sequence[object]], fmt: str | None = None) -> str:
    """A table in ``fmt`` (default: the current :func:`table_format`); floats with 3 decimals."""
    fmt = _FORMAT.get() if fmt is None else fmt
    cells = [[_fmt(v) for v in r] for r in rows]
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(headers)
        w.writerows(cells)
        return buf.getvalue().rstrip("\n")
    if fmt not in TABLE_FORMATS:
        raise PathcorrError(unknown_choice("table format", fmt, TABLE_FORMATS))
    return tabulate(cells, headers=list(headers), tablefmt="github" if fmt == "markdown" else "simple",
                    disable_numparse=True, stralign="right", headersglobalalign="left")


def cell_summary(cell: Cell) -> str:
    """A readable summary of a cell: robots, sensor, features, programs and limits."""
    parts = [f"cell {cell.name!r} ({cell.source})", cell.description, ""]
    rows = []
    for r in cell.robots:
        kin = r.kinematics.path.name if isinstance(r.kinematics, UrdfKinematics) else "OPW"
        base = pose_to_kuka(r.T_world_base)
        rows.append([
            r.name, r.role, kin, " ".join(f"{v:.0f}" for v in base[:3]), f"{base[3]:.0f}",
            r.accuracy.repeatability * 1e3, r.accuracy.absolute * 1e3,
            r.limits.translation * 1e3, np.degrees(r.limits.rotation),
            r.limits.rate * 1e3, r.process_tolerance * 1e3, r.on_reject, r.frame, r.vendor,
        ])
    parts.append(table(
        ["robot", "role", "kinematics", "base xyz [mm]", "A [deg]", "rep [mm]", "abs [mm]",
         "lim [mm]", "lim [deg]", "rate [mm/m]", "tol [mm]", "on reject", "frame", "vendor"],
        rows,
    ))
    s = cell.sensor.spec
    parts += ["", (
        f"sensor on {cell.sensor.robot!r}: FOV {s.fov_width * 1e3:.1f} mm, standoff "
        f"{s.standoff_min * 1e3:.0f}-{s.standoff_max * 1e3:.0f} mm, {s.n_points} points "
        f"({s.fov_width / (s.n_points - 1) * 1e6:.1f} um spacing), noise {s.noise_sigma * 1e3:.3f} mm, "
        f"trigger latency {cell.sensor.trigger_latency * 1e3:.2f} ms, jitter "
        f"{cell.sensor.trigger_jitter * 1e3:.2f} ms"
    ), ""]
    w = cell.workobject
    parts.append(
        f"work object {w.name!r}: placement 1-sigma {w.placement_sigma[0] * 1e3:.2f} mm / "
        f"{np.degrees(w.placement_sigma[3]):.2f} deg, production 1-sigma "
        f"{w.production_sigma[0] * 1e3:.2f} mm, correlation length {w.correlation_length * 1e3:.0f} mm"
    )
    meas = cell.measurement.points
    parts.append(table(
        ["feature", "section", "length [mm]", "correction points", "trained DOFs"],
        [[f.name, f.section.kind, f.length * 1e3,
          sum(p.feature == f.name for p in meas),
          " ".join(sorted({",".join(p.dofs) for p in meas if p.feature == f.name}))]
         for f in w.features],
    ))
    parts += ["", table(
        ["program", "robot", "points", "features"],
        [["measure", cell.measurement.robot, len(meas), " ".join(sorted({p.feature for p in meas}))]]
        + [[a.name, a.robot, len(a.points), " ".join(sorted({p.feature for p in a.points}))]
           for a in cell.applications],
    )]
    i = cell.interface
    parts += ["", f"interface: {i.transport} {i.host}:{i.port}, max packet {i.max_packet_bytes} B, "
              f"idle timeout {i.idle_timeout:.0f} s", f"simulation seed: {cell.simulation.seed}"]
    return "\n".join(parts)
