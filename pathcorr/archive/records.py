"""Typed records of the archive: cells, trainings and runs <-> named arrays and attributes.

Every record is one write-once node of :mod:`pathcorr.archive.store` (``cells/c0001``,
``trainings/t0001``, ``runs/<run id>``; a run's later results in
``runs/<run id>/results/<name>``). This module maps fields to arrays and attributes and back
bit for bit; the layout is documented in docs/archive.md. Times are ISO 8601 UTC strings
passed in by the caller (the core reads no clock).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any

import numpy as np
import zarr

from pathcorr import __version__
from pathcorr.archive.batch_results import results_of
from pathcorr.archive.profiles import PROFILE_ARRAYS, PROFILE_STEP
from pathcorr.archive.profiles import decode as decode_profiles
from pathcorr.archive.profiles import encode as encode_profiles
from pathcorr.archive.store import COMPLETE, INCOMPLETE, ArchiveStore, Node, check_name, jsonable
from pathcorr.cell.model import Cell
from pathcorr.correction.pipeline import Features, PointCorrections, RawRun
from pathcorr.correction.training import PointTraining, TrainingSamples
from pathcorr.errors import ArchiveError
from pathcorr.geometry import dof_indices
from pathcorr.stats import rms

Result = Node
"""A later stage's result for a run (joint estimate, tables sent, ...): named arrays + attrs."""

_MALFORMED = (KeyError, ValueError, IndexError, TypeError)


def software_versions() -> dict[str, str]:
    """Versions of the software writing a record: pathcorr, numpy and zarr."""
    return {"pathcorr": __version__, "numpy": np.__version__, "zarr": zarr.__version__}


def utc_time(time: str | datetime) -> str:
    """An ISO 8601 UTC time (string or aware datetime) in the archive's form ``...Z``."""
    try:
        t = datetime.fromisoformat(time) if isinstance(time, str) else time
    except ValueError:
        t = None
    if not isinstance(t, datetime) or t.utcoffset() != timedelta(0):
        raise ArchiveError(f"time {time!r} must be ISO 8601 in UTC, e.g. 2026-05-01T10:00:00Z")
    return t.replace(tzinfo=None).isoformat() + "Z"


def _shaped(a: Any, shape: tuple[int | None, ...], what: str) -> np.ndarray:
    """``a`` as an array of ``shape`` (None: any length); :class:`ArchiveError` otherwise."""
    a = np.asarray(a)
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape, strict=True)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise ArchiveError(f"{what} has shape {a.shape}; expected {want}")
    return a


def _malformed(archive: ArchiveStore, path: str, exc: Exception) -> ArchiveError:
    return ArchiveError(f"{archive.label}: {path}: the record is malformed ({type(exc).__name__}: {exc})")


@dataclass(frozen=True)
class CellRecord:
    """A cell file as loaded: the cell's name, where it was read from, and its text."""

    name: str
    source: str
    text: str

    @property
    def sha256(self) -> str:
        """SHA-256 (hex) of the text, UTF-8 encoded."""
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()


@dataclass(frozen=True, eq=False)
class TrainingRecord:
    """The trainings of all N correction points of a cell (one training run), with context.

    ``T_wobj_tcp`` (N, 4, 4): each point's nominal pose x0 (work-object frame, m);
    ``profiles`` optionally per point the profiles (n_i, n, 2) [y, z] m of its samples, in
    the order of ``trainings[i].samples``.
    """

    time: str
    cell_id: str | None
    point_names: tuple[str, ...]
    T_wobj_tcp: np.ndarray
    trainings: tuple[PointTraining, ...]
    profiles: tuple[np.ndarray, ...] | None = None
    software: Mapping[str, Any] = field(default_factory=software_versions)
    settings: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", utc_time(self.time))

    @classmethod
    def from_cell(cls, cell: Cell, trainings: Sequence[PointTraining], time: str | datetime,
                  cell_id: str | None, **kwargs: Any) -> TrainingRecord:
        """The record of a cell's trainings: names and x0 from its measurement program."""
        points = cell.measurement.points
        return cls(time, cell_id, tuple(p.name for p in points),
                   np.stack([p.T_wobj_tcp for p in points]), tuple(trainings), **kwargs)


