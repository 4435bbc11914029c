"""Where an archive lives: a directory, a zarr store URL, or a zarr ``Store`` object.

Moved out of :mod:`pathcorr.archive.store` (``_make_store``), unchanged.
"""

from __future__ import annotations

from pathlib import Path

from zarr.abc.store import Store
from zarr.storage import FsspecStore, LocalStore

from pathcorr.errors import ArchiveError

_ERRORS = (OSError, ValueError, KeyError, TypeError, IndexError, RuntimeError)


def make_store(url: str | Path | Store, read_only: bool) -> tuple[Store, str]:
    """A zarr store for a directory, a store URL (``memory://``, ``s3://``, ...) or a store;
    and the archive's label (its path or URL)."""
    if isinstance(url, Store):
        return url, str(url)
    text = str(url)
    if text.startswith("file://"):
        return LocalStore(text.removeprefix("file://"), read_only=read_only), text
    if "://" in text:
        try:
            return FsspecStore.from_url(text, read_only=read_only), text
        except (*_ERRORS, ImportError) as exc:
            raise ArchiveError(f"archive {text}: cannot open the store URL ({exc})") from exc
    return LocalStore(text, read_only=read_only), text
