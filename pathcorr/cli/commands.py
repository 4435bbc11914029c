"""The commands of the ``pathcorr`` command line: one function per subcommand.

Each takes the parsed arguments and returns the process exit code; the core is imported
inside each (a command pays only for what it uses). The parser is :mod:`pathcorr.cli.parser`,
the entry point and its exit codes :mod:`pathcorr.cli`.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pathcorr.cell.model import Cell


def cell_show(args: argparse.Namespace) -> int:
    from pathcorr.cell.loader import load_cell
    from pathcorr.texttables import cell_summary

    print(cell_summary(load_cell(args.path)))
    return 0


def cell_check(args: argparse.Namespace) -> int:
    from pathcorr.cell.geometry_check import geometry_problems
    from pathcorr.cell.loader import load_cell
    from pathcorr.cell.plausibility import doubts
    from pathcorr.cell.tolerance_span import span_doubts
    from planner.limit_span import limit_doubts

    cell = load_cell(args.path)
    problems = geometry_problems(cell)
    for p in problems:
        print(f"pathcorr: error: {cell.source}: {p}", file=sys.stderr)
    found = (*doubts(cell), *span_doubts(cell), *limit_doubts(cell))
    for d in found:
        print(f"pathcorr: {'error' if args.strict else 'warning'}: {cell.source}: {d}", file=sys.stderr)
    if problems or (found and args.strict):
        return 1
    print(f"{cell.source}: ok ({len(cell.robots)} robots, {len(cell.measurement.points)} correction points"
          f"{f', {len(found)} warnings' if found else ''})")
    return 0


def run(args: argparse.Namespace) -> int:
    import json

    from pathcorr.cell.loader import load_cell
    from pathcorr.places import check_file
    from pathcorr.simulation.job import run_job
    from pathcorr.simulation.job_report import outcomes, run_json
    from planner.outcome import STOP_EXIT

    if getattr(args, "line", None) is not None:
        return run_line(args)
    cell = load_cell(args.cell)
    if args.json:
        check_file(args.json, "--json")
    if args.report:
        from pathcorr.places import check_folder

        check_folder(args.report, "--report")
    archive = _archive_path(args, cell)
    result = run_job(cell, seed=args.seed, mode=args.motion)
    _print_run(result, args.format)
    # with --format csv standard output is the table alone; what was written goes to stderr
    out = sys.stderr if args.format == "csv" else sys.stdout
    if args.report:
        from pathcorr.report.files import write_run_page
        from pathcorr.report.sources import view_of_job

        print(f"\nwrote {write_run_page(view_of_job(result), args.report, 'run')}", file=out)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(run_json(result), fh, indent=1)
        print(f"\nwrote {args.json}", file=out)
    untrained = [p.name for p, t in zip(result.cell.measurement.points, result.trainings, strict=True)
                 if t is None]
    if archive is not None and untrained:  # the archive keeps trainings of every point only
        print(f"\nnot archived: points {', '.join(untrained)} are untrained", file=out)
    elif archive is not None:
        print(f"\n{_archive_job(result, archive)}", file=out)
    stopped = [o.program for o in outcomes(result) if o.stop]
    if stopped:
        print(f"pathcorr: stop: {', '.join(stopped)}: a robot with on_reject = stop got rejected rows or "
              f"rows out of tolerance (exit {STOP_EXIT})", file=sys.stderr)
        return STOP_EXIT
    return 0


def _print_run(result, fmt: str) -> None:
    """The job's report: ``text`` or ``markdown`` the whole report with its tables in that format;
    ``csv`` the per-point table alone (one header line, for a spreadsheet)."""
    from pathcorr.simulation.job_report import point_table, run_text
    from pathcorr.texttables import table_format

    with table_format(fmt):
        print(point_table(result) if fmt == "csv" else run_text(result))


def run_line(args: argparse.Namespace) -> int:
    """``pathcorr run --line``: one work object down a simulated line, each station's tables."""
    from pathcorr.line.loader import load_line
    from pathcorr.simulation.line_job import LineJob
    from pathcorr.simulation.line_report import line_text

    if args.cell or args.json or args.motion != "flyby":
        print("pathcorr: run --line takes the cell from the line file and writes no JSON "
              "(--cell, --json, --motion are for a single cell)", file=sys.stderr)
        return 1
    line = load_line(None if args.line == "default" else args.line)
    job = LineJob(line, seed=args.seed)
    print(line_text(job, job.run()))
    print("\nnot archived: run --line archives nothing (serve --line archives a line; docs/lines.md)")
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


