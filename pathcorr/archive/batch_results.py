"""Results of many runs written as one node: a batch recomputation's results at batch cost.

A recomputation (:mod:`pathcorr.recompute`) makes one result per run, each of ~20 small
arrays. Written one node per run (``runs/<run id>/results/<name>``) that is ~40 files and a
claim and completion per run; here the results of a batch of runs that have the same array
shapes are ONE write-once node ``recomputations/<name>/<first run id>`` (docs/archive.md):

* each array of the runs' results stacked along a new first axis, the run axis (B, ...), in
  the order of the attribute ``runs``;
* attribute ``runs``: the run ids (B,); ``results``: each run's result attributes (B,).

A run's result is its slice: :func:`split` gives exactly the :class:`Node` that
:func:`pathcorr.archive.records.add_result` would have stored for it (arrays bit for bit, the
same attributes), so reading, comparing and reporting see no difference. The node is
written like every other (claim, arrays, completion record; a killed writer leaves it
incomplete, never read as data; ``*.partial`` files swept by the store), so all its runs'
results become visible at once. A run's result lives in at most one node of a name:
:func:`locate` finds the node holding a run (an index of run ids per node, read from the
group documents alone and kept per process: complete nodes never change), and a writer
leaves the runs it finds there out (:func:`pathcorr.recompute.worker.write_batch` compares them).
"""

from __future__ import annotations

import threading
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from pathcorr.errors import ArchiveError

from .nodes import COMPLETE, INCOMPLETE, Head, Node, check_name
from .store import ArchiveStore

RECOMPUTATIONS = "recomputations"
"""Top-level group of the batch results: ``recomputations/<result name>/<first run id>``."""
RUNS_ATTR, RESULTS_ATTR = "runs", "results"
"""A batch node's attributes: its run ids and each run's result attributes."""

_INDEX: dict[tuple[str, str], dict[str, tuple[str, ...]]] = {}
"""(archive url, result name) -> complete batch node name -> its run ids (complete nodes never change)."""
_LOCK = threading.Lock()


def group(name: str) -> str:
    """The group holding the batch nodes of the result ``name``."""
    return f"{RECOMPUTATIONS}/{check_name(name, 'result name')}"


def batch_node(run_ids: Sequence[str], results: Sequence[Node]) -> Node:
    """The node holding ``results`` (one per run, the same array names, shapes and dtypes)."""
    if not run_ids or len(run_ids) != len(results):
        raise ArchiveError(f"batch results: {len(run_ids)} run ids for {len(results)} results")
    names = set(results[0].arrays)
    for run_id, r in zip(run_ids, results, strict=True):
        if set(r.arrays) != names or any(np.shape(r.arrays[n]) != np.shape(results[0].arrays[n])
                                         or np.asarray(r.arrays[n]).dtype != np.asarray(
                                             results[0].arrays[n]).dtype for n in names):
            raise ArchiveError(f"batch results: run {run_id}'s result has other arrays than run "
                               f"{run_ids[0]}'s; write them in separate batches (shapes())")
    arrays = {n: np.stack([np.asarray(r.arrays[n]) for r in results]) for n in sorted(names)}
    return Node(arrays, {RUNS_ATTR: list(run_ids), RESULTS_ATTR: [dict(r.attrs) for r in results]})


def shapes(result: Node) -> tuple:
    """What runs must share to be stacked in one node: their arrays' names, shapes and dtypes."""
    return tuple(sorted((n, np.shape(a), np.asarray(a).dtype.str) for n, a in result.arrays.items()))


def split(node: Node, path: str = "") -> dict[str, Node]:
    """Each run's result of a batch node read back, keyed by run id (the runs' order)."""
    try:
        run_ids, attrs = list(node.attrs[RUNS_ATTR]), list(node.attrs[RESULTS_ATTR])
        if len(run_ids) != len(attrs) or any(a.shape[:1] != (len(run_ids),) for a in node.arrays.values()):
            raise ValueError(f"{len(run_ids)} runs, {len(attrs)} results, arrays of "
                             f"{sorted({a.shape[:1] for a in node.arrays.values()})} along the run axis")
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ArchiveError(f"{path or 'batch results'}: not a batch of results ({exc})") from exc
    return {r: Node({n: a[k] for n, a in node.arrays.items()}, attrs[k]) for k, r in enumerate(run_ids)}


