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
    run.set_defaults(func=_run)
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
