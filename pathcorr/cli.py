"""The ``pathcorr`` command line: a thin layer that parses arguments and calls the core.

Subcommands are registered in :data:`COMMANDS`; each takes the parsed arguments and
returns the process exit code. Errors of the project (:class:`PathcorrError`) are printed
as one line and give exit code 1; nothing else is caught.
"""

from __future__ import annotations

import argparse
import sys

from pathcorr.errors import PathcorrError


def _cell_show(args: argparse.Namespace) -> int:
    from pathcorr.cellfile import load_cell
    from pathcorr.report import cell_summary

    print(cell_summary(load_cell(args.path)))
    return 0


def _cell_check(args: argparse.Namespace) -> int:
    from pathcorr.cellfile import load_cell

    cell = load_cell(args.path)
    print(f"{cell.source}: ok ({len(cell.robots)} robots, {len(cell.measurement.points)} correction points)")
    return 0


def _run(args: argparse.Namespace) -> int:
    import json

    from pathcorr.cellfile import load_cell
    from pathcorr.job import run_job
    from pathcorr.runreport import run_json, run_text

    result = run_job(load_cell(args.cell), seed=args.seed, mode=args.motion)
    print(run_text(result))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(run_json(result), fh, indent=1)
        print(f"\nwrote {args.json}")
    if args.archive:
        print(f"\n{_archive_job(result, args.archive)}")
    return 0


def _archive_job(result, path: str) -> str:
    """Archive the job's cell, training and run; the clock is read here, at the edge."""
    from datetime import UTC, datetime
    from pathlib import Path

    from pathcorr.archive import archive_job, open_archive
    from pathcorr.errors import CellError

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


def _mm_deg(values, dofs=None) -> str:
    """A correction or offset (6,) in mm / deg, only ``dofs`` if given, as one compact string."""
    import numpy as np

    from pathcorr.geometry import DOF_NAMES, correction_to_mm_deg

    v = correction_to_mm_deg(values)
    v = [x for x, d in zip(v, DOF_NAMES, strict=True) if dofs is None or d in dofs]
    return " ".join(f"{x:+.3f}" if np.isfinite(x) else "nan" for x in v)


def _summary_cells(summary: dict | None, points: int | None) -> list[str]:
    """The eq. 8 summary of a run listing in mm / deg; dashes where there is none."""
    import numpy as np

    s = summary or {}

    def fmt(key: str, scale) -> str:
        return "-" if s.get(key) is None else f"{scale(s[key]):.3f}"

    mm, deg = (lambda v: v * 1e3), np.degrees
    return [f"{s['corrected']}/{points}" if s else "-", fmt("rms_translation", mm),
            fmt("max_translation", mm), fmt("rms_rotation", deg), fmt("max_rotation", deg)]


def _runs_list(args: argparse.Namespace) -> int:
    from pathcorr.archive import COMPLETE, list_runs, open_archive
    from pathcorr.report import table

    infos = list_runs(open_archive(args.archive))
    if not infos:
        print(f"{args.archive}: no runs")
        return 0
    rows = [[i.run_id, i.time or "-", i.workobject_id or "-", "-" if i.points is None else i.points,
             i.status, *_summary_cells(i.summary, i.points)] for i in infos]
    print(table(["run", "time (UTC)", "work object", "points", "status", "eq. 8 corrected",
                 "RMS [mm]", "max [mm]", "RMS [deg]", "max [deg]"], rows))
    for i in infos:
        if i.status != COMPLETE:
            print(f"{i.run_id}: {i.status}: {i.problem}")
    return 0


