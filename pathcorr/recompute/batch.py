"""Batch recomputation of an archive's runs on dask: the client.

:func:`recompute` selects the runs (time order: :func:`_select`; complete runs only unless
named), copies the cells and trainings they need when writing into another archive
(:func:`_prepare_out`), then drives two dask stages per batch of :data:`BATCH` runs (a task
per batch, not per run), at most a few batches per worker at a time:

1. :func:`pathcorr.recompute.worker.compute_batch` reads and recomputes the batch on a
   worker; the result stays there and the client fetches only the tables of ``last_good``
   programs (:func:`pathcorr.recompute.worker.view_batch`);
2. the client holds rows by the ``last_good`` rule in time order (:func:`batch_holds`), then
   :func:`pathcorr.recompute.worker.write_batch` on the worker that holds the batch
   compares and writes.

What runs on the workers, their caches and the archive I/O are in
:mod:`pathcorr.recompute.worker`; :func:`dask_client` gives a client of a local cluster or
of a running scheduler. A run that fails is reported in its :class:`RunLine` of the
:class:`RecomputeReport`; the other runs go on. Results are the same whatever the number
of workers: each run is computed from its own data alone and the holds are applied in the
archive's order.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any

from pathcorr.archive import (
    COMPLETE,
    INCOMPLETE,
    ArchiveStore,
    list_runs,
    open_archive,
    read_cell,
    read_training,
    write_cell,
    write_training,
)
from pathcorr.archive.records import record_nodes
from pathcorr.archive.results import PIPELINE, read_tables
from pathcorr.archive.store import check_name
from pathcorr.errors import ArchiveError, PathcorrError
from pathcorr.recompute import WAIT
from pathcorr.recompute.core import PointStats, RecomputeSettings, hold, result_name
from pathcorr.recompute.rerun import find_same
from pathcorr.recompute.worker import IDENTICAL, Job, RunLine, Timings, compute_batch, view_batch, write_batch
from planner.table import CorrectionTable

BATCH = 8
"""Runs per task (fixed: the report's sums then add up in the same order whatever the workers)."""


@dataclass(frozen=True)
class RecomputeReport:
    """A recomputation: where it wrote (results ``name`` in ``archive``, or runs of ``out``),
    one :class:`RunLine` per selected run in time order, the per-point stats per part, runs
    left out (``skipped``, with why), worker seconds and wall seconds."""

    archive: str
    name: str
    out: str | None
    lines: tuple[RunLine, ...]
    stats: tuple[PointStats, ...]
    skipped: tuple[str, ...]
    timings: Timings
    wall: float

    @property
    def failed(self) -> tuple[RunLine, ...]:
        """The runs that could not be recomputed or written."""
        return tuple(line for line in self.lines if line.error)

    @property
    def identical(self) -> tuple[RunLine, ...]:
        """The runs whose result was there already, identical (done: a retried task, a rerun)."""
        return tuple(line for line in self.lines if not line.error and line.note.startswith(IDENTICAL))


def _select(archive: ArchiveStore, run_ids: Iterable[str] | None
            ) -> tuple[list[str], list[str], list[RunLine], list[str]]:
    """The selected runs in time order; of those the ones to recompute and the ones failed
    already (damaged, or incomplete when named); notes on incomplete runs left out."""
    infos = list_runs(archive)
    known = {i.run_id for i in infos}
    wanted = None if run_ids is None else set(run_ids)
    if wanted is not None and wanted - known:
        raise ArchiveError(f"{archive.label}: no run {', '.join(sorted(wanted - known))}; "
                           f"{len(known)} runs (see 'runs list')")
    selected, order, failed, skipped = [], [], [], []
    for i in infos:
        if wanted is not None and i.run_id not in wanted:
            continue
        if i.status == INCOMPLETE and wanted is None:
            skipped.append(f"{i.run_id}: incomplete ({i.problem}); not part of the archive")
            continue
        selected.append(i.run_id)
        if i.status == COMPLETE:
            order.append(i.run_id)
        else:
            failed.append(RunLine(i.run_id, f"{archive.label}: runs/{i.run_id} is {i.status}: {i.problem}"))
    return selected, order, failed, skipped


def wait_for_workers(client: Any, wait: float = WAIT, say: Callable[[str], None] | None = None) -> int:
    """The number of workers of ``client``'s scheduler; if there are none, says so (``say``)
    and waits up to ``wait`` s for one. Raises :class:`PathcorrError` when none came: a
    scheduler without workers would otherwise hold the tasks for ever."""
    workers = len(client.scheduler_info(n_workers=-1)["workers"])
    if workers:
        return workers
    address = client.scheduler.address
    if say is not None:
        say(f"waiting up to {wait:g} s for a dask worker to join the scheduler {address} (--wait)")
    try:
        client.wait_for_workers(1, timeout=wait)
    except TimeoutError as exc:
        raise PathcorrError(f"no dask worker joined the scheduler {address} within {wait:g} s (--wait); "
                            f"nothing was recomputed. Start one there ('dask worker {address} --nworkers 2 "
                            "--host 127.0.0.1') or use a local cluster (--workers N)") from exc
    return max(1, len(client.scheduler_info(n_workers=-1)["workers"]))


def _prepare_out(archive: ArchiveStore, out: str, order: list[str],
                 training_id: str | None) -> dict[str, str]:
    """Copy the cells and trainings the runs need into ``out``; source id -> id in ``out``."""
    target = open_archive(out, mode="a")
    heads = {h.name: h.attrs for h in archive.heads("runs")}
    trainings = {training_id} if training_id else {heads[r].get("training_id") for r in order}
    records = {t: read_training(archive, t) for t in sorted(trainings - {None})}
    cells = {heads[r].get("cell_id") for r in order} | {rec.cell_id for rec in records.values()}
    ids = {c: write_cell(target, read_cell(archive, c)) for c in sorted(cells - {None})}
    for t, rec in records.items():
        copy = replace(rec, cell_id=ids.get(rec.cell_id))
        ids[t] = find_same(target, "trainings", record_nodes(copy)[0]) or write_training(target, copy)
    return ids


def batch_holds(archive: ArchiveStore, views: Iterable[tuple], finals: dict[str, dict[str, CorrectionTable]],
           ) -> dict[str, tuple[str | None, dict[str, CorrectionTable], str]]:
    """The ``last_good`` rows of a batch's runs, in time order; ``finals`` (run id -> final
    held tables) grows by the batch. A previous run not recomputed lends its archived tables."""
    out = {}
    for run_id, error, previous, tables, checks in views:
        if error:
            continue
        held, note = tables, ""
        if previous is not None and tables:
            last = finals.get(previous)
            if last is None:
                try:
                    last = read_tables(archive.read_node(f"runs/{previous}/results/{PIPELINE}"))
                except PathcorrError as exc:
                    last, note = {}, f"no rows held: the previous run's tables are unavailable ({exc})"
            held = {p: hold(t, last.get(p), checks[p]) for p, t in tables.items()}
        finals[run_id] = held
        out[run_id] = (previous, held, note)
    return out


def recompute(archive_url: str, client: Any, *, training_id: str | None = None,
              settings: RecomputeSettings | None = None, out: str | None = None,
              run_ids: Iterable[str] | None = None, batch: int = BATCH,
              progress: Callable[[int, int], None] | None = None, wait: float = WAIT,
              say: Callable[[str], None] | None = None) -> RecomputeReport:
    """Recompute the runs of the archive at ``archive_url`` on the dask ``client``.

    ``training_id``: an archived training for every run (default: each run's own);
    ``settings``: estimation and planning (default :class:`RecomputeSettings`); ``out``:
    write the runs into that archive instead of results :func:`result_name` beside the
    originals; ``run_ids``: only these (default: every complete run). Workers open the
    archives by these URLs. ``progress(done, total)`` is called after each batch (runs).
    ``wait``, ``say``: see :func:`wait_for_workers`. A run whose result is there already,
    identical (a retried task, a rerun), is done, with the note
    :data:`pathcorr.recompute.worker.IDENTICAL`; a different one under the same name fails.
    Raises :class:`ArchiveError` for an unknown run or training, :class:`PathcorrError` if no
    worker comes, or if every worker leaves and none comes back within ``wait`` s
    (:func:`_watch_workers`; what was written is kept); a run that fails is reported in its
    :class:`RunLine`.
    """
    from distributed import as_completed

    start = time.perf_counter()
    settings = settings or RecomputeSettings()
    archive = open_archive(archive_url)
    if training_id is not None:
        path = f"trainings/{check_name(training_id, 'training id')}"
        archive.complete_head(archive.head(path), path)
    selected, order, failed, skipped = _select(archive, run_ids)
    out_ids = _prepare_out(archive, out, order, training_id) if out and order else {}
    job = Job(str(archive_url), training_id, settings, result_name(training_id, settings), out, out_ids)
    batches = [tuple(order[i:i + batch]) for i in range(0, len(order), batch)]
    window = 2 * (wait_for_workers(client, wait, say) if batches else 1) + 1  # batches kept on the workers
    lines = {line.run_id: line for line in failed}
    stats: dict[tuple, PointStats] = {}
    finals: dict[str, dict[str, CorrectionTable]] = {}
    computed, views, kinds, flying, queue = {}, {}, {}, {}, as_completed(loop=client.loop)
    count = {"submitted": 0, "kept": 0, "written": 0, "runs": 0}
    timings = Timings()

    def submit() -> None:
        while count["submitted"] < len(batches) and count["kept"] < window:
            i = count["submitted"]
            computed[i] = client.submit(compute_batch, job, batches[i], pure=False)
            view = client.submit(view_batch, computed[i], pure=False)
            kinds[view.key] = ("view", i)
            flying[view.key] = view
            queue.add(view)
            count["submitted"] += 1
            count["kept"] += 1

    submit()
    with _watch_workers(client, wait, say, lambda: [*flying.values(), *computed.values()]) as stalled:
        for fut in queue:
            if stalled.is_set():
                raise PathcorrError(
                    f"every dask worker left the scheduler {client.scheduler.address} and none came back "
                    f"within {wait:g} s (--wait); {count['runs']} of {len(order)} runs were done (what was "
                    "written is kept: a rerun finds it identical and does the rest)")
            flying.pop(fut.key, None)
            kind, i = kinds.pop(fut.key)
            if kind == "view":  # write every batch whose earlier batches are all held
                views[i] = fut.result()
                while count["written"] in views:
                    k = count["written"]
                    holds = batch_holds(archive, views.pop(k), finals)
                    written = client.submit(write_batch, job, computed.pop(k), holds, pure=False)
                    kinds[written.key] = ("write", k)
                    flying[written.key] = written
                    queue.add(written)
                    count["written"] += 1
                continue
            batch_lines, batch_stats, batch_timings = fut.result()
            lines |= {line.run_id: line for line in batch_lines}
            for key, s in batch_stats.items():
                stats.setdefault(key, PointStats(*key)).merge(s)
            timings += batch_timings
            count["runs"] += len(batch_lines)
            count["kept"] -= 1
            if progress is not None:
                progress(count["runs"], len(order))
            submit()
    return RecomputeReport(job.archive, job.name, out, tuple(lines[r] for r in selected),
                           tuple(stats.values()), tuple(skipped), timings, time.perf_counter() - start)


POLL = 1.0
"""Seconds between two looks of :func:`_watch_workers` at the scheduler's workers."""


@contextmanager
def _watch_workers(client: Any, wait: float, say: Callable[[str], None] | None,
                   pending: Callable[[], list]) -> Iterator[threading.Event]:
    """While a recomputation runs: if its scheduler has had no worker for ``wait`` s (every
    one left or was killed), cancel the ``pending()`` futures, so that the loop waiting on
    them wakes, and set the event it yields. ``say`` is told when the last worker is gone."""
    stalled, stop = threading.Event(), threading.Event()

    def watch() -> None:
        since = None
        while not stop.wait(POLL):
            try:
                workers = len(client.scheduler_info(n_workers=-1)["workers"])
            except (OSError, RuntimeError):  # the client is closing: nothing to watch
                return
            if workers:
                since = None
            elif since is None:
                since = time.monotonic()
                if say is not None:
                    say(f"no dask worker left on the scheduler {client.scheduler.address}; waiting up to "
                        f"{wait:g} s for one (--wait)")
            elif time.monotonic() - since > wait:
                stalled.set()
                client.cancel(pending())
                return

    thread = threading.Thread(target=watch, name="pathcorr-recompute-watch", daemon=True)
    thread.start()
    try:
        yield stalled
    finally:
        stop.set()
        thread.join()


@contextmanager
def dask_client(workers: int = 1, scheduler: str | None = None) -> Iterator[Any]:
    """A dask client of the scheduler at ``scheduler`` (``tcp://host:port``), else of a local
    cluster of ``workers`` processes with one thread each (closed on leaving)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise PathcorrError(f"cannot reach the dask scheduler {scheduler} ({exc})") from exc
        with client:
            yield client
        return
    if workers < 1:
        raise PathcorrError(f"workers must be >= 1, got {workers}")
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        yield client