def serve(args: argparse.Namespace) -> int:
    import logging

    from pathcorr.cell.loader import load_cell
    from pathcorr.correction.station import Station
    from pathcorr.interface.server import run_server
    from pathcorr.simulation.located_sensor import LocatingSensor

    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if getattr(args, "line", None) is not None:
        return serve_line(args)
    cell = load_cell(args.cell)
    iface = cell.interface
    device = args.serial or (iface.serial_device if iface.transport == "serial" else "")
    recorder, archive = None, _archive_path(args, cell)
    if archive is not None:
        from datetime import timedelta
        from pathlib import Path

        from pathcorr.archive import open_archive
        from pathcorr.archive.recorder import StationArchive

        days = iface.prune_profiles_after_days
        recorder = StationArchive(open_archive(archive, mode="a"), cell,
                                  Path(cell.source).read_text(encoding="utf-8"),
                                  prune_after=timedelta(days=days) if days > 0 else None)
        print(f"pathcorr serve: archiving trainings and runs in {archive}", flush=True)
    station = Station(cell, LocatingSensor(cell, args.seed), on_run=recorder and recorder.record,
                      first_run_id=recorder.next_run_id if recorder else 1,
                      archived_run=recorder and recorder.find_run)
    return run_server(station, iface, args.host or iface.host, iface.port if args.port is None else args.port,
                      device, announce=lambda line: print(f"pathcorr serve: listening on {line}", flush=True))


def robot_sim(args: argparse.Namespace) -> int:
    import json

    from pathcorr.cell.loader import load_cell
    from pathcorr.interface.client import Client, SerialLink, TcpLink
    from pathcorr.simulation.robot_sim import application_robot, measurement_robot, report_json, report_text
    from pathcorr.simulation.sensor_source import SimulatedSensor

    if getattr(args, "line", None) is not None:
        return robot_sim_line(args)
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
            report = measurement_robot(client, cell, args.workobject or "WO-0001", wait=args.wait or 60.0,
                                       located=args.located)
        else:
            truth = SimulatedSensor(cell, args.seed).truth
            report = application_robot(client, cell, args.robot, truth, args.workobject, wait=args.wait)
    print(report_text(report))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(report_json(report), fh, indent=1)
        print(f"\nwrote {args.json}")
    return 0


def serve_line(args: argparse.Namespace) -> int:
    """``pathcorr serve --line``: one server for the robots of every station of a line."""
    from pathcorr.correction.station import Station
    from pathcorr.interface.line_server import run_line_server
    from pathcorr.line.loader import load_line
    from pathcorr.simulation.line_world import LineSensor

    if args.cell:
        print("pathcorr: serve --line takes the cell from the line file (--cell is for a single cell)",
              file=sys.stderr)
        return 1
    line = load_line(None if args.line == "default" else args.line)
    iface = line.cell.interface
    device = args.serial or (iface.serial_device if iface.transport == "serial" else "")
    recorder, archive = None, _archive_path(args, line.cell)
    if archive is not None:
        from datetime import timedelta
        from pathlib import Path

        from pathcorr.archive import open_archive
        from pathcorr.archive.line_recorder import LineArchive
        from pathcorr.archive.recorder import StationArchive
        from pathcorr.line.loader import default_line_path

        days = iface.prune_profiles_after_days
        cell_archive = StationArchive(open_archive(archive, mode="a"), line.cell,
                                      Path(line.cell.source).read_text(encoding="utf-8"),
                                      prune_after=timedelta(days=days) if days > 0 else None)
        source = default_line_path() if args.line == "default" else Path(args.line)
        recorder = LineArchive(cell_archive, line, source.read_text(encoding="utf-8"))
        print(f"pathcorr serve: archiving trainings, runs and station visits in {archive}", flush=True)
    station = Station(line.cell, LineSensor(line, args.seed), on_run=recorder and recorder.record,
                      first_run_id=recorder.next_run_id if recorder else 1,
                      archived_run=recorder and recorder.station.find_run)
    port = iface.port if args.port is None else args.port
    return run_line_server(line, station, args.host or iface.host, port, device, recorder=recorder,
                           announce=lambda text: print(f"pathcorr serve: listening on {text}", flush=True))


