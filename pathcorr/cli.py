"""The ``pathcorr`` command line: a thin layer that parses arguments and calls the core.

Each subcommand takes the parsed arguments and returns the process exit code. Arguments are
range-checked by the parser (exit 2 with its usage line); every place a command writes is
checked before its work starts (:mod:`pathcorr.places`). Exit codes: 0 done; 1 an error of
the project (:class:`PathcorrError`) or of the system (a file, a socket), printed as one line;
2 a bad argument; 130 interrupted (Ctrl-C); 141 the output was closed early (``| head``);
commands document their own further codes (``recompute``: 3; ``run``: 4 when a robot with
``on_reject = "stop"`` got rejected rows or rows out of tolerance).
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING

from pathcorr import __version__
from pathcorr.errors import PathcorrError

if TYPE_CHECKING:
    from pathcorr.cell.model import Cell


def _cell_show(args: argparse.Namespace) -> int:
    from pathcorr.cell.loader import load_cell
    from pathcorr.texttables import cell_summary

    print(cell_summary(load_cell(args.path)))
    return 0


def _cell_check(args: argparse.Namespace) -> int:
    from pathcorr.cell.loader import load_cell
    from pathcorr.cell.plausibility import doubts

    cell = load_cell(args.path)
    found = doubts(cell)
    for d in found:
        print(f"pathcorr: {'error' if args.strict else 'warning'}: {cell.source}: {d}", file=sys.stderr)
    if found and args.strict:
        return 1
    print(f"{cell.source}: ok ({len(cell.robots)} robots, {len(cell.measurement.points)} correction points"
          f"{f', {len(found)} warnings' if found else ''})")
    return 0


def _run(args: argparse.Namespace) -> int:
    import json

    from pathcorr.cell.loader import load_cell
    from pathcorr.places import check_file
    from pathcorr.simulation.job import run_job
    from pathcorr.simulation.job_report import outcomes, run_json, run_text
    from planner.outcome import STOP_EXIT

    cell = load_cell(args.cell)
    if args.json:
        check_file(args.json, "--json")
    archive = _archive_path(args, cell)
    result = run_job(cell, seed=args.seed, mode=args.motion)
    print(run_text(result))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(run_json(result), fh, indent=1)
        print(f"\nwrote {args.json}")
    untrained = [p.name for p, t in zip(result.cell.measurement.points, result.trainings, strict=True)
                 if t is None]
    if archive is not None and untrained:  # the archive keeps trainings of every point only
        print(f"\nnot archived: points {', '.join(untrained)} are untrained")
    elif archive is not None:
        print(f"\n{_archive_job(result, archive)}")
    stopped = [o.program for o in outcomes(result) if o.stop]
    if stopped:
        print(f"pathcorr: stop: {', '.join(stopped)}: a robot with on_reject = stop got rejected rows or "
              f"rows out of tolerance (exit {STOP_EXIT})", file=sys.stderr)
        return STOP_EXIT
    return 0


DEFAULT_ARCHIVE_DIR = "pathcorr-archive"
"""Directory under the working directory that holds one archive per cell by default."""


def _archive_path(args: argparse.Namespace, cell: Cell) -> str | None:
    """Where ``run`` / ``serve`` archive: ``--archive``, else ``pathcorr-archive/<cell name>.zarr``
    under the working directory; None with ``--no-archive``. Checked to be writable."""
    import re
    from pathlib import Path

    from pathcorr.places import check_folder

    if args.no_archive:
        return None
    if args.archive:
        check_folder(args.archive, "--archive")
        return args.archive
    path = str(Path.cwd() / DEFAULT_ARCHIVE_DIR / (re.sub(r"[^A-Za-z0-9_.-]", "-", cell.name) + ".zarr"))
    check_folder(path, "the archive (--archive PATH or --no-archive to change it)")
    return path


def _archive_job(result, path: str) -> str:
    """Archive the job's cell, training and run; the clock is read here, at the edge."""
    from datetime import UTC, datetime
    from pathlib import Path

    from pathcorr.archive import open_archive
    from pathcorr.errors import CellError
    from pathcorr.simulation.job_archive import archive_job

    try:
        text = Path(result.cell.source).read_text(encoding="utf-8")
    except OSError as exc:
        raise CellError(f"{result.cell.source}: cannot read the cell file to archive it "
                        f"({exc.strerror})") from exc
    now = datetime.now(UTC)
    run_id = f"run-{now:%Y%m%dT%H%M%S.%f}Z"
    cell_id, training_id = archive_job(open_archive(path, mode="a"), result, text, now, run_id,
                                       workobject_id=f"sim-seed{result.seed}")
    return f"archived run {run_id} (training {training_id}, cell {cell_id}) in {path}"