@dataclass(frozen=True, eq=False)
class RunRecord:
    """One measurement run of N correction points as archived.

    ``T_wobj_tcp`` (N, 4, 4) reported sensor-TCP poses at the triggers (nominal wobj frame,
    m); ``trigger_time`` (N,) s; ``motion_time`` s; ``profiles`` (N, n, 2) [y, z] m in the
    sensor frame, or None when not kept; ``corrections`` features, quality, robot offsets
    and eq. 7/8 corrections (None for a raw run); ``results`` later stages' named results;
    ``profile_step`` the resolution (m) the profiles are stored at (scaled integers,
    :mod:`pathcorr.archive.profiles`; None: float64 as they are). Read back, ``profiles`` is
    None also when they were pruned (``profiles_pruned``: when).
    """

    run_id: str
    time: str
    workobject_id: str
    point_names: tuple[str, ...]
    T_wobj_tcp: np.ndarray
    trigger_time: np.ndarray
    motion_time: float
    profiles: np.ndarray | None
    corrections: PointCorrections | None
    training_id: str | None = None
    cell_id: str | None = None
    software: Mapping[str, Any] = field(default_factory=software_versions)
    settings: Mapping[str, Any] = field(default_factory=dict)
    results: Mapping[str, Result] = field(default_factory=dict)
    profile_step: float | None = PROFILE_STEP
    profiles_pruned: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", utc_time(self.time))

    @classmethod
    def from_raw(cls, run_id: str, time: str | datetime, workobject_id: str, cell: Cell, raw: RawRun,
                 corrections: PointCorrections | None, **kwargs: Any) -> RunRecord:
        """The record of a run as a cell reports it (:class:`RawRun`) and its corrections."""
        return cls(run_id, time, workobject_id, tuple(p.name for p in cell.measurement.points),
                   raw.T_wobj_tcp, raw.trigger_time, raw.motion_time, raw.profiles, corrections,
                   **kwargs)

    def raw(self) -> RawRun:
        """The run as a :class:`RawRun` (needs the profiles)."""
        if self.profiles is None:
            raise ArchiveError(f"run {self.run_id!r} was archived without profiles")
        return RawRun(self.profiles, self.T_wobj_tcp, self.trigger_time, self.motion_time)


def correction_summary(eq8: np.ndarray) -> dict[str, Any]:
    """Points with a correction (finite row of ``eq8`` (N, 6)) and the RMS and max of their
    translation (m) and rotation (rad) norms; None for these when no point has one."""
    rows = eq8[np.all(np.isfinite(eq8), axis=1)]
    out: dict[str, Any] = {"corrected": len(rows)}
    for part, norm in (("translation", np.linalg.norm(rows[:, :3], axis=1)),
                       ("rotation", np.linalg.norm(rows[:, 3:], axis=1))):
        out[f"rms_{part}"] = rms(norm) if len(rows) else None
        out[f"max_{part}"] = float(norm.max()) if len(rows) else None
    return out


# ---------------------------------------------------------------------------- cells
def write_cell(archive: ArchiveStore, cell: CellRecord) -> str:
    """Archive a cell file once; its id (``c0001``...). The same text again gives the same id,
    also to writers archiving it at the same time (the store's ``unique`` write).

    One archive holds one cell: a cell of another name is refused.
    """
    for head in archive.heads("cells"):
        if head.status != COMPLETE:
            continue
        if head.attrs.get("name") != cell.name:
            raise ArchiveError(f"{archive.label}: holds cell {head.attrs.get('name')!r}; refusing "
                               f"cell {cell.name!r} (one archive per cell)")
        if head.attrs.get("sha256") == cell.sha256:
            return head.name
    text = np.frombuffer(cell.text.encode("utf-8"), dtype=np.uint8)
    node = Node({"text": text}, {"name": cell.name, "source": cell.source, "sha256": cell.sha256})
    return archive.write_new_node("cells", "c", node, unique="sha256")  # once, even if written concurrently


def read_cell(archive: ArchiveStore, cell_id: str) -> CellRecord:
    """The archived cell ``cell_id``; its text is checked against its SHA-256."""
    path = f"cells/{check_name(cell_id, 'cell id')}"
    node = archive.read_node(path)
    try:
        cell = CellRecord(node.attrs["name"], node.attrs["source"], node.arrays["text"].tobytes().decode())
        sha = node.attrs["sha256"]
    except _MALFORMED as exc:
        raise _malformed(archive, path, exc) from exc
    if cell.sha256 != sha:
        raise ArchiveError(f"{archive.label}: {path}: the cell text does not match its sha256")
    return cell