def _runs_show(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from pathcorr.archive import open_archive, read_run, read_training
    from pathcorr.errors import ArchiveError
    from pathcorr.report import table

    archive = open_archive(args.archive)
    run = read_run(archive, args.run, profiles=False)
    print(f"run {run.run_id}: {run.time}, work object {run.workobject_id}, {len(run.point_names)} points, "
          f"motion {run.motion_time:.2f} s, training {run.training_id or '-'}, cell {run.cell_id or '-'}")
    print(f"software: {json.dumps(run.software)}; settings: {json.dumps(run.settings)}")
    dofs = [None] * len(run.point_names)
    if run.training_id is not None:
        try:
            dofs = [t.dofs for t in read_training(archive, run.training_id).trainings]
        except ArchiveError as exc:
            print(f"(all DOFs shown: {exc})")
    c = run.corrections
    rows = []
    for i, name in enumerate(run.point_names):
        row = [name, run.trigger_time[i], " ".join(f"{x * 1e3:.1f}" for x in run.T_wobj_tcp[i, :3, 3])]
        if c is not None:
            f = c.features
            s = np.concatenate([f.values[i, :2] * 1e3, np.degrees(f.values[i, 2:])])
            row += ["yes" if f.ok[i] else "no", f.rms[i] * 1e6,
                    " ".join(f"{x:.3f}" if np.isfinite(x) else "nan" for x in s),
                    ",".join(dofs[i] or ["all"]), _mm_deg(c.eq7[i], dofs[i]), _mm_deg(c.eq8[i], dofs[i]),
                    _mm_deg(c.robot_offset[i], dofs[i]), f.reason[i] or "-"]
        rows.append(row)
    headers = ["point", "trigger [s]", "TCP xyz [mm]"]
    if c is not None:
        headers += ["feature", "rms [um]", "s: y z [mm] angle [deg]", "DOFs", "eq. 7 [mm|deg]",
                    "eq. 8 [mm|deg]", "x - x0 [mm|deg]", "reason"]
    print(table(headers, rows))
    for name, result in run.results.items():
        arrays = ", ".join(f"{k} {v.shape}" for k, v in result.arrays.items())
        print(f"result {name}: {arrays or 'no arrays'}; attrs {json.dumps(dict(result.attrs))}")
    return 0


def _serve(args: argparse.Namespace) -> int:
    import logging

    from pathcorr.cellfile import load_cell
    from pathcorr.interface.server import run_server
    from pathcorr.simulation.sensor_source import SimulatedSensor
    from pathcorr.station import Station

    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    cell = load_cell(args.cell)
    iface = cell.interface
    device = args.serial or (iface.serial_device if iface.transport == "serial" else "")
    station = Station(cell, SimulatedSensor(cell, args.seed))
    return run_server(station, iface, args.host or iface.host, iface.port if args.port is None else args.port,
                      device, announce=lambda line: print(f"pathcorr serve: listening on {line}", flush=True))


def _robot_sim(args: argparse.Namespace) -> int:
    import json

    from pathcorr.cellfile import load_cell
    from pathcorr.interface.client import Client, SerialLink, TcpLink
    from pathcorr.robotsim import application_robot, measurement_robot, report_json, report_text
    from pathcorr.simulation.sensor_source import SimulatedSensor

    cell = load_cell(args.cell)
    cell.robot(args.robot)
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


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pathcorr", description="Offline path correction for robot cells with a laser stripe sensor."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    cell = sub.add_parser("cell", help="show or check a cell file").add_subparsers(
        dest="action", required=True, metavar="ACTION"
    )
    show = cell.add_parser("show", help="summary of a cell (default: the embedded default cell)")
    show.add_argument("path", nargs="?", default=None)
    show.set_defaults(func=_cell_show)
    check = cell.add_parser("check", help="validate a cell file; exit code 0 if valid, 1 with the errors")
    check.add_argument("path")
    check.set_defaults(func=_cell_check)
    run = sub.add_parser(
        "run", help="train the cell, perform one measurement run on the simulator, report the corrections"
    )
    run.add_argument("--cell", default=None, help="cell file (default: the embedded default cell)")
    run.add_argument("--seed", type=int, default=None, help="random seed (default: the cell's seed)")
    run.add_argument("--motion", choices=("flyby", "stop"), default="flyby",
                     help="measurement motion: fly-by (approximate positioning) or stop-and-go")
    run.add_argument("--json", default=None, metavar="FILE", help="also write the run as JSON")
    run.add_argument("--archive", default=None, metavar="PATH",
                     help="also archive the cell, the training and the run in the zarr archive at PATH "
                          "(a directory or store URL; created if missing). Default: nothing is archived")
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
    serve = sub.add_parser("serve", help="serve the robot interface (TCP, and a serial line if given) "
                                         "for the cell, with the simulator as the sensor")
    serve.add_argument("--cell", default=None, help="cell file (default: the embedded default cell)")
    serve.add_argument("--host", default=None,
                       help="address to listen on (default: the cell's [interface] host)")
    serve.add_argument("--port", type=int, default=None,
                       help="TCP port, 0 = any free one (default: the cell's [interface] port)")
    serve.add_argument("--serial", default=None, metavar="DEVICE",
                       help="also serve this serial device (default: the cell's, if its transport is serial)")
    serve.add_argument("--seed", type=int, default=None, help="simulator seed (default: the cell's seed)")
    serve.set_defaults(func=_serve)
    sim = sub.add_parser("robot-sim", help="run a robot of the cell against a running server: the "
                         "measurement robot trains and measures, an application robot gets its corrections")
    sim.add_argument("--cell", default=None, help="cell file (default: the embedded default cell)")
    sim.add_argument("--robot", required=True, help="robot name of the cell")
    sim.add_argument("--host", default=None, help="server address (default: the cell's [interface] host)")
    sim.add_argument("--port", type=int, default=None, help="server TCP port (default: the cell's)")
    sim.add_argument("--serial", default=None, metavar="DEVICE",
                     help="talk over this serial device instead of TCP")
    sim.add_argument("--seed", type=int, default=None,
                     help="the server's simulator seed, for the truth an application robot is scored against")
    sim.add_argument("--workobject", default="", help="work-object id (measurement robot: WO-0001; "
                                                      "application robot: the latest run)")
    sim.add_argument("--wait", type=float, default=0.0, metavar="S",
                     help="wait up to S s for a finished run (measurement robot: 60 s)")
    sim.add_argument("--json", default=None, metavar="FILE", help="also write the report as JSON")
    sim.set_defaults(func=_robot_sim)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pathcorr`` console script; returns the exit code."""
    args = _build_parser().parse_args(argv)
    try:
        return args.func(args)
    except PathcorrError as exc:
        print(f"pathcorr: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
