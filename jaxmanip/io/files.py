"""Atomic file writes (host-side): every file jaxmanip writes goes through :func:`atomic_path`
or :func:`atomic_open`.

A reader (or an interrupted run) never sees a half-written plan, recording, figure or JSON file:
the data go to a temporary file in the destination's folder, which replaces the destination in
one ``os.replace`` only once it is complete, and is removed on any failure.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from ..errors import JaxmanipError

__all__ = ["atomic_open", "atomic_path"]


def _default_mode() -> int:
    """The mode an ordinary new file gets (0666 & ~umask); mkstemp's files are 0600."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def atomic_path(path, error: type[JaxmanipError] = JaxmanipError, label: str | None = None):
    """``with atomic_path(path) as tmp: writer(tmp)`` writes ``path`` atomically, for writers
    that take a file name (rerun's ``save``, matplotlib's ``savefig``).

    ``tmp`` is an empty file beside ``path`` (same suffix). When the block ends without error it
    gets the usual file mode and replaces ``path``; on any exception it is removed and the
    exception propagates, leaving an existing ``path`` untouched. A missing folder or an OS
    error raises ``error`` naming ``label`` (default: the path) on one line.
    """
    path = Path(path)
    name = label or str(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise error(f"{name}: folder {folder} does not exist")
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".tmp-{path.stem}-", suffix=path.suffix, dir=folder)
        os.close(fd)
    except OSError as e:
        raise error(f"{name}: cannot write: {e.strerror or e}") from None
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise error(f"{name}: cannot write: {e.strerror or e}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_open(path, mode: str = "wb", error: type[JaxmanipError] = JaxmanipError):
    """``with atomic_open(path) as f: f.write(...)``: :func:`atomic_path` with the temporary
    file opened in ``mode`` (``"wb"`` or ``"w"``)."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path, error) as tmp, open(tmp, mode) as f:
        yield f
