"""The archive's commands of the ``pathcorr`` command line: runs (list, show, prune, du),
report, export and recompute; one function per subcommand, the core imported inside each
(as in :mod:`pathcorr.cli.commands`).
"""

from __future__ import annotations

import argparse
import sys


def runs_list(args: argparse.Namespace) -> int:
    from pathcorr.archive import list_runs, open_archive
    from pathcorr.archive.summaries import runs_listing

    print(runs_listing(args.archive, list_runs(open_archive(args.archive))))
    return 0


def runs_prune(args: argparse.Namespace) -> int:
    from datetime import UTC, datetime, timedelta

    from pathcorr.archive import open_archive
    from pathcorr.archive.retention import prune_profiles

    report = prune_profiles(open_archive(args.archive, mode="a"), timedelta(days=args.profiles_older_than),
                            datetime.now(UTC))
    print(f"{args.archive}: profiles pruned from {len(report.pruned)} runs "
          f"({report.bytes_freed / 1e6:.1f} MB); {report.without} older runs had none, "
          f"{report.kept} newer kept theirs")
    for run_id, why in report.passed_over:
        print(f"{run_id}: passed over: {why}")
    return 0


def runs_du(args: argparse.Namespace) -> int:
    from pathcorr.archive import open_archive
    from pathcorr.archive.retention import disk_usage
    from pathcorr.archive.summaries import usage_text

    print(usage_text(args.archive, disk_usage(open_archive(args.archive))))
    return 0


def runs_show(args: argparse.Namespace) -> int:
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
    outcomes = _archived_outcomes(archive, run)
    if outcomes:
        print("\n".join(outcomes))
    return 0


def _archived_outcomes(archive, run) -> list[str]:
    """What each robot got from an archived run's production tables (:mod:`planner.outcome`),
    judged with the archived cell's tolerances and rules."""
    from pathcorr.archive import read_cell
    from pathcorr.archive.results import PIPELINE, read_tables
    from pathcorr.cell.loader import parse_cell_text
    from pathcorr.errors import ArchiveError, CellError
    from planner.outcome import outcome_lines, run_outcomes

    if PIPELINE not in run.results or run.cell_id is None:
        return []
    try:
        rec = read_cell(archive, run.cell_id)
        cell = parse_cell_text(rec.text, rec.source)
        tables = read_tables(run.results[PIPELINE])
    except (ArchiveError, CellError) as exc:
        return ["", f"what each robot got: not judged ({exc})"]
    return ["", "what each robot got:",
            *(line for o in run_outcomes(cell, tables) for line in outcome_lines(o))]


def report(args: argparse.Namespace) -> int:
    from pathcorr.archive import open_archive
    from pathcorr.places import check_folder
    from pathcorr.report.files import report_runs, write_trend

    check_folder(args.out, "--out")
    archive = open_archive(args.archive)
    for path in report_runs(archive, args.runs, args.out, latest=not args.trend):
        print(f"wrote {path}")
    if args.trend:
        html, table, out = write_trend(archive, args.out, args.runs or None, args.baseline)
        print(f"wrote {html} and {table}: {out} series out of control")
    return 0


def export(args: argparse.Namespace) -> int:
    from pathcorr.archive import open_archive
    from pathcorr.report.files import export_run

    if args.out:
        from pathcorr.places import check_file

        check_file(args.out, "--out")
    texts = export_run(open_archive(args.archive), args.run, args.robot, args.program, args.format)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write("\n".join(texts.values()))
        print(f"wrote {args.out} ({', '.join(texts)})")
    else:
        print("\n".join(texts.values()), end="")
    return 0


RUNS_FAILED = 3
"""Exit code of ``pathcorr recompute`` when some runs could not be recomputed (1: nothing ran)."""


def recompute(args: argparse.Namespace) -> int:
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
    visits_failed = _recompute_visits(args, settings)
    return RUNS_FAILED if report.failed or visits_failed else 0


def _recompute_visits(args: argparse.Namespace, settings) -> bool:
    """A line archive's station visits recomputed and compared (printed); whether any failed."""
    from pathcorr.archive import open_archive
    from pathcorr.archive.line_records import visit_ids
    from pathcorr.recompute.line import recompute_visits, visits_text

    archive = open_archive(args.archive)
    if not visit_ids(archive):
        return False
    changes = recompute_visits(archive, args.archive, settings, args.training)
    print("\n" + visits_text(changes))
    return any(c.error for c in changes)
