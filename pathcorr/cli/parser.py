"""The parser of the ``pathcorr`` command line: subcommands, their arguments and range checks.

Arguments are range-checked here (argparse exits 2 with its usage line), so no command starts
its work on a seed, port or count it cannot use.
"""

from __future__ import annotations

import argparse

from pathcorr import __version__
from pathcorr.cli import archive_commands, commands


def _integer(low: int, high: int | None = None):
    """An argparse type: an integer in ``low..high`` (no upper bound if None)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low or (high is not None and value > high):
            bounds = f"in {low}..{high}" if high is not None else f">= {low}"
            raise argparse.ArgumentTypeError(f"expected an integer {bounds}, got {value}")
        return value
    return parse


def _amount(unit: str):
    """An argparse type: a finite number of ``unit`` (seconds, days) >= 0."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number of {unit}, got {text!r}") from None
        if not (value >= 0.0 and value != float("inf")):
            raise argparse.ArgumentTypeError(f"expected a finite number of {unit} >= 0, got {text}")
        return value
    return parse


_seconds, _days = _amount("seconds"), _amount("days")


SEED = _integer(0, 2**63 - 1)
PORT = _integer(0, 65535)


def _archive_options(parser: argparse.ArgumentParser, what: str) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--archive", default=None, metavar="PATH",
                       help=f"{what} in the zarr archive at PATH (a directory or store URL; created if "
                            f"missing). Default: {commands.DEFAULT_ARCHIVE_DIR}/<cell name>.zarr in the "
                            "working directory")
    where.add_argument("--no-archive", action="store_true", help="archive nothing")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pathcorr", description="Offline path correction for robot cells with a laser stripe sensor."
    )
    parser.add_argument("--version", action="version", version=f"pathcorr {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    cell = sub.add_parser("cell", help="show or check a cell file").add_subparsers(
        dest="action", required=True, metavar="ACTION"
    )
    show = cell.add_parser("show", help="summary of a cell (default: the embedded default cell)")
    show.add_argument("path", nargs="?", default=None)
    show.set_defaults(func=commands.cell_show)
    check = cell.add_parser("check", help="validate a cell file; exit code 0 if valid, 1 with the errors; "
                                          "values that look like unit slips are warnings")
    check.add_argument("path")
    check.add_argument("--strict", action="store_true", help="treat the warnings as errors (exit 1)")
    check.set_defaults(func=commands.cell_check)
    run = sub.add_parser(
        "run", help="train the cell, perform one measurement run on the simulator, report the corrections"
    )
    run.add_argument("--cell", default=None, help="cell file (default: the embedded default cell)")
    run.add_argument("--seed", type=SEED, default=None, help="random seed >= 0 (default: the cell's seed)")
    run.add_argument("--motion", choices=("flyby", "stop"), default="flyby",
                     help="measurement motion: fly-by (approximate positioning) or stop-and-go")
    run.add_argument("--json", default=None, metavar="FILE", help="also write the run as JSON")
    run.add_argument("--report", default=None, metavar="DIR",
                     help="also write the run's page DIR/run.html (self-contained HTML, docs/report.md)")
    run.add_argument("--format", choices=("text", "markdown", "csv"), default="text",
                     help="the report's tables as text (default) or Markdown; csv: the per-point table only")
    run.add_argument("--line", nargs="?", const="default", default=None, metavar="LINE.toml",
                     help="run a line instead (default: the embedded default line): measure once, "
                          "re-find at each station, print each station's tables (docs/lines.md)")
    _archive_options(run, "archive the cell, the training and the run")
    run.set_defaults(func=commands.run)
    runs = sub.add_parser("runs", help="list, show, prune or measure the runs of an archive").add_subparsers(
        dest="action", required=True, metavar="ACTION"
    )
    runs_list = runs.add_parser("list", help="one line per run: time, work object, status, eq. 8 summary")
    runs_list.add_argument("archive", metavar="ARCHIVE", help="archive directory or store URL")
    runs_list.set_defaults(func=archive_commands.runs_list)
    runs_show = runs.add_parser("show", help="one run, one line per correction point")
    runs_show.add_argument("archive", metavar="ARCHIVE", help="archive directory or store URL")
    runs_show.add_argument("run", metavar="RUN", help="run id (see 'runs list')")
    runs_show.set_defaults(func=archive_commands.runs_show)
    prune = runs.add_parser("prune", help="drop the profiles of old runs; their features, poses and "
                            "results stay (recompute still works); crash-safe")
    prune.add_argument("archive", metavar="ARCHIVE", help="archive directory or store URL")
    prune.add_argument("--profiles-older-than", type=_days, required=True, metavar="DAYS",
                       help="prune the profiles of runs older than DAYS (0: every run)")
    prune.set_defaults(func=archive_commands.runs_prune)
    du = runs.add_parser("du", help="the archive's size by kind (profiles, run data, results, ...)")
    du.add_argument("archive", metavar="ARCHIVE", help="archive directory or store URL")
    du.set_defaults(func=archive_commands.runs_du)
    rep = sub.add_parser("report",
                         help="HTML pages of archived runs and the trend over them (docs/report.md)")
    rep.add_argument("archive", metavar="ARCHIVE", help="archive directory or store URL")
    rep.add_argument("runs", nargs="*", metavar="RUN",
                     help="run ids (default: the latest complete run; with --trend: every complete run)")
    rep.add_argument("--out", required=True, metavar="DIR", help="folder of the pages (created if missing)")
    rep.add_argument("--trend", action="store_true",
                     help="also the control charts over the runs: DIR/trend.html and DIR/trend.csv")
    rep.add_argument("--baseline", type=_integer(5), default=None, metavar="N",
                     help="runs of the trend's baseline (default: the first 30, or all if fewer)")
    rep.set_defaults(func=archive_commands.report)
    exp = sub.add_parser("export", help="an archived run's corrections for one robot in its own format "
                                        "(docs/exports.md)")
    exp.add_argument("archive", metavar="ARCHIVE", help="archive directory or store URL")
    exp.add_argument("run", metavar="RUN", help="run id (see 'runs list')")
    exp.add_argument("--robot", required=True, metavar="NAME", help="application robot of the cell")
    exp.add_argument("--program", default=None, metavar="NAME", help="only this program of the robot")
    exp.add_argument("--format", required=True, choices=("krl", "rapid", "fanuc", "csv"),
                     help="KUKA KRL .dat, ABB RAPID .mod, FANUC position registers, CSV")
    exp.add_argument("--out", default=None, metavar="FILE", help="write FILE instead of standard output")
    exp.set_defaults(func=archive_commands.export)
    rec = sub.add_parser(
        "recompute", help="recompute the corrections of archived runs with another training or settings",
        description="Recompute eq. 7/8, the joint estimate and the correction tables of archived runs from "
                    "their archived features (no profiles needed), with an archived training and estimation/"
                    "planning settings, on dask; write them beside the originals (results "
                    "'recomputed.<training>.<settings digest>' of each run, or runs of --out) and print "
                    "old vs new per run and per robot and point.",
        epilog="Exit codes: 0 every run recomputed (or already recomputed, identical); "
               f"{archive_commands.RUNS_FAILED} some runs failed (each named in its line with the reason, "
               "e.g. a "
               "corrupt array or a different result under the same name; the others are recomputed and "
               "written); 1 an error before any run (unreadable archive, bad settings file, unknown run "
               "or training, no worker within --wait).")
    rec.add_argument("archive", metavar="ARCHIVE",
                     help="archive directory or store URL (the workers open it too)")
    rec.add_argument("--training", default=None, metavar="ID",
                     help="archived training for every run (default: each run's own)")
    rec.add_argument("--settings", default=None, metavar="FILE.toml",
                     help="[estimation] robust, robust_k, outlier_threshold, max_iterations, tol; "
                          "[planning] backend (default: the defaults of each)")
    rec.add_argument("--out", default=None, metavar="ARCHIVE2",
                     help="write the recomputed runs into this archive (created if missing) instead of "
                          "results beside the originals")
    rec.add_argument("--workers", type=_integer(1, 64), default=1, metavar="N",
                     help="local dask worker processes, one thread each (default 1)")
    rec.add_argument("--scheduler", default=None, metavar="tcp://host:port",
                     help="use this dask scheduler instead of a local cluster")
    rec.add_argument("--runs", nargs="+", default=None, metavar="ID", help="only these runs (default: all)")
    from pathcorr.recompute import WAIT

    rec.add_argument("--wait", type=_seconds, default=WAIT, metavar="S",
                     help=f"wait up to S s for a first worker on a scheduler that has none, saying so "
                          f"(default {WAIT:g})")
    rec.set_defaults(func=archive_commands.recompute)
    serve = sub.add_parser("serve", help="serve the robot interface (TCP, and a serial line if given) "
                                         "for the cell, with the simulator as the sensor")
    serve.add_argument("--cell", default=None, help="cell file (default: the embedded default cell)")
    serve.add_argument("--host", default=None,
                       help="address to listen on (default: the cell's [interface] host)")
    serve.add_argument("--port", type=PORT, default=None,
                       help="TCP port, 0 = any free one (default: the cell's [interface] port)")
    serve.add_argument("--serial", default=None, metavar="DEVICE",
                       help="also serve this serial device (default: the cell's, if its transport is serial)")
    serve.add_argument("--seed", type=SEED, default=None, help="simulator seed (default: the cell's seed)")
    serve.add_argument("--line", nargs="?", const="default", default=None, metavar="LINE.toml",
                       help="serve a line instead (default: the embedded default line): the robots of every "
                            "station, re-finds downstream (docs/lines.md, docs/protocol.md)")
    _archive_options(serve, "archive the cell, every training set and every finished run")
    serve.set_defaults(func=commands.serve)
    sim = sub.add_parser("robot-sim", help="run a robot of the cell against a running server: the "
                         "measurement robot trains and measures, an application robot gets its corrections")
    sim.add_argument("--cell", default=None, help="cell file (default: the embedded default cell)")
    sim.add_argument("--robot", required=True, help="robot name of the cell")
    sim.add_argument("--line", nargs="?", const="default", default=None, metavar="LINE.toml",
                     help="a robot of a line's station against a line server (default: the embedded default "
                          "line); --workobject then takes comma-separated ids, worked through in order")
    sim.add_argument("--station", default=None, help="with --line: the robot's station (default: the "
                                                     "measurement station)")
    sim.add_argument("--host", default=None, help="server address (default: the cell's [interface] host)")
    sim.add_argument("--port", type=PORT, default=None, help="server TCP port (default: the cell's)")
    sim.add_argument("--serial", default=None, metavar="DEVICE",
                     help="talk over this serial device instead of TCP")
    sim.add_argument("--seed", type=SEED, default=None,
                     help="the server's simulator seed, for the truth an application robot is scored against")
    sim.add_argument("--workobject", default="", help="work-object id (measurement robot: WO-0001; "
                                                      "application robot: the latest run)")
    sim.add_argument("--wait", type=_seconds, default=0.0, metavar="S",
                     help="wait up to S s for a finished run (measurement robot: 60 s)")
    sim.add_argument("--json", default=None, metavar="FILE", help="also write the report as JSON")
    sim.add_argument("--located", action="store_true",
                     help="measurement robot: measure WO/locate first, fetch its LOCATION, shift the "
                          "measurement program's frame by it and measure WO there (docs/cells.md)")
    sim.set_defaults(func=commands.robot_sim)
    plan = sub.add_parser("plan", help="plan a cell: correction points").add_subparsers(
        dest="action", required=True, metavar="ACTION"
    )
    points = plan.add_parser("points", help="choose how many correction points and where, so that every "
                             "application point meets its tolerance at a confidence (exit code 2: "
                             "some cannot; they get a best-effort plan and the reason)")
    points.add_argument("--cell", default=None, help="cell file (default: the embedded default cell)")
    points.add_argument("--target-mm", type=float, default=None, metavar="X",
                        help="tolerance of every application point, mm (default: each robot's "
                             "process_tolerance_mm)")
    points.add_argument("--confidence", type=float, default=0.95, metavar="P",
                        help="probability that a point's error is inside its tolerance (default 0.95)")
    points.add_argument("--write", default=None, metavar="CELL.toml",
                        help="also write the cell with the planned correction points")
    points.set_defaults(func=commands.plan_points)
    refind = plan.add_parser("refind", help="choose a line station's re-finds: how many, where, in which "
                             "directions, and the accuracy each count gives (docs/lines.md)")
    refind.add_argument("--line", default=None, help="line file (default: the embedded default line)")
    refind.add_argument("--station", required=True, help="a downstream station of the line")
    refind.add_argument("--count", type=int, default=8, help="re-finds to plan at most (default 8)")
    refind.add_argument("--seed", type=SEED, default=None, help="seed of the simulated measurement run")
    refind.set_defaults(func=commands.plan_refind)
    study = sub.add_parser("study", help="run a planning study: tables, a figure and its answer "
                                         "(density, compensation, robots, estimators, line)")
    study.add_argument("name", metavar="NAME", help="density, compensation, robots, estimators or line")
    study.add_argument("--quick", action="store_true", help="a small version (seconds; the tests run it)")
    study.add_argument("--out", default=None, metavar="DIR",
                       help="output folder (default: study-results/NAME, -quick appended for --quick)")
    study.add_argument("--seed", type=SEED, default=None, help="random seed (default: the study's)")
    study.set_defaults(func=commands.study)
    return parser
