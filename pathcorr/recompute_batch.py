"""Batch recomputation of an archive's runs on dask: the archive I/O, the workers, the client.

:func:`recompute` selects the runs (time order), then runs two dask stages per batch of
:data:`BATCH` runs (a task per batch, not per run):

1. :func:`compute_batch` on a worker: read the batch's features, robot offsets and
   archived outcomes (never the profiles; one concurrent read per batch), recompute each
   run (:func:`pathcorr.recompute.recompute_run`). The result stays on the worker; the
   client fetches only the tables of ``last_good`` programs;
2. the client holds rows by the ``last_good`` rule in time order (:func:`_holds`), then
   :func:`write_batch` on the worker that holds the batch compares every run with the
   archived one and writes its new results beside the originals, never over them: the
   result ``recomputed.<label>`` of the run, or a run of another archive (``out``).

A worker keeps what depends only on (archive, cell, training, settings) -- the parsed
cell, the noise characterisation, the planner's plan (every QP size compiled up front,
:func:`pathcorr.recompute.plan_for`), the :class:`Context` -- in caches of its own thread
(:func:`_cached`), so a long-lived worker builds them once. Two workers never share one
(the planner's compiled QPs are not thread-safe).

A run that fails (a corrupt chunk, a missing training, a write refused) is reported in its
:class:`RunLine`, naming the run and the array; the other runs go on. Results are the same
whatever the number of workers: each run is computed from its own data alone and the
holds are applied in the archive's order.
"""

from __future__ import annotations

import logging
import threading
import time
import tomllib
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pathcorr.archive import (
    COMPLETE,
    INCOMPLETE,
    ArchiveStore,
    CellRecord,
    RunRecord,
    add_result,
    list_runs,
    open_archive,
    read_cell,
    read_training,
    write_cell,
    write_run,
    write_training,
)
from pathcorr.archive.results import OUTCOME_ARRAYS, PIPELINE, PREVIOUS_RUN, outcome_result, read_tables
from pathcorr.archive.store import Node, check_name
from pathcorr.cell import Cell
from pathcorr.cellfile import parse_cell
from pathcorr.errors import ArchiveError, CellError, PathcorrError
from pathcorr.noise import cell_feature_noise
from pathcorr.pipeline import Features
from pathcorr.recompute import (
    Context,
    PartSummary,
    PointStats,
    Recomputed,
    RecomputeSettings,
    build_context,
    changes,
    hold,
    plan_for,
    recompute_run,
    result_name,
    summarise,
)
from planner.table import CorrectionTable

BATCH = 8
"""Runs per task (fixed: the report's sums then add up in the same order whatever the workers)."""
RUN_ARRAYS = ("features", "ok", "rms", "robot_offset", "eq8")
"""What a recomputation reads of an archived run (no profiles)."""
COPIED_ARRAYS = ("T_wobj_tcp", "trigger_time")
"""Also read when the runs are written to another archive."""
OLD_ARRAYS = ("estimate.corrections", "tables.correction")
"""What the comparison reads of a run's archived outcome."""
CACHED = 8
"""Contexts (and cells, plans) a worker keeps per kind."""


@dataclass(frozen=True)
class Job:
    """What every task needs to know (small, sent with each task). ``name`` of the results
    written; ``out_ids`` maps the source's cell and training ids to those in ``out``."""

    archive: str
    training_id: str | None
    settings: RecomputeSettings
    name: str
    out: str | None = None
    out_ids: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Timings:
    """Worker wall seconds spent reading, computing and writing, and the CPU seconds of the
    worker processes meanwhile (summed over tasks: CPU below wall means the cores were busy
    with something else)."""

    read: float = 0.0
    compute: float = 0.0
    write: float = 0.0
    cpu: float = 0.0

    def __add__(self, other: Timings) -> Timings:
        return Timings(self.read + other.read, self.compute + other.compute, self.write + other.write,
                       self.cpu + other.cpu)


@dataclass(frozen=True)
class RunLine:
    """One run of a recomputation: its parts compared, or why it failed (``error``); ``note``
    says what else happened (no previous run to hold rows from)."""

    run_id: str
    error: str = ""
    parts: tuple[PartSummary, ...] = ()
    note: str = ""


# ---------------------------------------------------------------------------- worker caches
_LOCAL = threading.local()


def _cached(kind: str, key: tuple, build: Callable[[], Any]) -> Any:
    """``build()`` once per worker thread and ``key`` (at most :data:`CACHED` per kind)."""
    cache = _LOCAL.__dict__.setdefault(kind, {})
    if key not in cache:
        if len(cache) >= CACHED:
            cache.pop(next(iter(cache)))
        cache[key] = build()
    return cache[key]


def _archive(url: str, writable: bool = False) -> ArchiveStore:
    return _cached("archive", (url, writable), lambda: open_archive(url, mode="a" if writable else "r"))