def _runs_of(head: Head) -> tuple[str, ...] | None:
    runs = head.attrs.get(RUNS_ATTR)
    return tuple(runs) if isinstance(runs, list) and all(isinstance(r, str) for r in runs) else None


def heads(archive: ArchiveStore, name: str) -> dict[str, tuple[Head | None, tuple[str, ...] | None]]:
    """The batch nodes of the result ``name``: node name -> (head, run ids); the head is None
    for a complete node known from the index (only what is new is read), and the run ids are
    None where the group document does not say them (damaged)."""
    key, parent = (archive.url, name), group(name)
    entries = archive.entries(parent)
    with _LOCK:
        known = dict(_INDEX.get(key, {}))
    out: dict[str, tuple[Head | None, tuple[str, ...] | None]] = {
        e: (None, known[e]) for e in entries if e in known}
    new = [e for e in entries if e not in known]
    if new:
        for node_name, head in zip(new, archive.heads_of(parent, new), strict=True):
            head = head or Head(f"{parent}/{node_name}", INCOMPLETE, {}, problem="its writer did not finish")
            runs = _runs_of(head)
            out[node_name] = (head, runs)
            if head.status == COMPLETE and runs is not None:
                known[head.name] = runs
        with _LOCK:
            _INDEX[key] = known
    return dict(sorted(out.items()))


def locate(archive: ArchiveStore, name: str, run_ids: Iterable[str]) -> dict[str, Head | str]:
    """The node of the result ``name`` holding each of ``run_ids`` that has one: its path (a
    complete node) or its head (incomplete or damaged: it cannot be read as data). Runs in
    none are left out. A damaged node that does not say its runs is returned for every run."""
    wanted, out = set(run_ids), {}
    for node_name, (head, runs) in heads(archive, name).items():
        path = f"{group(name)}/{node_name}"
        for r in (wanted if runs is None else wanted.intersection(runs)):
            out[r] = path if head is None or head.status == COMPLETE else head
    return out


def read_results(archive: ArchiveStore, name: str, paths: Iterable[str]) -> dict[str, Node]:
    """Every run's result in the complete batch nodes at ``paths``, keyed by run id."""
    out: dict[str, Node] = {}
    paths = sorted(set(paths))
    for path, node in zip(paths, archive.read_nodes(paths), strict=True):
        out |= split(node, path)
    return out


def results_of(archive: ArchiveStore, run_id: str) -> dict[str, Node]:
    """The batch results of the run ``run_id``, keyed by result name (what ``read_run`` adds
    to the run's own ``results/``). Results whose writer did not finish are left out; a
    damaged one raises :class:`ArchiveError` naming its node."""
    out = {}
    for name in archive.entries(RECOMPUTATIONS):
        where = locate(archive, name, [run_id]).get(run_id)
        if where is None or (isinstance(where, Head) and where.status == INCOMPLETE):
            continue
        if isinstance(where, Head):
            raise ArchiveError(f"{archive.label}: {where.path} (the result {name} of run {run_id}) is "
                               f"damaged: {where.problem}")
        out[name] = read_results(archive, name, [where])[run_id]
    return out


def write_results(archive: ArchiveStore, name: str, results: Mapping[str, Node]) -> tuple[str, ...]:
    """Write the results of runs (run id -> result) under ``name``: one node per group of runs
    of equal :func:`shapes`, named after its first run; the paths written. The caller leaves
    out the runs that have a result of this name (:func:`locate`); a node name taken raises
    :class:`pathcorr.archive.nodes.NodeExists`."""
    groups: dict[tuple, list[str]] = {}
    for run_id, result in results.items():
        groups.setdefault(shapes(result), []).append(check_name(run_id, "run id"))
    written = []
    for run_ids in groups.values():
        path = f"{group(name)}/{run_ids[0]}"
        archive.write_node(path, batch_node(run_ids, [results[r] for r in run_ids]))
        written.append(path)
    with _LOCK:  # the index learns of them without reading them back
        index = _INDEX.setdefault((archive.url, name), {})
        for run_ids, path in zip(groups.values(), written, strict=True):
            index[path.rsplit("/", 1)[1]] = tuple(run_ids)
    return tuple(written)