# ---------------------------------------------------------------------------- trainings
def _training_node(rec: TrainingRecord) -> Node:
    """Per-point trainings padded into arrays over points; DOF axes indexed like DOF_NAMES."""
    ts, n = rec.trainings, len(rec.trainings)
    if len(rec.point_names) != n or n == 0:
        raise ArchiveError(f"training record: {len(rec.point_names)} point names for {n} trainings")
    m = [t.s0.shape[0] for t in ts]
    k = [len(t.dofs) for t in ts]
    ns = [t.samples.offsets.shape[0] for t in ts]
    mx, nx = max(m), max(ns)
    pad = lambda *shape: np.full((n, *shape), np.nan)  # noqa: E731
    a = {"x0": _shaped(rec.T_wobj_tcp, (n, 4, 4), "training record: T_wobj_tcp"),
         "s0": pad(mx), "S": pad(mx, 6), "J": pad(6, mx), "singular_values": pad(min(6, mx)),
         "condition": np.array([t.condition for t in ts]), "rank": np.array([t.rank for t in ts]),
         "null_space": pad(6, 6), "linearity_residual": pad(mx), "steps": pad(6),
         "sample_offsets": pad(nx, 6), "sample_values": pad(nx, mx), "value_sigma": pad(mx)}
    for i, t in enumerate(ts):
        ax, rows = dof_indices(t.dofs), np.arange(m[i])
        a["s0"][i, : m[i]] = t.s0
        a["S"][i][np.ix_(rows, ax)] = t.S
        a["J"][i][np.ix_(ax, rows)] = t.J
        a["singular_values"][i, : len(t.singular_values)] = t.singular_values
        a["null_space"][i][np.ix_(ax, np.arange(k[i] - t.rank))] = t.null_space
        a["linearity_residual"][i, : m[i]] = t.linearity_residual
        a["steps"][i, ax] = t.steps
        a["sample_offsets"][i, : ns[i]] = t.samples.offsets
        a["sample_values"][i, : ns[i], : m[i]] = t.samples.values
        if t.value_sigma is not None:
            a["value_sigma"][i, : m[i]] = t.value_sigma
    if rec.profiles is not None:
        if len(rec.profiles) != n:
            raise ArchiveError(f"training record: profiles for {len(rec.profiles)} of {n} points")
        shape = np.shape(rec.profiles[0])[1:]
        a["profiles"] = pad(nx, *shape)
        for i, p in enumerate(rec.profiles):
            a["profiles"][i, : ns[i]] = _shaped(p, (ns[i], *shape), f"training profiles of point {i}")
    attrs = {"time": rec.time, "cell_id": rec.cell_id, "point_names": list(rec.point_names),
             "dofs": [list(t.dofs) for t in ts], "values": m, "samples": ns,
             "unobservable": [list(t.unobservable) for t in ts],
             "weighted": [t.value_sigma is not None for t in ts],
             "software": jsonable(rec.software, "software"),
             "settings": jsonable(rec.settings, "settings")}
    return Node(a, attrs)


def _training_from_node(node: Node) -> TrainingRecord:
    a, at = node.arrays, node.attrs
    trainings, profiles = [], []
    weighted = at.get("weighted", [False] * len(at["dofs"]))  # format 1 before value_sigma: unweighted
    for i, (dofs, m, ns) in enumerate(zip(at["dofs"], at["values"], at["samples"], strict=True)):
        ax, rows, rank = dof_indices(dofs), np.arange(m), int(a["rank"][i])
        trainings.append(PointTraining(
            dofs=tuple(dofs), s0=a["s0"][i, :m], S=a["S"][i][np.ix_(rows, ax)],
            J=a["J"][i][np.ix_(ax, rows)], singular_values=a["singular_values"][i, : min(m, len(dofs))],
            condition=float(a["condition"][i]), rank=rank,
            null_space=a["null_space"][i][np.ix_(ax, np.arange(len(dofs) - rank))],
            unobservable=tuple(at["unobservable"][i]), linearity_residual=a["linearity_residual"][i, :m],
            steps=a["steps"][i, ax],
            samples=TrainingSamples(a["sample_offsets"][i, :ns], a["sample_values"][i, :ns, :m]),
            value_sigma=a["value_sigma"][i, :m] if weighted[i] else None,
        ))
        if "profiles" in a:
            profiles.append(a["profiles"][i, :ns])
    return TrainingRecord(at["time"], at["cell_id"], tuple(at["point_names"]), a["x0"], tuple(trainings),
                          tuple(profiles) if "profiles" in a else None, at["software"], at["settings"])


