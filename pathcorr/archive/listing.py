"""The run listing: every run of an archive from its group document alone (no arrays read).

``runs list`` shows it; retention (:mod:`pathcorr.archive.retention`) chooses from it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from pathcorr.archive.profiles import PROFILE_ARRAYS
from pathcorr.archive.records import utc_time
from pathcorr.archive.store import COMPLETE, ArchiveStore
from pathcorr.errors import ArchiveError


@dataclass(frozen=True)
class RunInfo:
    """One line of the run listing, from the run's metadata alone.

    ``status`` complete / incomplete / damaged (``problem`` says why); ``summary`` of the
    eq. 8 corrections (see :func:`correction_summary`) or None; ``profiles`` whether the run
    holds its profiles (None: not complete), ``pruned`` when they were pruned (or None).
    """

    run_id: str
    status: str
    time: str | None
    workobject_id: str | None
    points: int | None
    summary: Mapping[str, Any] | None
    problem: str
    profiles: bool | None = None
    pruned: str | None = None


def list_runs(archive: ArchiveStore) -> tuple[RunInfo, ...]:
    """Every run in the archive, complete or not, by time then id."""
    infos = []
    for h in archive.heads("runs"):
        names = h.attrs.get("point_names")
        infos.append(RunInfo(h.name, h.status, h.attrs.get("time"), h.attrs.get("workobject_id"),
                             len(names) if isinstance(names, list) else None, h.attrs.get("summary"),
                             h.problem, any(a in h.arrays for a in PROFILE_ARRAYS) if h.status == COMPLETE
                             else None, (h.pruned or {}).get("time")))

    def key(i: RunInfo) -> tuple[datetime, str]:
        try:
            return datetime.fromisoformat(utc_time(i.time or "")), i.run_id
        except ArchiveError:  # no readable time: a damaged run, listed first
            return datetime.min.replace(tzinfo=UTC), i.run_id

    return tuple(sorted(infos, key=key))
