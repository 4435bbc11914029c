"""The ``pathcorr`` command line: a thin layer that parses arguments and calls the core.

Subcommands are registered in :data:`COMMANDS`; each takes the parsed arguments and
returns the process exit code. Errors of the project (:class:`PathcorrError`) are printed
as one line and give exit code 1; nothing else is caught.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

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
    for register in COMMANDS:
        register(sub)
    return parser


COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = []
"""Registration functions of the further subcommands (run, serve, recompute, study, ...)."""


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
