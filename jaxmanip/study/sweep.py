"""Sweep results: one JSON line per seed, appended and flushed as each seed finishes (host)."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
from pathlib import Path
from typing import Any

from ..errors import JaxmanipError


def append_result(path: str | Path, counts: dict, **extra) -> None:
    """Append one seed's counts as a JSON line, flushed and fsynced before returning."""
    line = json.dumps({**counts, **extra}, sort_keys=True)
    with open(path, "a", encoding="utf-8") as f:
        f.write(line + "\n")
        f.flush()
        os.fsync(f.fileno())


def read_results(path: str | Path) -> dict[tuple[str, int], dict]:
    """Tasks already finished in a results file, keyed by ``(point key, seed)``
    (:func:`jaxmanip.study.points.point_key` of the record's ``overrides``; ``"{}"`` for a plain
    sweep). A final partial line (a sweep killed while writing) is dropped from the file so
    that appending continues cleanly; any other bad line is an error."""
    from .points import point_key

    path = Path(path)
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    out: dict[tuple[str, int], dict] = {}
    good_len = 0
    for i, line in enumerate(lines):
        if not line.strip():
            good_len += len(line) + 1
            continue
        try:
            rec = json.loads(line)
            key = (point_key(rec.get("overrides") or {}), int(rec["seed"]))
        except (ValueError, KeyError, TypeError, AttributeError):
            if i == len(lines) - 1:  # the unterminated tail of an interrupted write
                with open(path, "r+", encoding="utf-8") as f:
                    f.truncate(min(good_len, len(text.encode("utf-8"))))
                break
            raise JaxmanipError(
                f"{path}: line {i + 1} is not a sweep result; not resuming it"
            ) from None
        out[key] = rec
        good_len += len(line.encode("utf-8")) + 1
    return out


def replay_summary(result, cfg, model) -> dict:
    """A successful plan replayed in MuJoCo (``[replay]`` of ``cfg``, nominal model): the
    figures a sweep record carries under ``replay``."""
    from ..io.planfile import as_plan, plan_arrays
    from ..sim import replay, summary

    plan = as_plan(plan_arrays(result, cfg, model))
    rep, _ = replay(plan, cfg.replay)
    return summary(rep)


@dataclasses.dataclass(frozen=True)
class SweepRefine:
    """``sweep --refine``: every successful plan refined by a :class:`jaxmanip.planning.refine.Refiner`
    of ``batch`` edges with ``settings`` (:class:`jaxmanip.planning.refine.RefineSettings`), seeded by
    the plan's own seed."""

    batch: int
    settings: Any

    def settings_for(self, seed: int):
        """The settings of the plan of ``seed``: the refinement seeded by it."""
        return dataclasses.replace(self.settings, seed=int(seed))


def refine_summary(result, cfg, model, refiner, settings) -> dict:
    """A successful plan refined (:meth:`jaxmanip.planning.refine.Refiner.refine`, checked as ``plan
    --refine`` checks it): the figures a sweep record carries under ``refine`` (cost, edges and
    duration before and after, time, calls, whether the kept plan passes check, and the checks
    that rejected a refined path)."""
    from ..io.planfile import as_plan, plan_arrays

    info = refiner.refine(as_plan(plan_arrays(result, cfg, model)), settings).info
    keys = ("cost_before", "cost_after", "edges_before", "edges_after", "duration_before",
            "duration_after", "changed", "iterations", "calls", "time_s")  # fmt: skip
    out = {k: getattr(info, k) for k in keys}
    out["check_ok"] = info.check_ok
    if info.rejected_by_check:
        out["rejected_by_check"] = info.rejected_by_check
    return out


def record(
    result,
    cfg,
    model,
    replay: bool = False,
    overrides: dict | None = None,
    refiner=None,
    refine_settings=None,
) -> dict:
    """A task's sweep record: the counts and diagnosis, the grid point's ``overrides`` and the
    resolved config's ``config_hash``; with ``replay``, a successful plan's replay figures; with
    a ``refiner`` (and its ``refine_settings``), a successful plan's refinement figures."""
    from .points import config_hash

    rec = result.record()
    rec["overrides"] = dict(overrides or {})
    rec["config_hash"] = config_hash(cfg)
    if refiner is not None and result.success:
        rec["refine"] = refine_summary(result, cfg, model, refiner, refine_settings)
    if replay and result.success:
        rec["replay"] = replay_summary(result, cfg, model)
    return rec