def _parse(rec: CellRecord) -> Cell:
    """The archived cell as its file was loaded (relative paths from where it was read)."""
    try:
        data = tomllib.loads(rec.text)
    except tomllib.TOMLDecodeError as exc:
        raise CellError(f"archived cell {rec.name!r} ({rec.source}): not valid TOML: {exc}") from exc
    return parse_cell(data, rec.source, base_dir=Path(rec.source).parent)


def _cell(url: str, cell_id: str) -> tuple[tuple[str, str], Cell]:
    """The archived cell and its key (text hash, source): what depends on the cell alone is
    shared by every archive holding the same cell file."""
    rec = _cached("cell record", (url, cell_id), lambda: read_cell(_archive(url), cell_id))
    key = (rec.sha256, rec.source)
    return key, _cached("cell", key, lambda: _parse(rec))


def _context(url: str, cell_id: str, training_id: str, backend: str) -> Context:
    def build() -> Context:
        key, cell = _cell(url, cell_id)
        training = read_training(_archive(url), training_id)
        noise = _cached("noise", key, lambda: cell_feature_noise(cell))
        plan = _cached("plan", (*key, backend), lambda: plan_for(cell, backend))
        return build_context(cell, training_id, training.trainings, training.point_names, noise, plan)

    return _cached("context", (url, cell_id, training_id, backend), build)


# ---------------------------------------------------------------------------- the two stages
def _read_each(archive: ArchiveStore, paths: list[str], names: Iterable[str] | None = None,
               skip: tuple[str, ...] = ()) -> list[Node | PathcorrError | None]:
    """Nodes read concurrently; if that fails, each alone: the node, its error, or None if absent."""
    try:
        return list(archive.read_nodes(paths, names=names, skip=skip))
    except PathcorrError:
        out: list[Node | PathcorrError | None] = []
        for path in paths:
            try:
                out.append(archive.read_node(path, names=names, skip=skip))
            except PathcorrError as exc:
                out.append(None if archive.head(path) is None else exc)
        return out


@dataclass(frozen=True, eq=False)
class _Done:
    """One run after the first stage: what was read and recomputed, or its error."""

    run_id: str
    error: str = ""
    node: Node | None = None
    old: Node | None = None
    key: tuple = ()
    new: Recomputed | None = None


def _recompute_one(job: Job, run_id: str, node: Node | PathcorrError | None,
                   old: Node | PathcorrError | None) -> _Done:
    if not isinstance(node, Node):
        raise node or ArchiveError(f"archive {job.archive}: runs/{run_id} does not exist")
    if isinstance(old, PathcorrError):
        raise old
    a, at = node.arrays, node.attrs
    training_id = job.training_id or at.get("training_id")
    if training_id is None:
        raise ArchiveError(f"archive {job.archive}: run {run_id} names no training; give one (--training)")
    if at.get("cell_id") is None:
        raise ArchiveError(f"archive {job.archive}: run {run_id} names no archived cell")
    key = (job.archive, at["cell_id"], training_id, job.settings.backend)
    features = Features(a["features"], a["ok"], tuple(at["reason"]), a["rms"])
    new = recompute_run(_context(*key), job.settings.estimation, features, a["robot_offset"])
    return _Done(run_id, node=node, old=old, key=key, new=new)


def compute_batch(job: Job, run_ids: tuple[str, ...]) -> tuple[tuple[_Done, ...], Timings]:
    """Stage 1 of a batch: read and recompute its runs (a failure fails its run only)."""
    start, cpu = time.perf_counter(), time.process_time()
    archive = _archive(job.archive)
    nodes = _read_each(archive, [f"runs/{r}" for r in run_ids], names=RUN_ARRAYS + (
        COPIED_ARRAYS if job.out else ()))
    olds = _read_each(archive, [f"runs/{r}/results/{PIPELINE}" for r in run_ids],
                      skip=tuple(a for a in OUTCOME_ARRAYS if a not in OLD_ARRAYS))
    read = time.perf_counter() - start
    done = []
    for run_id, node, old in zip(run_ids, nodes, olds, strict=True):
        try:
            done.append(_recompute_one(job, run_id, node, old))
        except PathcorrError as exc:
            done.append(_Done(run_id, error=str(exc)))
    return tuple(done), Timings(read, time.perf_counter() - start - read, cpu=time.process_time() - cpu)


def _view(batch: tuple[tuple[_Done, ...], Timings]) -> tuple[tuple[str, str, str | None, dict], ...]:
    """What the client needs of a computed batch: per run its error, previous run and the
    tables of the programs that hold rows."""
    out = []
    for d in batch[0]:
        if d.error:
            out.append((d.run_id, d.error, None, {}))
            continue
        held = _context(*d.key).held
        out.append((d.run_id, "", None if d.old is None else d.old.attrs.get(PREVIOUS_RUN),
                    {p: t for p, t in d.new.tables.items() if p in held}))
    return tuple(out)