def write_training(archive: ArchiveStore, training: TrainingRecord) -> str:
    """Archive a training record under a new id (``t0001``...), even if the same was archived."""
    return archive.write_new_node("trainings", "t", _training_node(training))


def read_training(archive: ArchiveStore, training_id: str) -> TrainingRecord:
    """The archived training ``training_id``."""
    path = f"trainings/{check_name(training_id, 'training id')}"
    node = archive.read_node(path)
    try:
        return _training_from_node(node)
    except _MALFORMED as exc:
        raise _malformed(archive, path, exc) from exc


def training_ids(archive: ArchiveStore) -> tuple[str, ...]:
    """Ids of the complete trainings, oldest first."""
    return tuple(h.name for h in archive.heads("trainings") if h.status == COMPLETE)


# ---------------------------------------------------------------------------- runs
def _run_node(rec: RunRecord) -> tuple[Node, dict[str, Node]]:
    n = len(rec.point_names)
    what = f"run {rec.run_id!r}"
    a = {"T_wobj_tcp": _shaped(rec.T_wobj_tcp, (n, 4, 4), f"{what}: T_wobj_tcp"),
         "trigger_time": _shaped(rec.trigger_time, (n,), f"{what}: trigger_time")}
    attrs: dict[str, Any] = {
        "run_id": rec.run_id, "time": rec.time, "workobject_id": rec.workobject_id,
        "point_names": list(rec.point_names), "motion_time": float(rec.motion_time),
        "training_id": rec.training_id, "cell_id": rec.cell_id,
        "software": jsonable(rec.software, f"{what}: software"),
        "settings": jsonable(rec.settings, f"{what}: settings"),
    }
    if rec.profiles is not None:
        stored, extra = encode_profiles(_shaped(rec.profiles, (n, None, 2), f"{what}: profiles"),
                                        rec.profile_step)
        a |= stored
        attrs |= extra
    c = rec.corrections
    if c is not None:
        f = c.features
        a |= {"features": _shaped(f.values, (n, None), f"{what}: features"),
              "ok": _shaped(f.ok, (n,), f"{what}: ok"), "rms": _shaped(f.rms, (n,), f"{what}: rms"),
              "robot_offset": _shaped(c.robot_offset, (n, 6), f"{what}: robot_offset"),
              "eq7": _shaped(c.eq7, (n, 6), f"{what}: eq7"), "eq8": _shaped(c.eq8, (n, 6), f"{what}: eq8"),
              "R_wobj_train": _shaped(c.R_wobj_train, (n, 3, 3), f"{what}: R_wobj_train")}
        if c.observed is not None:
            a["observed"] = _shaped(c.observed, (n, 6), f"{what}: observed")
        if c.range_ratio is not None:
            a["range_ratio"] = _shaped(c.range_ratio, (n,), f"{what}: range_ratio")
        for name in ("sigma", "angle_sigma"):  # the extractor's predicted errors, when it gave them
            if getattr(f, name) is not None:
                a[f"feature_{name}"] = _shaped(getattr(f, name), (n,), f"{what}: feature_{name}")
        if len(f.reason) != n:
            raise ArchiveError(f"{what}: {len(f.reason)} feature reasons for {n} points")
        attrs |= {"reason": list(f.reason), "summary": correction_summary(c.eq8)}
    results = {f"results/{check_name(k, f'{what}: result name')}": v for k, v in rec.results.items()}
    return Node(a, attrs), results


def _run_from_node(node: Node, results: Mapping[str, Result], pruned: str | None = None) -> RunRecord:
    a, at = node.arrays, node.attrs
    corrections = None
    if "eq8" in a:
        features = Features(a["features"], a["ok"], tuple(at["reason"]), a["rms"], a.get("feature_sigma"),
                            a.get("feature_angle_sigma"))
        corrections = PointCorrections(features, a["robot_offset"], a["eq7"], a["eq8"], a["R_wobj_train"],
                                       a.get("observed"), a.get("range_ratio"))
    return RunRecord(at["run_id"], at["time"], at["workobject_id"], tuple(at["point_names"]),
                     a["T_wobj_tcp"], a["trigger_time"], at["motion_time"], decode_profiles(a, at),
                     corrections, at["training_id"], at["cell_id"], at["software"], at["settings"],
                     dict(results), at.get("profile_step"), pruned)


