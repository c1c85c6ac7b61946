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


def _worker(config_path, seeds, batch, queue):
    """One sweep process: compile a Planner, plan ``seeds``, send each seed's counts."""
    try:
        import jax

        jax.config.update("jax_enable_x64", True)
        from .config import load_config, load_model
        from .tree import Planner

        cfg = load_config(config_path)
        planner = Planner(cfg, load_model(cfg), batch=min(batch, len(seeds)))
        queue.put(("compiled", planner.compile_s))
        planner.run(seeds, on_done=lambda r: queue.put(("result", r.counts())))
        queue.put(("finished", None))
    except KeyboardInterrupt:  # the parent stops the sweep
        pass
    except Exception as e:  # noqa: BLE001 - reported by the parent, one line
        queue.put(("error", f"{type(e).__name__}: {e}"))


def run_workers(config_path, seeds, batch, workers, on_result, on_compiled=None):
    """Plan ``seeds`` in ``workers`` processes (spawned; seeds dealt round-robin, each process
    with its own compiled planner of ``batch`` trees). ``on_result(counts)`` runs here, in the
    parent, as each seed finishes. A worker's error stops the sweep (JaxmanipError); so does
    KeyboardInterrupt, after the workers are stopped (the results already passed on stay)."""
    import multiprocessing as mp
    import queue as queue_mod

    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    parts = [seeds[w::workers] for w in range(workers)]
    procs = [
        ctx.Process(target=_worker, args=(config_path, part, batch, q), daemon=True)
        for part in parts
        if part
    ]
    for p in procs:
        p.start()
    finished = 0
    try:
        while finished < len(procs):
            try:
                kind, value = q.get(timeout=1.0)
            except queue_mod.Empty:
                dead = [p for p in procs if not p.is_alive() and p.exitcode not in (0, None)]
                if dead:
                    raise JaxmanipError(
                        f"a sweep worker died (exit code {dead[0].exitcode})"
                    ) from None
                continue
            if kind == "result":
                on_result(value)
            elif kind == "compiled" and on_compiled is not None:
                on_compiled(value)
            elif kind == "finished":
                finished += 1
            elif kind == "error":
                raise JaxmanipError(f"a sweep worker failed: {value}")
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=10)
