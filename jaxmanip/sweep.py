"""Sweep results: one JSON line per seed, appended and flushed as each seed finishes (host)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .errors import JaxmanipError


def append_result(path: str | Path, counts: dict, **extra) -> None:
    """Append one seed's counts as a JSON line, flushed and fsynced before returning."""
    line = json.dumps({**counts, **extra}, sort_keys=True)
    with open(path, "a", encoding="utf-8") as f:
        f.write(line + "\n")
        f.flush()
        os.fsync(f.fileno())


def read_results(path: str | Path) -> dict[int, dict]:
    """Seeds already finished in a results file. A final partial line (a sweep killed while
    writing) is dropped from the file so that appending continues cleanly; any other bad line
    is an error."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    out: dict[int, dict] = {}
    good_len = 0
    for i, line in enumerate(lines):
        if not line.strip():
            good_len += len(line) + 1
            continue
        try:
            rec = json.loads(line)
            seed = int(rec["seed"])
        except (ValueError, KeyError, TypeError):
            if i == len(lines) - 1:  # the unterminated tail of an interrupted write
                with open(path, "r+", encoding="utf-8") as f:
                    f.truncate(min(good_len, len(text.encode("utf-8"))))
                break
            raise JaxmanipError(
                f"{path}: line {i + 1} is not a sweep result; not resuming it"
            ) from None
        out[seed] = rec
        good_len += len(line.encode("utf-8")) + 1
    return out
