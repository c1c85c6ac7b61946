"""Errors raised on the host for bad input. Traced code never raises: it returns codes."""

from __future__ import annotations


class JaxmanipError(Exception):
    """Base class: the CLI prints ``str(err)`` on one line and exits non-zero."""


class ConfigError(JaxmanipError):
    """A config or model file is malformed, incomplete or out of range.

    ``str(err)`` names the file and the offending key, e.g.
    ``configs/x.toml: object.mass: must be > 0, got -1.0``.
    """

    def __init__(self, file: str, key: str, message: str):
        self.file, self.key, self.message = str(file), key, message
        where = f"{self.file}: {key}: " if key else f"{self.file}: "
        super().__init__(where + message)


class PlanFileError(JaxmanipError):
    """A plan file is unreadable, corrupt or of the wrong format."""


def writable_folder(folder, what: str):
    """``Path(folder)``, created with its parents, or a JaxmanipError naming ``what`` (the
    option or role, e.g. ``--cache``) when it cannot be created or written."""
    import os
    from pathlib import Path

    path = Path(folder)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise JaxmanipError(f"{what} {folder}: cannot create it ({e.strerror or e})") from None
    if not os.access(path, os.W_OK):
        raise JaxmanipError(f"{what} {folder}: not writable")
    return path


def writable_file(file, what: str):
    """``Path(file)`` when a file can be written there (its folder exists and is writable; the
    path is not a folder; an existing file is writable), else a JaxmanipError naming ``what``
    (the option, e.g. ``--out``). Checked before long work, so that nothing computed is lost."""
    import os
    from pathlib import Path

    path = Path(file)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise JaxmanipError(f"{what} {file}: folder {parent} does not exist")
    if path.is_dir():
        raise JaxmanipError(f"{what} {file}: is a folder")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise JaxmanipError(f"{what} {file}: not writable")
    return path
