"""A run's joint estimate and correction tables <-> one archive :data:`Result`, bit for bit.

What the pipeline makes of a run after eq. 8 -- the joint estimate
(:class:`estimation.Estimate`) and one correction table per application program
(:class:`planner.table.CorrectionTable`) -- is archived as ONE result node of the run, so
it becomes visible all at once: ``runs/<run id>/results/pipeline`` for what production made
of the run (:data:`PIPELINE`), ``recomputed.<label>`` for a batch recomputation
(:mod:`pathcorr.recompute.core`), which also holds its new ``eq7`` and ``eq8`` (N, 6). Layout
(docs/archive.md):

* ``estimate.<field>`` arrays: the :data:`ESTIMATE_ARRAYS` of the estimate and its joint
  covariance blocks ``estimate.joint_dd``, ``estimate.joint_dT``, ``estimate.joint_d_next``
  (N, 6, 6); attribute ``estimate``: ``iterations``, ``converged``, ``solve_time``;
* ``tables.<field>`` arrays: the rows of all tables concatenated in program order
  (:data:`ROW_ARRAYS`); attribute ``tables``: per table its ``program``, ``robot``,
  ``frame``, ``vendor``, ``solve_time``, ``poses`` (whether ``T_frame_tcp`` is set) and per
  row ``names``, ``index``, ``status``, ``limit`` (strings live in the attributes);
* attribute ``previous_run``: the run whose tables were the ``on_reject_last`` of this
  run's (``None``: none), so that a recomputation holds rows exactly as production did;
* attribute ``consistency``: whether the run's residuals fit the noise model, with the
  scale, p-value and per feature kind (:mod:`estimation.consistency`; ``None``: unchecked).

The estimate's problem is the run's input, not a result: :func:`read_outcome` takes it
(rebuild it with :func:`pathcorr.correction.pipeline.estimation_problem`); its chain is rebuilt from it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from estimation import Estimate, EstimationProblem
from estimation.consistency import Consistency
from estimation.marginals import JointBlocks
from estimation.prior import build_chain
from pathcorr.archive.records import Result, software_versions
from pathcorr.archive.store import jsonable
from pathcorr.errors import ArchiveError
from planner.table import CorrectionRow, CorrectionTable

PIPELINE = "pipeline"
"""Name of the result holding what production made of a run (estimate and tables)."""
RECOMPUTED = "recomputed."
"""Prefix of the result names of recomputations: ``recomputed.<label>``."""
PREVIOUS_RUN = "previous_run"
"""Result attribute: id of the run whose tables this run's ``last_good`` rows were held from."""
CONSISTENCY = "consistency"
"""Result attribute: the run's consistency check (:meth:`estimation.consistency.Consistency.summary`)."""

ESTIMATE_ARRAYS = ("T", "theta", "T_cov", "linearisation_point", "corrections", "cov", "deviations",
                   "outlier", "whitened_residual", "weights")
"""Array fields of :class:`estimation.Estimate` stored as ``estimate.<field>``."""
JOINT_ARRAYS = ("dd", "dT", "d_next")
"""Blocks of :class:`estimation.marginals.JointBlocks` stored as ``estimate.joint_<block>``
(its ``T`` is the estimate's ``T_cov``)."""
ROW_ARRAYS = ("correction", "sigma", "clipped_by", "held", "T_frame_tcp")
"""Per-row arrays of the tables, ``tables.<field>``: (R, 6), (R,), (R,), (R,) bool, (R, 4, 4)."""
OUTCOME_ARRAYS = (*(f"estimate.{f}" for f in ESTIMATE_ARRAYS), *(f"estimate.joint_{b}" for b in JOINT_ARRAYS),
                  *(f"tables.{f}" for f in ROW_ARRAYS))
"""Every array of an outcome result but a recomputation's ``eq7`` and ``eq8``."""


@dataclass(frozen=True, eq=False)
class Outcome:
    """A run's estimate and tables (keyed by program name) as archived; ``eq7``/``eq8``
    (N, 6) training frames, only in a recomputation's result (None otherwise)."""

    estimate: Estimate
    tables: Mapping[str, CorrectionTable]
    eq7: np.ndarray | None = None
    eq8: np.ndarray | None = None


def _estimate_node(est: Estimate) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    arrays = {f"estimate.{f}": np.asarray(getattr(est, f)) for f in ESTIMATE_ARRAYS}
    arrays |= {f"estimate.joint_{b}": np.asarray(getattr(est.joint, b)) for b in JOINT_ARRAYS}
    return arrays, {"iterations": int(est.iterations), "converged": bool(est.converged),
                    "solve_time": float(est.solve_time)}


