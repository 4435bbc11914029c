"""The main job on a simulated line: measure once, carry the shape, re-find at each station.

Per work object: the measurement station's run (the cell's main job: train once, measure,
correct, its own tables), then at each downstream station three ways to its tables, each
applied by that station's own robots in its own true world (:mod:`pathcorr.simulation.line_truth`):

* ``refind``: the carried shape and the station's re-finds (:func:`estimation.line.estimate_station`);
* ``carry``: the measurement station's tables applied unchanged;
* ``full``: a full measurement run at the station (an identically trained sensor robot).

The station's estimate never reads the truth; the scores compare against it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimation.line import LineSettings, RefindSet, StationEstimate
from pathcorr.correction.pipeline import refused
from pathcorr.line.model import Line
from pathcorr.line.refinds import refind_set
from pathcorr.line.station_run import carried, solve_station, upstream_refusal
from pathcorr.simulation.apply import applied_errors
from pathcorr.simulation.controller import measure, train_station
from pathcorr.simulation.line_truth import draw_line_truth, line_robots, refind_values
from pathcorr.simulation.line_world import LineWorld
from pathcorr.simulation.runs import run_truth
from pathcorr.simulation.sensor_source import SimulatedSensor
from planner.distribute import point_estimates

METHODS = ("refind", "carry", "full")
"""The ways a downstream station gets its tables (module docstring)."""


@dataclass(frozen=True)
class ProgramScore:
    """One program at one station for one work object: per applied row (M,) its squared 3-D
    applied error (m^2, NaN where not applied) and predicted 3-D variance (m^2)."""

    sq_error: np.ndarray
    variance: np.ndarray


@dataclass(frozen=True)
class StationRun:
    """One work object at one downstream station."""

    station: str
    estimate: StationEstimate
    refinds: np.ndarray
    """(m, 3) m the re-find values the station received."""
    tables: dict[str, dict]
    """Per method (:data:`METHODS`) the tables of the station's programs."""
    scores: dict[str, dict[str, ProgramScore]]
    """Per method and program the applied errors and predicted variances."""
    refused: str = ""
    """Why the station's re-found tables were refused as a whole ("" when they were not): the
    measurement run was refused (model mismatch), so its shape is not carried."""


@dataclass(frozen=True)
class LineRun:
    """One work object down the line: the measurement station's run and each station's."""

    workobject: str
    measurement_tables: dict
    measurement_scores: dict[str, ProgramScore]
    stations: tuple[StationRun, ...]


def _scores(plan, estimate, errors: dict, programs) -> dict[str, ProgramScore]:
    out = {}
    for p in plan.programs:
        if p.program.name not in programs:
            continue
        _, cov = point_estimates(p, estimate)
        var = np.trace(cov[:, :3, :3], axis1=1, axis2=2) + 3.0 * p.accuracy**2
        out[p.program.name] = ProgramScore(np.sum(errors[p.program.name] ** 2, axis=1), var)
    return out


