"""Recomputation of archived runs with another training or settings: the pure per-run core
(:mod:`.core`), the dask client (:mod:`.batch`) and what runs on a dask worker (:mod:`.worker`).
``docs/recompute.md`` describes it.
"""

WAIT = 60.0
"""Seconds a recomputation waits by default for a first worker on a scheduler that has none
(``pathcorr recompute --wait``); kept here so that the command line needs no heavy import."""