class TaskRunner:
    """Plans (grid point, seeds) groups of a study in this process: one compiled Planner per
    set of shape-deciding keys (:data:`jaxmanip.config.SHAPE_KEYS`), moved between the points
    that share it by ``Planner.set_task`` (nothing recompiles there). ``on_compiled(seconds)``
    after each compilation."""

    def __init__(
        self,
        cfg,
        model,
        points,
        batch: int,
        replay: bool = False,
        on_compiled=None,
        refine: SweepRefine | None = None,
    ):
        self.cfg, self.model, self.points = cfg, model, points
        self.batch, self.replay, self.on_compiled = batch, replay, on_compiled
        self.refine = refine
        self.planners: dict = {}
        self.refiners: dict = {}
        self.compiles = 0

    def refiner_for(self, cfg, planner):
        """The Refiner for ``cfg``'s planner shape (compiled once, set to ``cfg``'s numbers),
        or None without ``refine``."""
        if self.refine is None:
            return None
        from ..config import shape_key
        from ..planning.refine import Refiner

        key = shape_key(cfg)
        if key not in self.refiners:
            self.refiners[key] = Refiner(planner.cfg, planner.model, batch=self.refine.batch)
            if self.on_compiled is not None:
                self.on_compiled(self.refiners[key].compile_s)
        self.refiners[key].set_config(planner.cfg)  # this point's numbers, nothing recompiled
        return self.refiners[key]

    def planner_for(self, cfg):
        from ..config import shape_key
        from ..planning.planners import make_planner

        key = shape_key(cfg)
        if key not in self.planners:
            model = self.model if cfg.hand.urdf == self.cfg.hand.urdf else None
            if model is None:
                from ..config import load_model

                model = load_model(cfg)
            self.planners[key] = make_planner(cfg, model, batch=self.batch)
            self.compiles += 1
            if self.on_compiled is not None:
                self.on_compiled(self.planners[key].compile_s)
        planner = self.planners[key]
        planner.set_task(cfg)
        return planner

    def run(self, point: int, seeds, on_record) -> None:
        """Plan ``seeds`` of grid point ``point`` (a list, or an iterable drawn from only when
        one of the planner's lockstep slots is free: :meth:`jaxmanip.planning.tree.Planner.run`);
        ``on_record(record)`` as each seed finishes."""
        from .points import resolve

        overrides = self.points[point]
        cfg = resolve(self.cfg, overrides)
        planner = self.planner_for(cfg)
        model = planner.model
        refiner = self.refiner_for(cfg, planner)

        def done(r):
            settings = None if self.refine is None else self.refine.settings_for(r.seed)
            on_record(record(r, cfg, model, self.replay, overrides, refiner, settings))

        planner.run(seeds, on_done=done)


def pool_size(workers: int, groups) -> int:
    """The processes a pool of ``workers`` runs for ``groups`` (``(point index, [seeds])``):
    at most one per seed (a seed is a task of its own on the shared queue, whatever the
    batch), at least one."""
    return max(1, min(workers, sum(len(g[1]) for g in groups)))


def _point_seeds(tasks, first, stash: list):
    """The seeds of ``first``'s grid point: ``first``'s own, then those of the next tasks of
    the shared ``tasks`` queue while they are of the same point, each read only when it is
    asked for (when a lockstep slot is free); the first task of another point, or the stop
    mark (None), is left in ``stash``."""
    point, seeds = first
    yield from seeds
    while True:
        task = tasks.get()
        if task is None or task[0] != point:
            stash.append(task)
            return
        yield from task[1]


def _worker(config_path, points, tasks, batch, queue, replay=False, refine=None):
    """One sweep process: plan the (point, seeds) tasks it takes from the shared ``tasks``
    queue until its stop mark (None), compiling a Planner of ``batch`` trees once (per shape);
    a slot freed by a finished tree takes the next task's seed while it is of the same grid
    point (:func:`_point_seeds`), so no slot waits for the rest of a group; send each seed's
    record."""
    try:
        from ..xla_flags import enable_float64

        enable_float64()
        from ..config import load_config, load_model

        cfg = load_config(config_path)
        runner = TaskRunner(
            cfg,
            load_model(cfg),
            points,
            batch,
            replay,
            on_compiled=lambda s: queue.put(("compiled", s)),
            refine=refine,
        )
        task = tasks.get()
        while task is not None:
            stash: list = []
            runner.run(
                task[0], _point_seeds(tasks, task, stash), lambda rec: queue.put(("result", rec))
            )
            task = stash[0]  # the run drew its seeds to their end: the next point's, or None
        queue.put(("finished", None))
    except KeyboardInterrupt:  # the parent stops the sweep
        pass
    except Exception as e:  # noqa: BLE001 - reported by the parent, one line
        queue.put(("error", f"{type(e).__name__}: {e}"))