def _run_path(archive: ArchiveStore, run_id: str, known: bool = True) -> str:
    path = f"runs/{check_name(run_id, 'run id')}"
    if known and archive.head(path) is None:
        ids = [h.name for h in archive.heads("runs")]
        raise ArchiveError(f"{archive.label}: no run {run_id!r}; {len(ids)} runs"
                           + (f" (last by name: {', '.join(ids[-10:])})" if ids else ""))
    return path


def record_nodes(rec: RunRecord | TrainingRecord) -> tuple[Node, dict[str, Node]]:
    """The node a run or training record is written as, and its child nodes (a run's results,
    keyed ``results/<name>``): what comparing with an archived one needs."""
    return _run_node(rec) if isinstance(rec, RunRecord) else (_training_node(rec), {})


def write_run(archive: ArchiveStore, run: RunRecord) -> None:
    """Archive a run with its results; an existing run id is refused (never overwritten).

    The run's training and cell, when named, must be complete in the archive.
    """
    for kind, ref in (("trainings", run.training_id), ("cells", run.cell_id)):
        if ref is not None:
            path = f"{kind}/{check_name(ref, kind[:-1] + ' id')}"
            archive.complete_head(archive.head(path), path)
    node, results = _run_node(run)
    archive.write_node(_run_path(archive, run.run_id, known=False), node, results, loose=PROFILE_ARRAYS)


def _results(archive: ArchiveStore, path: str) -> dict[str, Result]:
    heads = [h for h in archive.heads(f"{path}/results") if h.status != INCOMPLETE]
    nodes = archive.read_nodes([h.path for h in heads])
    own = {h.name: n for h, n in zip(heads, nodes, strict=True)}
    return own | results_of(archive, path.rsplit("/", 1)[1])  # a recomputation's batch results


def read_run(archive: ArchiveStore, run_id: str, profiles: bool = True, results: bool = True) -> RunRecord:
    """The archived run ``run_id``; without profiles and/or results if not wanted.

    Results whose writer did not finish are left out; a damaged one raises.
    """
    path = _run_path(archive, run_id)
    node = archive.read_node(path, skip=() if profiles else PROFILE_ARRAYS)
    try:
        return _run_from_node(node, _results(archive, path) if results else {}, node.pruned)
    except _MALFORMED as exc:
        raise _malformed(archive, path, exc) from exc


def read_runs(archive: ArchiveStore, run_ids: Iterable[str], profiles: bool = False) -> tuple[RunRecord, ...]:
    """Many runs read concurrently (default without profiles; no results), in the given order."""
    paths = [f"runs/{check_name(r, 'run id')}" for r in run_ids]
    nodes = archive.read_nodes(paths, skip=() if profiles else PROFILE_ARRAYS)
    out = []
    for path, node in zip(paths, nodes, strict=True):
        try:
            out.append(_run_from_node(node, {}, node.pruned))
        except _MALFORMED as exc:
            raise _malformed(archive, path, exc) from exc
    return tuple(out)


def read_field(archive: ArchiveStore, name: str, run_ids: Iterable[str]) -> np.ndarray:
    """One array (e.g. ``"eq8"``) of many runs, stacked along a new first axis (R, ...)."""
    run_ids = list(run_ids)
    nodes = archive.read_nodes([f"runs/{check_name(r, 'run id')}" for r in run_ids], names=[name])
    shapes = {n.arrays[name].shape for n in nodes}
    if len(shapes) > 1:
        raise ArchiveError(f"{archive.label}: array {name!r} has different shapes across the runs: "
                           f"{sorted(shapes)}")
    return np.stack([n.arrays[name] for n in nodes]) if nodes else np.empty((0,))


def add_result(archive: ArchiveStore, run_id: str, name: str, result: Result) -> None:
    """Add a named result to a complete run (never replacing one: a new name for a new result)."""
    path = _run_path(archive, run_id)
    archive.complete_head(archive.head(path), path)
    archive.write_node(f"{path}/results/{check_name(name, 'result name')}", result)