def _tables_node(tables: Mapping[str, CorrectionTable]) -> tuple[dict[str, np.ndarray], list[dict]]:
    if not tables:
        return {}, []
    rows = [r for t in tables.values() for r in t.rows]
    poses = [t.T_frame_tcp if t.T_frame_tcp is not None else np.full((len(t.rows), 4, 4), np.nan)
             for t in tables.values()]
    arrays = {"tables.correction": np.array([r.correction for r in rows]).reshape(-1, 6),
              "tables.sigma": np.array([r.sigma for r in rows], dtype=float),
              "tables.clipped_by": np.array([r.clipped_by for r in rows], dtype=float),
              "tables.held": np.array([r.held for r in rows], dtype=bool),
              "tables.T_frame_tcp": np.concatenate(poses).reshape(-1, 4, 4)}
    for key, t in tables.items():
        if key != t.program:
            raise ArchiveError(f"outcome: table of program {t.program!r} filed under {key!r}")
    meta = [{"program": t.program, "robot": t.robot, "frame": t.frame, "vendor": t.vendor,
             "solve_time": float(t.solve_time), "poses": t.T_frame_tcp is not None,
             "names": [r.name for r in t.rows], "index": [r.index for r in t.rows],
             "status": [r.status for r in t.rows], "limit": [r.limit for r in t.rows]}
            for t in tables.values()]
    return arrays, meta


def outcome_result(estimate: Estimate, tables: Mapping[str, CorrectionTable], *,
                   eq7: np.ndarray | None = None, eq8: np.ndarray | None = None,
                   previous_run: str | None = None, attrs: Mapping[str, Any] | None = None,
                   consistency: Consistency | None = None) -> Result:
    """The :data:`Result` of a run's estimate and tables (module docstring for the layout).

    ``attrs`` (plain JSON: the settings that made it) are stored beside ``software`` (the
    writer's versions) and ``previous_run``; ``consistency`` (the run's check) as the
    attribute ``consistency`` (:meth:`Consistency.summary`, None without a check).
    """
    arrays, est_attrs = _estimate_node(estimate)
    table_arrays, table_meta = _tables_node(tables)
    arrays |= table_arrays
    for name, value in (("eq7", eq7), ("eq8", eq8)):
        if value is not None:
            arrays[name] = np.asarray(value)
    meta = {"software": software_versions(), **(attrs or {}), "estimate": est_attrs,
            "tables": table_meta, PREVIOUS_RUN: previous_run,
            CONSISTENCY: consistency.summary() if consistency is not None else None}
    return Result(arrays, jsonable(meta, "outcome attributes"))


def _tables_from(arrays: Mapping[str, np.ndarray], meta: list[dict]) -> dict[str, CorrectionTable]:
    tables, start = {}, 0
    x, sigma = arrays["tables.correction"], arrays["tables.sigma"]
    clipped, held = arrays["tables.clipped_by"], arrays["tables.held"]
    for t in meta:
        n = len(t["names"])
        rows = tuple(
            CorrectionRow(name, int(index), status, x[k], float(sigma[k]), limit, float(clipped[k]),
                          bool(held[k]))
            for k, name, index, status, limit in zip(range(start, start + n), t["names"], t["index"],
                                                     t["status"], t["limit"], strict=True))
        poses = arrays["tables.T_frame_tcp"][start:start + n] if t["poses"] else None
        tables[t["program"]] = CorrectionTable(t["robot"], t["program"], t["frame"], t["vendor"], rows,
                                               t["solve_time"], poses)
        start += n
    return tables


def table_corrections(result: Result) -> dict[str, tuple[np.ndarray, tuple[str, ...]]]:
    """Per program the corrections (n, 6) and row statuses of an archived outcome: its
    ``tables.correction`` array and attributes only (what a comparison needs)."""
    out, start = {}, 0
    try:
        for t in result.attrs["tables"]:
            n = len(t["names"])
            out[t["program"]] = (result.arrays["tables.correction"][start:start + n], tuple(t["status"]))
            start += n
    except (KeyError, TypeError) as exc:
        raise ArchiveError(f"outcome result: the tables are malformed ({type(exc).__name__}: {exc})") from exc
    return out


def read_tables(result: Result) -> dict[str, CorrectionTable]:
    """The correction tables of an archived outcome, keyed by program name (path order rows)."""
    try:
        return _tables_from(result.arrays, result.attrs["tables"])
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise ArchiveError(f"outcome result: the tables are malformed ({type(exc).__name__}: {exc})") from exc


def read_outcome(result: Result, problem: EstimationProblem) -> Outcome:
    """The estimate and tables of an archived outcome; ``problem`` is the run's estimation input."""
    a = result.arrays
    try:
        est = result.attrs["estimate"]
        n = a["estimate.corrections"].shape[0]
        if n != problem.n_points:
            raise ArchiveError(f"outcome result: an estimate of {n} points for a problem of "
                               f"{problem.n_points}")
        joint = JointBlocks(a["estimate.T_cov"], *(a[f"estimate.joint_{b}"] for b in JOINT_ARRAYS))
        estimate = Estimate(**{f: a[f"estimate.{f}"] for f in ESTIMATE_ARRAYS},
                            iterations=int(est["iterations"]), converged=bool(est["converged"]),
                            solve_time=float(est["solve_time"]), problem=problem,
                            chain=build_chain(problem), joint=joint)
    except (KeyError, TypeError) as exc:
        raise ArchiveError(f"outcome result: the estimate is malformed ({type(exc).__name__}: "
                           f"{exc})") from exc
    return Outcome(estimate, read_tables(result), a.get("eq7"), a.get("eq8"))