def _write(job: Job, d: _Done, new: Recomputed, previous: str | None) -> None:
    training_id = d.key[2]
    attrs = {"recompute": {"archive": job.archive, "training_id": training_id, "name": job.name,
                           **job.settings.as_json()}}
    if job.out is None:
        add_result(_archive(job.archive, writable=True), d.run_id, job.name, outcome_result(
            new.estimate, new.tables, eq7=new.corrections.eq7, eq8=new.corrections.eq8,
            previous_run=previous, attrs=attrs))
        return
    a, at = d.node.arrays, d.node.attrs
    write_run(_archive(job.out, writable=True), RunRecord(
        d.run_id, at["time"], at["workobject_id"], tuple(at["point_names"]), a["T_wobj_tcp"],
        a["trigger_time"], at["motion_time"], None, new.corrections,
        training_id=job.out_ids[training_id], cell_id=job.out_ids[at["cell_id"]],
        settings={**at["settings"], **attrs},
        results={PIPELINE: outcome_result(new.estimate, new.tables, previous_run=previous, attrs=attrs)}))


def write_batch(job: Job, batch: tuple[tuple[_Done, ...], Timings],
                holds: Mapping[str, tuple[str | None, dict[str, CorrectionTable], str]],
                ) -> tuple[tuple[RunLine, ...], dict[tuple, PointStats], Timings]:
    """Stage 2 of a batch: put the held tables in, compare with the archived, write.

    ``holds`` per run id: (previous run, final tables of the programs that hold rows, note).
    Returns the run lines, the per-point stats of the batch and its timings.
    """
    start, cpu = time.perf_counter(), time.process_time()
    lines, stats = [], {}
    for d in batch[0]:
        if d.error:
            lines.append(RunLine(d.run_id, d.error))
            continue
        previous, held, note = holds[d.run_id]
        new = replace(d.new, tables={**d.new.tables, **held})
        compared = changes(_context(*d.key), d.node.arrays["eq8"], d.old, new)
        try:
            _write(job, d, new, previous)
        except PathcorrError as exc:
            lines.append(RunLine(d.run_id, str(exc)))
            continue
        for c in compared:
            stats.setdefault((c.part, c.robot, c.names), PointStats(c.part, c.robot, c.names)).add(c)
        lines.append(RunLine(d.run_id, parts=tuple(summarise(c) for c in compared), note=note))
    return tuple(lines), stats, batch[1] + Timings(write=time.perf_counter() - start,
                                                   cpu=time.process_time() - cpu)


# ---------------------------------------------------------------------------- the client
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
        ids[t] = write_training(target, replace(rec, cell_id=ids.get(rec.cell_id)))
    return ids


def _holds(archive: ArchiveStore, views: Iterable[tuple], finals: dict[str, dict[str, CorrectionTable]],
           ) -> dict[str, tuple[str | None, dict[str, CorrectionTable], str]]:
    """The ``last_good`` rows of a batch's runs, in time order; ``finals`` (run id -> final
    held tables) grows by the batch. A previous run not recomputed lends its archived tables."""
    out = {}
    for run_id, error, previous, tables in views:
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
            held = {p: hold(t, last.get(p)) for p, t in tables.items()}
        finals[run_id] = held
        out[run_id] = (previous, held, note)
    return out


def recompute(archive_url: str, client: Any, *, training_id: str | None = None,
              settings: RecomputeSettings | None = None, out: str | None = None,
              run_ids: Iterable[str] | None = None, batch: int = BATCH,
              progress: Callable[[int, int], None] | None = None) -> RecomputeReport:
    """Recompute the runs of the archive at ``archive_url`` on the dask ``client``.

    ``training_id``: an archived training for every run (default: each run's own);
    ``settings``: estimation and planning (default :class:`RecomputeSettings`); ``out``:
    write the runs into that archive instead of results :func:`result_name` beside the
    originals; ``run_ids``: only these (default: every complete run). Workers open the
    archives by these URLs. ``progress(done, total)`` is called after each batch (runs).
    Raises :class:`ArchiveError` for an unknown run or training; a run that fails is
    reported in its :class:`RunLine`.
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
    window = 2 * max(1, len(client.scheduler_info()["workers"])) + 1  # batches kept on the workers
    lines = {line.run_id: line for line in failed}
    stats: dict[tuple, PointStats] = {}
    finals: dict[str, dict[str, CorrectionTable]] = {}
    computed, views, kinds, queue = {}, {}, {}, as_completed(loop=client.loop)
    count = {"submitted": 0, "kept": 0, "written": 0, "runs": 0}
    timings = Timings()

    def submit() -> None:
        while count["submitted"] < len(batches) and count["kept"] < window:
            i = count["submitted"]
            computed[i] = client.submit(compute_batch, job, batches[i], pure=False)
            view = client.submit(_view, computed[i], pure=False)
            kinds[view.key] = ("view", i)
            queue.add(view)
            count["submitted"] += 1
            count["kept"] += 1

    submit()
    for fut in queue:
        kind, i = kinds.pop(fut.key)
        if kind == "view":  # write every batch whose earlier batches are all held
            views[i] = fut.result()
            while count["written"] in views:
                k = count["written"]
                holds = _holds(archive, views.pop(k), finals)
                written = client.submit(write_batch, job, computed.pop(k), holds, pure=False)
                kinds[written.key] = ("write", k)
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