def _runs_list(args: argparse.Namespace) -> int:
    from pathcorr.archive import list_runs, open_archive
    from pathcorr.archive.summaries import runs_listing

    print(runs_listing(args.archive, list_runs(open_archive(args.archive))))
    return 0


def _runs_show(args: argparse.Namespace) -> int:
    from pathcorr.archive import open_archive, read_run, read_training
    from pathcorr.archive.summaries import run_detail
    from pathcorr.errors import ArchiveError

    archive = open_archive(args.archive)
    run = read_run(archive, args.run, profiles=False)
    dofs, note = [None] * len(run.point_names), ""
    if run.training_id is not None:
        try:
            dofs = [t.dofs for t in read_training(archive, run.training_id).trainings]
        except ArchiveError as exc:
            note = f"(all DOFs shown: {exc})"
    print(run_detail(run, dofs, note))
    return 0


RUNS_FAILED = 3
"""Exit code of ``pathcorr recompute`` when some runs could not be recomputed (1: nothing ran)."""


def _recompute(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pathcorr.archive.summaries import recompute_text
    from pathcorr.recompute.batch import dask_client, recompute
    from pathcorr.recompute.core import RecomputeSettings, load_settings

    settings = load_settings(args.settings) if args.settings else RecomputeSettings()
    with dask_client(args.workers, args.scheduler) as client, \
            tqdm(unit="run", file=sys.stderr, disable=None, desc="recompute") as bar:
        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        report = recompute(args.archive, client, training_id=args.training, settings=settings, out=args.out,
                           run_ids=args.runs, progress=progress, wait=args.wait,
                           say=lambda message: print(f"pathcorr: {message}", file=sys.stderr, flush=True))
    print(recompute_text(report))
    return RUNS_FAILED if report.failed else 0


def _serve(args: argparse.Namespace) -> int:
    import logging

    from pathcorr.cell.loader import load_cell
    from pathcorr.correction.station import Station
    from pathcorr.interface.server import run_server
    from pathcorr.simulation.sensor_source import SimulatedSensor

    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    cell = load_cell(args.cell)
    iface = cell.interface
    device = args.serial or (iface.serial_device if iface.transport == "serial" else "")
    on_run, archive = None, _archive_path(args, cell)
    if archive is not None:
        from pathlib import Path

        from pathcorr.archive import open_archive
        from pathcorr.archive.recorder import StationArchive

        on_run = StationArchive(open_archive(archive, mode="a"), cell,
                                Path(cell.source).read_text(encoding="utf-8")).record
        print(f"pathcorr serve: archiving trainings and runs in {archive}", flush=True)
    station = Station(cell, SimulatedSensor(cell, args.seed), on_run=on_run)
    return run_server(station, iface, args.host or iface.host, iface.port if args.port is None else args.port,
                      device, announce=lambda line: print(f"pathcorr serve: listening on {line}", flush=True))


def _robot_sim(args: argparse.Namespace) -> int:
    import json

    from pathcorr.cell.loader import load_cell
    from pathcorr.interface.client import Client, SerialLink, TcpLink
    from pathcorr.simulation.robot_sim import application_robot, measurement_robot, report_json, report_text
    from pathcorr.simulation.sensor_source import SimulatedSensor

    cell = load_cell(args.cell)
    cell.robot(args.robot)
    if args.json:
        from pathcorr.places import check_file

        check_file(args.json, "--json")
    iface = cell.interface
    link = (SerialLink(args.serial, iface.baudrate) if args.serial else
            TcpLink(args.host or iface.host, iface.port if args.port is None else args.port))
    with Client(link) as client:
        if args.robot == cell.sensor.robot:
            report = measurement_robot(client, cell, args.workobject or "WO-0001", wait=args.wait or 60.0)
        else:
            truth = SimulatedSensor(cell, args.seed).truth
            report = application_robot(client, cell, args.robot, truth, args.workobject, wait=args.wait)
    print(report_text(report))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(report_json(report), fh, indent=1)
        print(f"\nwrote {args.json}")
    return 0


def _plan_points(args: argparse.Namespace) -> int:
    import math
    from pathlib import Path

    from pathcorr.cell.loader import default_cell_path, load_cell
    from pathcorr.errors import CellError, PlanningError
    from planner.points import (
        best_effort,
        cell_plan,
        make_design,
        met_as_asked,
        plan_even,
        plan_points,
        plan_report,
        planned_cell_text,
        shortfalls,
    )

    if args.target_mm is not None and not (math.isfinite(args.target_mm) and args.target_mm > 0):
        raise PlanningError(f"--target-mm must be a tolerance > 0 mm, got {args.target_mm:g}")
    if not 0.0 < args.confidence < 1.0:
        raise PlanningError(f"--confidence must be a probability in (0, 1), got {args.confidence:g}")
    source = Path(args.cell) if args.cell else default_cell_path()
    cell = load_cell(source)
    target = None if args.target_mm is None else args.target_mm * 1e-3
    asked = make_design(cell, target=target, confidence=args.confidence)
    design = best_effort(asked)  # points that cannot meet their tolerance get a best-effort plan
    plan = plan_points(design)
    print(plan_report(plan, (plan_even(design, plan.attained), cell_plan(design)), asked=asked))
    short = shortfalls(plan, asked)
    if args.write:
        out = Path(args.write)
        text = planned_cell_text(source.read_text(encoding="utf-8"), plan, source.parent, out.parent)
        try:
            out.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise CellError(f"{out}: cannot write the cell file ({exc.strerror})") from exc
        written = load_cell(out)
        print(f"\nwrote {out}: {len(written.measurement.points)} correction points")
    if short:
        outside = int((~met_as_asked(plan, asked)).sum())
        print(f"pathcorr: warning: {outside} of {len(asked.requirements.name)} application points do not "
              f"meet their tolerance (programs {', '.join(s.program for s in short)}; see 'not met' above)",
              file=sys.stderr)
        return 2
    return 0


def _study(args: argparse.Namespace) -> int:
    from studies import study_main

    main = study_main(args.name)
    argv = (["--quick"] if args.quick else []) + (["--out", args.out] if args.out else []) \
        + ([] if args.seed is None else ["--seed", str(args.seed)])
    return main(argv)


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


def _seconds(text: str) -> float:
    """An argparse type: a finite number of seconds >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (value >= 0.0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds >= 0, got {text}")
    return value


SEED = _integer(0, 2**63 - 1)
PORT = _integer(0, 65535)


def _archive_options(parser: argparse.ArgumentParser, what: str) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--archive", default=None, metavar="PATH",
                       help=f"{what} in the zarr archive at PATH (a directory or store URL; created if "
                            f"missing). Default: {DEFAULT_ARCHIVE_DIR}/<cell name>.zarr in the working "
                            "directory")
    where.add_argument("--no-archive", action="store_true", help="archive nothing")


def _build_parser() -> argparse.ArgumentParser:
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
    show.set_defaults(func=_cell_show)
    check = cell.add_parser("check", help="validate a cell file; exit code 0 if valid, 1 with the errors; "
                                          "values that look like unit slips are warnings")
    check.add_argument("path")
    check.add_argument("--strict", action="store_true", help="treat the warnings as errors (exit 1)")
    check.set_defaults(func=_cell_check)
    run = sub.add_parser(
        "run", help="train the cell, perform one measurement run on the simulator, report the corrections"
    )
    run.add_argument("--cell", default=None, help="cell file (default: the embedded default cell)")
    run.add_argument("--seed", type=SEED, default=None, help="random seed >= 0 (default: the cell's seed)")
    run.add_argument("--motion", choices=("flyby", "stop"), default="flyby",
                     help="measurement motion: fly-by (approximate positioning) or stop-and-go")
    run.add_argument("--json", default=None, metavar="FILE", help="also write the run as JSON")
    _archive_options(run, "archive the cell, the training and the run")
    run.set_defaults(func=_run)
    runs = sub.add_parser("runs", help="list or show the runs of an archive").add_subparsers(
        dest="action", required=True, metavar="ACTION"
    )
    runs_list = runs.add_parser("list", help="one line per run: time, work object, status, eq. 8 summary")
    runs_list.add_argument("archive", metavar="ARCHIVE", help="archive directory or store URL")
    runs_list.set_defaults(func=_runs_list)
    runs_show = runs.add_parser("show", help="one run, one line per correction point")
    runs_show.add_argument("archive", metavar="ARCHIVE", help="archive directory or store URL")
    runs_show.add_argument("run", metavar="RUN", help="run id (see 'runs list')")
    runs_show.set_defaults(func=_runs_show)
    rec = sub.add_parser(
        "recompute", help="recompute the corrections of archived runs with another training or settings",
        description="Recompute eq. 7/8, the joint estimate and the correction tables of archived runs from "
                    "their archived features (no profiles needed), with an archived training and estimation/"
                    "planning settings, on dask; write them beside the originals (results "
                    "'recomputed.<training>.<settings digest>' of each run, or runs of --out) and print "
                    "old vs new per run and per robot and point.",
        epilog=f"Exit codes: 0 every run recomputed (or already recomputed, identical); {RUNS_FAILED} some "
               "runs failed (each named in its line with the reason, e.g. a corrupt array or a different "
               "result under the same name; the others are recomputed and written); 1 an error before any "
               "run (unreadable archive, bad settings file, unknown run or training, no worker within "
               "--wait).")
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
    rec.set_defaults(func=_recompute)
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
    _archive_options(serve, "archive the cell, every training set and every finished run")
    serve.set_defaults(func=_serve)
    sim = sub.add_parser("robot-sim", help="run a robot of the cell against a running server: the "
                         "measurement robot trains and measures, an application robot gets its corrections")
    sim.add_argument("--cell", default=None, help="cell file (default: the embedded default cell)")
    sim.add_argument("--robot", required=True, help="robot name of the cell")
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
    sim.set_defaults(func=_robot_sim)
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
    points.set_defaults(func=_plan_points)
    study = sub.add_parser("study", help="run a planning study: tables, a figure and its answer "
                                         "(density, compensation, robots, estimators)")
    study.add_argument("name", metavar="NAME", help="density, compensation, robots or estimators")
    study.add_argument("--quick", action="store_true", help="a small version (seconds; the tests run it)")
    study.add_argument("--out", default=None, metavar="DIR",
                       help="output folder (default: study-results/NAME, -quick appended for --quick)")
    study.add_argument("--seed", type=SEED, default=None, help="random seed (default: the study's)")
    study.set_defaults(func=_study)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pathcorr`` console script; returns the exit code."""
    args = _build_parser().parse_args(argv)
    try:
        return args.func(args)
    except PathcorrError as exc:
        print(f"pathcorr: error: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        # the reader closed the output (``pathcorr run | head``): stop quietly, and keep Python
        # from failing again when it flushes stdout at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        print("pathcorr: output closed early (broken pipe)", file=sys.stderr)
        return 141
    except KeyboardInterrupt:
        print("pathcorr: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"pathcorr: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
