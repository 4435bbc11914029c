"""Load and validate a line file (TOML, mm and degrees) into a :class:`pathcorr.line.model.Line`.

The format is documented in ``docs/lines.md``; ``cells/default-line.toml`` is the embedded
default (installed beside the default cell as ``pathcorr._cells``). Every error names the
file and the field path, as the cell loader's do: ``lines/x.toml: stations[1].refind[0].robot:
expected one of weld1, got 'clean1'``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from pathcorr.cell.loader import default_cell_path, load_cell
from pathcorr.cell.model import Cell
from pathcorr.cell.schema import Table
from pathcorr.errors import CellError
from pathcorr.line.model import (
    ON_UNOBSERVABLE,
    REFIND_KINDS,
    Line,
    LineSimulation,
    Refind,
    Station,
)

DEFAULT_LINE = "default-line.toml"


def default_line_path() -> Path:
    """Path of the embedded default line (beside the embedded default cell)."""
    return default_cell_path().with_name(DEFAULT_LINE)


def load_line(path: str | Path | None = None) -> Line:
    """Read and validate the line file at ``path`` (the embedded default when ``None``)."""
    path = default_line_path() if path is None else Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CellError(f"{path}: cannot read the line file ({exc.strerror})") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CellError(f"{path}: not valid TOML: {exc}") from exc
    return parse_line(data, str(path), base_dir=path.parent)


def _sigma6(t: Table, prefix: str, default: float | None) -> np.ndarray:
    """``<prefix>_mm`` and ``<prefix>_deg`` (3 numbers each) as a 6-vector [m, rad]."""
    fallback = None if default is None else [default] * 3
    return np.concatenate([t.vector(f"{prefix}_mm", 3, default=fallback, minimum=0.0),
                           t.vector(f"{prefix}_deg", 3, default=fallback, minimum=0.0)])


def _refind(t: Table, cell: Cell, robots: tuple[str, ...]) -> Refind:
    kind = t.text("kind", choices=REFIND_KINDS)
    feature_name = t.text("feature", choices=[f.name for f in cell.workobject.features])
    feature = cell.workobject.feature(feature_name)
    at = t.number("at_mm", minimum=0.0)
    if at > feature.length + 1e-9:
        raise t.error("at_mm", f"a position on {feature_name!r} (0..{feature.length * 1e3:.1f} mm)",
                      at * 1e3)
    robot = t.text("robot", choices=robots)
    noise = t.number("noise_mm", positive=True)
    direction = np.zeros(3)
    if kind == "touch":
        direction = t.vector("direction", 3)
        norm = float(np.linalg.norm(direction))
        if norm < 1e-9:
            raise t.error("direction", "a non-zero search direction (work-object axes)", direction)
        direction = direction / norm
    elif t.has("direction"):
        raise t.error("direction", f"no direction for a {kind!r} re-find (touch searches only)",
                      t.raw("direction"))
    refind = Refind(t.text("name"), kind, feature_name, at, robot, noise, direction)
    t.done()
    return refind


def _station(t: Table, cell: Cell, first: bool) -> Station:
    name = t.text("name")
    apps = [p.name for p in cell.applications]
    programs = t.strings("programs")
    for i, p in enumerate(programs):
        if p not in apps:
            raise CellError(f"{t.where('programs')}[{i}]: expected one of {', '.join(apps)}, got {p!r}")
    if not programs and not first:
        raise t.error("programs", "at least one application program at a downstream station", [])
    robots = tuple(dict.fromkeys(next(a.robot for a in cell.applications if a.name == p)
                                 for p in programs))
    tables = t.tables("refind", default=[])
    if first and tables:
        raise t.error("refind", "no re-finds at the measurement station (the first one)", "[[refind]]")
    if not first and not tables:
        raise t.error("refind", "at least one [[stations.refind]] at a downstream station")
    refinds = tuple(_refind(r, cell, robots) for r in tables)
    names = [r.name for r in refinds]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise CellError(f"{t.where('refind')}[{i}].name: {n!r} is used twice in this station")
    if first:
        placement = cell.workobject.placement_sigma
        deformation = np.zeros(6)
    else:
        placement = _sigma6(t, "placement_sigma", None)
        deformation = _sigma6(t, "deformation_sigma", 0.0)
    station = Station(
        name=name, programs=programs, measures=first, placement_sigma=placement,
        deformation_sigma=deformation,
        on_unobservable=t.text("on_unobservable", default="prior", choices=ON_UNOBSERVABLE),
        refinds=refinds)
    t.done()
    return station


def _cell(head: Table, base_dir: Path) -> Cell:
    ref = head.text("cell", default="default")
    if ref == "default":
        return load_cell()
    path = Path(ref) if Path(ref).is_absolute() else base_dir / ref
    if not path.is_file():
        raise head.error("cell", "a cell file (relative to the line file) or \"default\"", ref)
    return load_cell(path)


def parse_line(data: dict, file: str, base_dir: Path | None = None, cell: Cell | None = None) -> Line:
    """Validate parsed TOML ``data`` (from ``file``) into a :class:`Line`; ``cell``: the line's
    cell as already loaded (an archived one), instead of the file ``[line] cell`` names."""
    base_dir = Path(".") if base_dir is None else base_dir
    top = Table(data, file, "")
    head = top.table("line")
    if cell is None:
        cell = _cell(head, base_dir)
    else:
        head.text("cell", default="default")
    tables = top.tables("stations")
    if len(tables) < 2:
        raise top.error("stations", "at least two [[stations]]: the measurement station, then others",
                        f"{len(tables)} station(s)")
    stations = tuple(_station(t, cell, i == 0) for i, t in enumerate(tables))
    names = [s.name for s in stations]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise CellError(f"{file}: stations[{i}].name: {n!r} is used twice")
    sim_t = top.table("simulation", default={})
    outlier = sim_t.vector("outlier_mm", 2, default=[2.0, 5.0], minimum=0.0)
    if outlier[1] < outlier[0]:
        raise sim_t.error("outlier_mm", "[low, high] with low <= high", outlier * 1e3)
    simulation = LineSimulation(
        seed=sim_t.integer("seed", default=cell.simulation.seed),
        refind_fail=sim_t.number("refind_fail", default=0.0, minimum=0.0, maximum=1.0),
        refind_outlier=sim_t.number("refind_outlier", default=0.0, minimum=0.0, maximum=1.0),
        outlier_range=(float(outlier[0]), float(outlier[1])))
    sim_t.done()
    line = Line(
        name=head.text("name"), description=head.text("description", default=""), source=file,
        cell=cell, stations=stations,
        deformation_length=head.number("deformation_correlation_length_mm",
                                       default=cell.workobject.correlation_length * 1e3, positive=True),
        simulation=simulation)
    head.done()
    top.done()
    return line
