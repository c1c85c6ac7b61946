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


def _pin_to_core(core: int) -> None:
    """Run every thread of this process on one core (Linux; elsewhere a no-op). Each thread
    is set apart (an affinity belongs to a thread; XLA's pool threads exist already), and
    threads started later inherit it from the thread that starts them."""
    import os

    if not hasattr(os, "sched_setaffinity"):
        return
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.sched_setaffinity(tid, {core})
        except OSError:  # a thread that has ended meanwhile
            pass


def _worker(config_path, seeds, batch, queue, core=None):
    """One sweep process: compile a Planner, plan ``seeds``, send each seed's counts. With
    ``core``, plan on that core only once compiled (compiling uses every core)."""
    try:
        import jax

        jax.config.update("jax_enable_x64", True)
        from .config import load_config, load_model
        from .tree import Planner

        cfg = load_config(config_path)
        planner = Planner(cfg, load_model(cfg), batch=min(batch, len(seeds)))
        queue.put(("compiled", planner.compile_s))
        if core is not None:
            _pin_to_core(core)
        planner.run(seeds, on_done=lambda r: queue.put(("result", r.counts())))
        queue.put(("finished", None))
    except KeyboardInterrupt:  # the parent stops the sweep
        pass
    except Exception as e:  # noqa: BLE001 - reported by the parent, one line
        queue.put(("error", f"{type(e).__name__}: {e}"))


def run_workers(config_path, seeds, batch, workers, on_result, on_compiled=None, pin=True):
    """Plan ``seeds`` in ``workers`` processes (spawned; seeds dealt round-robin, each process
    with its own compiled planner of ``batch`` trees). ``on_result(counts)`` runs here, in the
    parent, as each seed finishes. A worker's error stops the sweep (JaxmanipError); so does
    KeyboardInterrupt, after the workers are stopped (the results already passed on stay).

    With a persistent compilation cache (``JAX_COMPILATION_CACHE_DIR``, which the processes
    inherit) the first process compiles alone and the others start once it has, to load its
    executable from the cache instead of compiling it again beside it on the same cores.

    With ``pin`` (and more than one process) each process, once compiled, plans on one core of
    those this process may use, dealt round-robin: one XLA CPU client per core instead of
    several whose threads contend for all of them (measured in bench/bench_planner.py)."""
    import multiprocessing as mp
    import os
    import queue as queue_mod

    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    parts = [part for part in (seeds[w::workers] for w in range(workers)) if part]
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    pin = pin and len(parts) > 1 and len(cores) > 1
    procs = [
        ctx.Process(
            target=_worker,
            args=(config_path, part, batch, q, cores[w % len(cores)] if pin else None),
            daemon=True,
        )
        for w, part in enumerate(parts)
    ]
    staggered = bool(os.environ.get("JAX_COMPILATION_CACHE_DIR"))
    waiting = procs[1:] if staggered else []
    started = [p for p in procs if p not in waiting]
    for p in started:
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
            elif kind == "compiled":
                for p in waiting:  # the executable is in the cache now
                    p.start()
                    started.append(p)
                waiting = []
                if on_compiled is not None:
                    on_compiled(value)
            elif kind == "finished":
                finished += 1
            elif kind == "error":
                raise JaxmanipError(f"a sweep worker failed: {value}")
    finally:
        for p in started:
            if p.is_alive():
                p.terminate()
        for p in started:
            p.join(timeout=10)