@contextlib.contextmanager
def _pool_compilation_cache():
    """The persistent compilation cache a pool's processes share: ``JAX_COMPILATION_CACHE_DIR``
    as it is when set (``jaxmanip sweep --cache``, or the user's), else a temporary folder for
    the pool's duration (removed after it, also when it fails or is stopped), so that the first
    process compiles alone and the others load its executable (docs/studies.md, "Worker
    processes"). The variable is set for the processes the pool starts, in this one's
    environment only while the pool runs."""
    import shutil
    import tempfile

    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        yield
        return
    folder = tempfile.mkdtemp(prefix="jaxmanip-sweep-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = folder
    try:
        yield
    finally:
        os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
        shutil.rmtree(folder, ignore_errors=True)


def run_workers(
    config_path,
    groups,
    batch,
    workers,
    on_result,
    on_compiled=None,
    replay: bool = False,
    points=None,
    refine=None,
):
    """Plan the ``groups`` (``(point index, [seeds])``, :func:`jaxmanip.study.points.task_groups`;
    or a plain list of seeds, for the config as it is) in ``workers`` processes (spawned, each
    with its own compiled planner of ``batch`` trees), taking the seeds one by one from a shared
    queue whenever one of their lockstep slots is free; at most one process per seed
    (:func:`pool_size`). ``on_result(record)`` runs here, in the parent, as each seed finishes;
    a plan depends on its task only, not on the process or the batch that planned it. A
    worker's error stops the sweep (JaxmanipError); so does KeyboardInterrupt, after the
    workers are stopped (the results already passed on stay). The first process compiles
    alone, the others load its executable from the pool's persistent compilation cache
    (:func:`_pool_compilation_cache`; docs/studies.md, "Worker processes")."""
    import multiprocessing as mp

    if points is None:  # seeds of the config as it is
        points = [{}]
        groups = [(0, [int(s)]) for s in groups]
    ctx = mp.get_context("spawn")
    q, tasks = ctx.Queue(), ctx.Queue()
    workers = pool_size(workers, groups)
    for g in groups:  # seed by seed: a worker takes each when one of its slots is free
        for s in g[1]:
            tasks.put((int(g[0]), [int(s)]))
    for _ in range(workers):  # one stop mark each, behind every seed (the queue is FIFO)
        tasks.put(None)
    procs = [
        ctx.Process(
            target=_worker,
            args=(config_path, points, tasks, batch, q, replay, refine),
            daemon=True,
        )
        for _ in range(workers)
    ]
    with _pool_compilation_cache():
        procs[0].start()
        started = procs[:1]  # the others once the first has compiled, to load its executable
        try:
            _collect(q, procs, started, on_result, on_compiled)
        finally:
            _stop(started, tasks)


def _collect(q, procs, started: list, on_result, on_compiled) -> None:
    """The pool's messages until every process in ``procs`` has finished: each result to
    ``on_result``; the first compilation starts the processes not yet ``started`` (appended
    to it) and goes to ``on_compiled``; a worker's error, or a worker dead, raises
    JaxmanipError."""
    import queue as queue_mod

    waiting = [p for p in procs if p not in started]
    finished = 0
    while finished < len(procs):
        try:
            kind, value = q.get(timeout=1.0)
        except queue_mod.Empty:
            dead = [p for p in procs if not p.is_alive() and p.exitcode not in (0, None)]
            if dead:
                raise JaxmanipError(f"a sweep worker died (exit code {dead[0].exitcode})") from None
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


def _stop(started: list, tasks) -> None:
    """Stop the pool's ``started`` processes (those still running) and close the ``tasks``
    queue without waiting for the seeds nobody will read."""
    for p in started:
        if p.is_alive():
            p.terminate()
    for p in started:
        p.join(timeout=10)
    # seeds nobody will read (a stopped sweep) must not hold this process's exit: the
    # queue's feeder thread would wait on the full pipe forever
    tasks.cancel_join_thread()
    tasks.close()
