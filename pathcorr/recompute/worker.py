"""What runs on a dask worker in a batch recomputation: the archive I/O and the two stages.

The client (:mod:`pathcorr.recompute.batch`) sends each batch of runs through two stages,
module-level functions that dask sends to the workers by reference, with a small
:class:`Job` (the archive, the training, the settings, where to write):

1. :func:`compute_batch`: read the batch's features, robot offsets and archived outcomes
   (:data:`RUN_ARRAYS`, :data:`OLD_ARRAYS`; never the profiles; one concurrent read per
   batch, :func:`read_each`), recompute each run (:func:`pathcorr.recompute.core.recompute_run`).
   The result stays on the worker; :func:`view_batch` gives the client only each run's
   error, previous run and the tables of the ``last_good`` programs;
2. :func:`write_batch`, on the worker that holds the batch, with the rows the client held:
   compare every run with the archived one and write its new results beside the originals,
   never over them: the result ``recomputed.<label>`` of the runs, the batch in one node
   (:func:`write_in_place`, :mod:`pathcorr.archive.batch_results`), or a run of another
   archive (``out``).

A worker keeps what depends only on (archive, cell, training, settings) -- the opened
archives, the parsed cell, the noise characterisation, the planner's plan (every QP size
compiled up front, :func:`pathcorr.recompute.core.plan_for`), the :class:`Context`
(:func:`worker_context`) -- in caches of its own thread (:func:`_cached`, at most
:data:`CACHED` per kind), so a long-lived worker builds them once. Two workers never share
one: the caches are thread-local, and the planner's compiled QPs are not thread-safe.

A run that fails (a corrupt chunk, a missing training, a different result under its name) is
reported in its :class:`RunLine`, naming the run and the array; the other runs of the batch
go on. A run whose result is there already and identical (:mod:`pathcorr.recompute.rerun`:
a task dask retried after losing a worker, a rerun) is done, noted :data:`IDENTICAL`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from pathcorr.archive import (
    ArchiveStore,
    CellRecord,
    RunRecord,
    add_result,
    open_archive,
    read_cell,
    read_training,
    write_run,
)
from pathcorr.archive.batch_results import RECOMPUTATIONS, locate, read_results, write_results
from pathcorr.archive.nodes import COMPLETE, NodeExists
from pathcorr.archive.records import record_nodes
from pathcorr.archive.results import OUTCOME_ARRAYS, PIPELINE, PREVIOUS_RUN, outcome_result
from pathcorr.archive.store import Node
from pathcorr.cell.loader import parse_cell_text
from pathcorr.cell.model import Cell
from pathcorr.correction.pipeline import Features
from pathcorr.correction.point_noise import cell_feature_noise
from pathcorr.errors import ArchiveError, CellError, PathcorrError
from pathcorr.recompute.core import (
    Context,
    PartSummary,
    PointStats,
    Recomputed,
    RecomputeSettings,
    build_context,
    changes,
    plan_for,
    recompute_run,
    summarise,
)
from pathcorr.recompute.rerun import archived_difference, node_difference
from planner.table import CorrectionTable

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
        return parse_cell_text(rec.text, rec.source)
    except CellError as exc:
        raise CellError(f"archived cell {rec.name!r}: {exc}") from exc


def _cell(url: str, cell_id: str) -> tuple[tuple[str, str], Cell]:
    """The archived cell and its key (text hash, source): what depends on the cell alone is
    shared by every archive holding the same cell file."""
    rec = _cached("cell record", (url, cell_id), lambda: read_cell(_archive(url), cell_id))
    key = (rec.sha256, rec.source)
    return key, _cached("cell", key, lambda: _parse(rec))


def worker_context(url: str, cell_id: str, training_id: str, backend: str) -> Context:
    def build() -> Context:
        key, cell = _cell(url, cell_id)
        training = read_training(_archive(url), training_id)
        noise = _cached("noise", key, lambda: cell_feature_noise(cell))
        plan = _cached("plan", (*key, backend), lambda: plan_for(cell, backend))
        return build_context(cell, training_id, training.trainings, training.point_names, noise, plan)

    return _cached("context", (url, cell_id, training_id, backend), build)


# ---------------------------------------------------------------------------- the two stages
def read_each(archive: ArchiveStore, paths: list[str], names: Iterable[str] | None = None,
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
    new = recompute_run(worker_context(*key), job.settings.estimation, features, a["robot_offset"])
    return _Done(run_id, node=node, old=old, key=key, new=new)


def compute_batch(job: Job, run_ids: tuple[str, ...]) -> tuple[tuple[_Done, ...], Timings]:
    """Stage 1 of a batch: read and recompute its runs (a failure fails its run only)."""
    start, cpu = time.perf_counter(), time.process_time()
    archive = _archive(job.archive)
    nodes = read_each(archive, [f"runs/{r}" for r in run_ids], names=RUN_ARRAYS + (
        COPIED_ARRAYS if job.out else ()))
    olds = read_each(archive, [f"runs/{r}/results/{PIPELINE}" for r in run_ids],
                      skip=tuple(a for a in OUTCOME_ARRAYS if a not in OLD_ARRAYS))
    read = time.perf_counter() - start
    done = []
    for run_id, node, old in zip(run_ids, nodes, olds, strict=True):
        try:
            done.append(_recompute_one(job, run_id, node, old))
        except PathcorrError as exc:
            done.append(_Done(run_id, error=str(exc)))
    return tuple(done), Timings(read, time.perf_counter() - start - read, cpu=time.process_time() - cpu)


def view_batch(batch: tuple[tuple[_Done, ...], Timings],
               ) -> tuple[tuple[str, str, str | None, dict, dict], ...]:
    """What the client needs of a computed batch: per run its error, previous run, the
    tables of the programs that hold rows and what their held rows are checked against."""
    out = []
    for d in batch[0]:
        if d.error:
            out.append((d.run_id, d.error, None, {}, {}))
            continue
        ctx = worker_context(*d.key)
        checks = {} if ctx.plan is None else {p.program.name: p.hold_check() for p in ctx.plan.programs
                                              if p.program.name in ctx.held}
        out.append((d.run_id, "", None if d.old is None else d.old.attrs.get(PREVIOUS_RUN),
                    {p: t for p, t in d.new.tables.items() if p in ctx.held}, checks))
    return tuple(out)


IDENTICAL = "already recomputed (identical)"
"""The note of a run whose result was there already, identical (a retried task, a rerun)."""


def _attrs(job: Job, training_id: str) -> dict:
    return {"recompute": {"archive": job.archive, "training_id": training_id, "name": job.name,
                          **job.settings.as_json()}}


def in_place_result(job: Job, training_id: str, new: Recomputed, previous: str | None) -> Node:
    """The result of a run's recomputation beside its original (one run's slice of a batch node)."""
    return outcome_result(new.estimate, new.tables, eq7=new.corrections.eq7, eq8=new.corrections.eq8,
                          previous_run=previous, attrs=_attrs(job, training_id), consistency=new.consistency)


def _archived(archive: ArchiveStore, name: str,
              paths: Iterable[str]) -> dict[str, dict[str, Node] | Exception]:
    """The results archived at ``paths`` (batch nodes: per run; a run's own result node:
    under ""), or why they cannot be read, per path."""
    out: dict[str, dict[str, Node] | Exception] = {}
    for path in sorted(set(paths)):
        try:
            out[path] = (read_results(archive, name, [path]) if path.startswith(RECOMPUTATIONS)
                         else {"": archive.read_node(path)})
        except ArchiveError as exc:
            out[path] = exc
    return out


def write_in_place(job: Job, results: Mapping[str, Node]) -> dict[str, str | PathcorrError]:
    """Write the runs' results (run id -> result) in the archive as batch nodes
    (:mod:`pathcorr.archive.batch_results`): per run "" if written, :data:`IDENTICAL` if its
    result of this name was there already and the same (in a batch node, or in a run's own
    ``results/`` by a version before batch results), else the :class:`ArchiveError` of a
    different result, or of one that cannot be compared (incomplete, damaged)."""
    archive, out = _archive(job.archive, writable=True), {}
    legacy = dict(zip(results, archive.heads_of("runs", [f"{r}/results/{job.name}" for r in results])
                      if results else (), strict=True))
    for attempt in range(2):
        todo = {r: res for r, res in results.items() if r not in out}
        where = locate(archive, job.name, todo)
        where |= {r: h.path if h.status == COMPLETE else h for r, h in legacy.items()
                  if r in todo and h is not None}
        archived = _archived(archive, job.name, [w for w in where.values() if isinstance(w, str)])
        for r, w in where.items():
            path = w if isinstance(w, str) else w.path
            got = archived.get(path) if isinstance(w, str) else ArchiveError(f"{w.status}: {w.problem}")
            old = got.get(r, got.get("")) if isinstance(got, dict) else None
            if old is None:
                why = got if isinstance(got, Exception) else f"run {r} is not in it"
                out[r] = ArchiveError(f"{archive.label}: {path} (the result {job.name} of run {r}) exists "
                                      f"already but cannot be compared with the new result: {why}")
                continue
            diff = node_difference(f"{path} (run {r})", old, todo[r])
            out[r] = IDENTICAL if diff is None else ArchiveError(
                f"{archive.label}: {path} (the result {job.name} of run {r}) exists already with a "
                f"different result ({diff}); results are never overwritten: recompute under other "
                "settings or --out")
        fresh = {r: res for r, res in todo.items() if r not in where}
        try:
            write_results(archive, job.name, fresh)
        except NodeExists:  # another writer (a retried task) wrote some meanwhile: compare those
            if attempt == 0:
                continue
            raise
        except PathcorrError as exc:
            return out | dict.fromkeys(fresh, exc)
        return out | dict.fromkeys(fresh, "")
    return out


def _write(job: Job, d: _Done, new: Recomputed, previous: str | None) -> str:
    """Write the run's recomputation; "" if written, :data:`IDENTICAL` if the same result was
    there already. A different result under the same name is an :class:`ArchiveError`."""
    training_id = d.key[2]
    attrs = {"recompute": {"archive": job.archive, "training_id": training_id, "name": job.name,
                           **job.settings.as_json()}}
    if job.out is None:
        result = outcome_result(new.estimate, new.tables, eq7=new.corrections.eq7, eq8=new.corrections.eq8,
                                previous_run=previous, attrs=attrs, consistency=new.consistency)
        archive, children = _archive(job.archive, writable=True), {}
        path = f"runs/{d.run_id}/results/{job.name}"
        write = lambda: add_result(archive, d.run_id, job.name, result)  # noqa: E731
    else:
        a, at = d.node.arrays, d.node.attrs
        record = RunRecord(
            d.run_id, at["time"], at["workobject_id"], tuple(at["point_names"]), a["T_wobj_tcp"],
            a["trigger_time"], at["motion_time"], None, new.corrections,
            training_id=job.out_ids[training_id], cell_id=job.out_ids[at["cell_id"]],
            settings={**at["settings"], **attrs},
            results={PIPELINE: outcome_result(new.estimate, new.tables, previous_run=previous, attrs=attrs,
                                              consistency=new.consistency)})
        archive, path = _archive(job.out, writable=True), f"runs/{d.run_id}"
        result, children = record_nodes(record)
        write = lambda: write_run(archive, record)  # noqa: E731
    try:
        write()
        return ""
    except NodeExists:
        diff = archived_difference(archive, path, result, children)
    if diff is not None:
        raise ArchiveError(f"{archive.label}: {path} exists already with a different result ({diff}); "
                           "results are never overwritten: recompute under other settings or --out")
    return IDENTICAL


def write_batch(job: Job, batch: tuple[tuple[_Done, ...], Timings],
                holds: Mapping[str, tuple[str | None, dict[str, CorrectionTable], str]],
                ) -> tuple[tuple[RunLine, ...], dict[tuple, PointStats], Timings]:
    """Stage 2 of a batch: put the held tables in, compare with the archived, write.

    ``holds`` per run id: (previous run, final tables of the programs that hold rows, note).
    Returns the run lines, the per-point stats of the batch and its timings.
    """
    start, cpu = time.perf_counter(), time.process_time()
    lines, stats, ready = {}, {}, {}
    for d in batch[0]:
        if d.error:
            lines[d.run_id] = RunLine(d.run_id, d.error)
            continue
        previous, held, note = holds[d.run_id]
        new = replace(d.new, tables={**d.new.tables, **held})
        ready[d.run_id] = (d, new, previous, note)
    if job.out is None:  # the batch's results in one node (pathcorr.archive.batch_results)
        done = write_in_place(job, {r: in_place_result(job, d.key[2], new, previous)
                                    for r, (d, new, previous, _) in ready.items()})
    else:
        done = {}
        for r, (d, new, previous, _) in ready.items():
            try:
                done[r] = _write(job, d, new, previous)
            except PathcorrError as exc:
                done[r] = exc
    for r, (d, new, _, note) in ready.items():
        if isinstance(done[r], PathcorrError):
            lines[r] = RunLine(r, str(done[r]))
            continue
        compared = changes(worker_context(*d.key), d.node.arrays["eq8"], d.old, new)
        for c in compared:
            stats.setdefault((c.part, c.robot, c.names), PointStats(c.part, c.robot, c.names)).add(c)
        lines[r] = RunLine(r, parts=tuple(summarise(c) for c in compared),
                           note="; ".join(n for n in (done[r], note) if n))
    lines = [lines[d.run_id] for d in batch[0]]
    return tuple(lines), stats, batch[1] + Timings(write=time.perf_counter() - start,
                                                   cpu=time.process_time() - cpu)
