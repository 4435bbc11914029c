"""Recomputation of archived runs with another training or settings: the pure per-run core
(:mod:`.core`), the dask client (:mod:`.batch`) and what runs on a dask worker (:mod:`.worker`).
``docs/recompute.md`` describes it.
"""
