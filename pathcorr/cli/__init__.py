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

import os
import sys

from pathcorr.cli.archive_commands import RUNS_FAILED
from pathcorr.cli.commands import DEFAULT_ARCHIVE_DIR
from pathcorr.cli.parser import build_parser
from pathcorr.errors import PathcorrError

__all__ = ["DEFAULT_ARCHIVE_DIR", "RUNS_FAILED", "main"]


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pathcorr`` console script; returns the exit code."""
    args = build_parser().parse_args(argv)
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
