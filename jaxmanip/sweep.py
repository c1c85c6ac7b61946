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


def replay_summary(result, cfg, model) -> dict:
    """A successful plan replayed in MuJoCo (``[replay]`` of ``cfg``, nominal model): the
    figures a sweep record carries under ``replay``."""
    from .planfile import plan_arrays
    from .replay import replay, summary

    arrays = plan_arrays(result, cfg, model)
    plan = {**arrays, "meta": json.loads(str(arrays["meta"]))}
    rep, _ = replay(plan, cfg.replay)
    return summary(rep)


def record(result, cfg, model, replay: bool) -> dict:
    """A seed's sweep record; with ``replay``, a successful plan's replay figures under
    ``replay``."""
    rec = result.record()
    if replay and result.success:
        rec["replay"] = replay_summary(result, cfg, model)
    return rec


def _next_group(tasks, batch: int) -> tuple[list[int], bool]:
    """Up to ``batch`` seeds from the shared task queue: the first waits, the rest only if
    they are there now. ``(seeds, last)``: ``last`` once this worker's stop mark (None) came."""
    import queue as queue_mod

    group: list[int] = []
    while len(group) < batch:
        try:
            seed = tasks.get() if not group else tasks.get_nowait()
        except queue_mod.Empty:
            break
        if seed is None:
            return group, True
        group.append(seed)
    return group, False


def _worker(config_path, tasks, batch, queue, replay=False):
    """One sweep process: compile a Planner of ``batch`` trees, then plan the seeds it takes
    from the shared ``tasks`` queue (up to ``batch`` at a time) until its stop mark; send
    each seed's counts."""
    try:
        import jax

        jax.config.update("jax_enable_x64", True)
        from .config import load_config, load_model
        from .tree import Planner

        cfg = load_config(config_path)
        model = load_model(cfg)
        planner = Planner(cfg, model, batch=batch)
        queue.put(("compiled", planner.compile_s))
        last = False
        while not last:
            group, last = _next_group(tasks, batch)
            if group:
                planner.run(
                    group, on_done=lambda r: queue.put(("result", record(r, cfg, model, replay)))
                )
        queue.put(("finished", None))
    except KeyboardInterrupt:  # the parent stops the sweep
        pass
    except Exception as e:  # noqa: BLE001 - reported by the parent, one line
        queue.put(("error", f"{type(e).__name__}: {e}"))


def run_workers(
    config_path, seeds, batch, workers, on_result, on_compiled=None, replay: bool = False
):
    """Plan ``seeds`` in ``workers`` processes (spawned, each with its own compiled planner of
    ``batch`` trees; each takes the next seeds from a shared queue whenever it is free, so a
    long seed does not hold back the others' share). ``on_result(counts)`` runs here, in the
    parent, as each seed finishes; a plan depends on its seed only, not on the process or the
    batch that planned it. A worker's error stops the sweep (JaxmanipError); so does
    KeyboardInterrupt, after the workers are stopped (the results already passed on stay).

    With a persistent compilation cache (``JAX_COMPILATION_CACHE_DIR``, which the processes
    inherit) the first process compiles alone and the others start once it has, to load its
    executable from the cache instead of compiling it again beside it on the same cores."""
    import multiprocessing as mp
    import os
    import queue as queue_mod

    ctx = mp.get_context("spawn")
    q, tasks = ctx.Queue(), ctx.Queue()
    workers = max(1, min(workers, len(seeds)))
    batch = max(1, min(batch, -(-len(seeds) // workers)))
    for seed in seeds:
        tasks.put(int(seed))
    for _ in range(workers):  # one stop mark each, behind every seed (the queue is FIFO)
        tasks.put(None)
    procs = [
        ctx.Process(target=_worker, args=(config_path, tasks, batch, q, replay), daemon=True)
        for _ in range(workers)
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
