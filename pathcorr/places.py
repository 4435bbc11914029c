"""Output places (files, folders, archives) checked before the work that fills them starts.

The command line checks every place it will write (``--json``, ``--archive``, ``--out``, a
study's folder) before it trains or computes anything, so a slip in a path costs a second,
not a run. A check creates nothing: it looks for the place's folder and writes a temporary
probe file there (permission bits alone do not tell: root may write a read-only folder, and
a read-only file system refuses everybody). Store URLs (``scheme://...``) are not checked.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from pathcorr.errors import OutputError


def _probe(folder: Path, what: str, path: str | Path) -> None:
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise OutputError(f"{what} {path}: cannot write in {folder} ({exc.strerror})") from exc


def _existing_ancestor(p: Path) -> Path:
    for parent in (p, *p.parents):
        if parent.exists():
            return parent
    return Path(p.anchor or ".")


def check_file(path: str | Path, what: str) -> Path:
    """The file ``path`` can be written (created or replaced); :class:`OutputError` otherwise.

    ``what`` names the place in the message (e.g. ``"--json"``). The file's folder must exist.
    """
    p = Path(path).expanduser()
    if p.is_dir():
        raise OutputError(f"{what} {path}: is a folder; give a file name")
    folder = p.parent if str(p.parent) else Path(".")
    if not folder.exists():
        raise OutputError(f"{what} {path}: cannot write: the folder {folder} does not exist")
    if not folder.is_dir():
        raise OutputError(f"{what} {path}: cannot write: {folder} is not a folder")
    _probe(folder, what, path)
    return p


def check_folder(path: str | Path, what: str) -> Path:
    """The folder ``path`` exists and can be written in, or can be created; :class:`OutputError`
    otherwise (e.g. a file stands where the folder or one of its parents would be)."""
    p = Path(path).expanduser()
    if "://" in str(path):
        return p
    base = _existing_ancestor(p.absolute())
    if not base.is_dir():
        raise OutputError(f"{what} {path}: cannot write: {base} is a file, not a folder")
    _probe(base, what, path)
    return p