def robot_sim_line(args: argparse.Namespace) -> int:
    """``pathcorr robot-sim --line``: a robot of one station of a line, work object by work object."""
    import json

    from pathcorr.errors import CellError
    from pathcorr.interface.client import Client, SerialLink, TcpLink
    from pathcorr.line.loader import load_line
    from pathcorr.simulation.line_robot_sim import (
        line_report_json,
        line_report_text,
        measurement_robot,
        station_robot,
    )
    from pathcorr.simulation.line_world import LineWorld

    line = load_line(None if args.line == "default" else args.line)
    cell = line.cell
    station = line.station(args.station) if args.station else line.stations[0]
    robots = (cell.sensor.robot,) * station.measures + line.station_robots(station)
    if args.robot not in robots:
        raise CellError(f"station {station.name!r}: no robot {args.robot!r}; valid: {', '.join(robots)}")
    if args.json:
        from pathcorr.places import check_file

        check_file(args.json, "--json")
    workobjects = [w for w in (args.workobject or "WO-0001").split(",") if w]
    iface = cell.interface
    link = (SerialLink(args.serial, iface.baudrate) if args.serial else
            TcpLink(args.host or iface.host, iface.port if args.port is None else args.port))
    wait = args.wait or 120.0
    with Client(link) as client:
        if args.robot == cell.sensor.robot:
            report = measurement_robot(client, line, workobjects, wait)
        else:
            report = station_robot(client, line, station, args.robot, LineWorld(line, args.seed), workobjects,
                                   wait)
    print(line_report_text(report))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(line_report_json(report), fh, indent=1)
        print(f"\nwrote {args.json}")
    return 0


def plan_refind(args: argparse.Namespace) -> int:
    """``pathcorr plan refind``: a station's re-finds planned on one simulated measurement."""
    from pathcorr.errors import PlanningError
    from pathcorr.line.loader import load_line
    from pathcorr.simulation.line_job import LineJob
    from planner.points.refind import plan_station, refind_report

    line = load_line(args.line)
    station = line.station(args.station)
    if station.measures:
        raise PlanningError(f"station {station.name!r} is the measurement station: it needs no re-finds; "
                            f"downstream: {', '.join(s.name for s in line.downstream)}")
    if args.count < 1:
        raise PlanningError(f"--count must be >= 1, got {args.count}")
    job = LineJob(line, seed=args.seed)
    run = job.run(full=False)
    shape = next(s for s in run.stations if s.station == station.name).estimate.shape
    print(refind_report(line, station, plan_station(line, station, shape, job.plan, args.count), job.plan))
    return 0


def plan_points(args: argparse.Namespace) -> int:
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


def study(args: argparse.Namespace) -> int:
    from studies import study_main

    main = study_main(args.name)
    argv = (["--quick"] if args.quick else []) + (["--out", args.out] if args.out else []) \
        + ([] if args.seed is None else ["--seed", str(args.seed)])
    return main(argv)