class LineJob:
    """A trained line: the measurement station trained once, then work objects one by one."""

    def __init__(self, line: Line, seed: int | None = None, settings: LineSettings | None = None,
                 redraw_robots: bool = True, world: bool = False) -> None:
        self.line = line
        self.seed = line.simulation.seed if seed is None else seed
        cell = line.cell
        self.rng = np.random.default_rng([self.seed, 18])
        self.sensor = SimulatedSensor(cell, self.seed)
        self.station = train_station(cell, self.sensor)
        # the measuring robot stays the one the points were trained with
        self.robots = line_robots(line, self.rng, self.sensor.truth.robots[cell.sensor.robot])
        self.plan = self.station.planning()
        self.refind_sets = {s.name: refind_set(cell, s) for s in line.downstream}
        self.settings = settings or LineSettings()
        self.count = 0
        self.redraw_robots = redraw_robots
        """Every work object meets new application robots (kinematic errors drawn again, as
        :func:`pathcorr.simulation.calibration.calibrate` does): the predicted 1-sigma uses the
        robots' accuracy figures, an ensemble statement; False keeps each station's robots."""
        measuring = self.sensor.truth.robots[cell.sensor.robot]
        self.world = LineWorld(line, self.seed, measuring) if world else None
        """``world``: each work object's truth and re-find values from the seed and its id alone
        (:class:`~pathcorr.simulation.line_world.LineWorld`, what the line server and its
        simulated robots use), not from the job's random stream; the scores still draw from it."""

    def refind(self, station, shape, z: np.ndarray, count: int | None = None) -> tuple[StationEstimate, dict]:
        """The station's estimate and tables from its first ``count`` re-finds (all: None)."""
        rs = self.refind_sets[station.name]
        if count is not None:
            rs = RefindSet(rs.names[:count], *(getattr(rs, f)[:count] for f in
                                               ("feature", "arclength", "p_wobj", "axes", "n_rows", "noise")))
            z = z[:count]
        return solve_station(station, shape, rs, z, self.plan, self.settings)

    def run(self, full: bool = True, counts: dict[str, tuple[int, ...]] | None = None,
            workobject: str | None = None) -> LineRun:
        """One work object down the line (``full``: also the full re-measurement baseline;
        ``counts``: per station also the tables from its first k re-finds, method ``"refind k"``;
        ``workobject``: its id, default ``wo-<count>``)."""
        line, cell, rng = self.line, self.line.cell, self.rng
        name = f"wo-{self.count}" if workobject is None else workobject
        self.count += 1
        if self.world is not None:
            truth = self.world.truth(name)
        else:
            if self.count > 1 and self.redraw_robots:  # a new draw of every station's robots
                self.robots = line_robots(line, rng, self.robots[0][cell.sensor.robot])
            truth = draw_line_truth(line, rng, self.robots)
        self.sensor.truth = truth.stations[0]
        result = measure(self.station, self.sensor, name)
        first = line.stations[0]
        needed0 = run_truth(cell, truth.stations[0]).applications
        errors0 = applied_errors(cell, truth.stations[0], needed0, result.tables, rng)
        runs = []
        for k, st in enumerate(line.stations[1:], start=1):
            world = truth.stations[k]
            shape = carried(line, st, result)
            z = refind_values(line, st, world, rng) if self.world is None else self.world.refinds(st, name)
            est, tables = self.refind(st, shape, z)
            why = upstream_refusal(result)
            if why:
                tables = refused(tables)
            needed = run_truth(cell, world).applications
            methods = {"refind": (tables, est), "carry": (result.tables, result.estimate)}
            for count in (counts or {}).get(st.name, ()):
                methods[f"refind {count}"] = self.refind(st, shape, z, count)[::-1]
            if full:
                self.sensor.truth = world
                again = measure(self.station, self.sensor, f"{name}@{st.name}")
                methods["full"] = (again.tables, again.estimate)
            scores, all_tables = {}, {}
            for method, (tabs, estimate) in methods.items():
                errors = applied_errors(cell, world, needed, tabs, rng)
                scores[method] = _scores(self.plan, estimate, errors, st.programs)
                all_tables[method] = {p: tabs[p] for p in st.programs}
            runs.append(StationRun(st.name, est, z, all_tables, scores, why))
        return LineRun(name, {p: result.tables[p] for p in first.programs},
                       _scores(self.plan, result.estimate, errors0, first.programs), tuple(runs))


def pooled(runs: list[LineRun], station: str, program: str, method: str) -> tuple[float, float, int]:
    """Applied 3-D error RMS (m), predicted RMS 1-sigma (m) and rows, pooled over ``runs``."""
    sq, var = [], []
    for run in runs:
        st = next(s for s in run.stations if s.station == station)
        score = st.scores[method][program]
        ok = np.isfinite(score.sq_error)
        sq.append(score.sq_error[ok])
        var.append(score.variance[ok])
    sq_all, var_all = np.concatenate(sq), np.concatenate(var)
    if not sq_all.size:
        return float("nan"), float("nan"), 0
    return float(np.sqrt(np.mean(sq_all))), float(np.sqrt(np.mean(var_all))), int(sq_all.size)
