"""The study commands: ``sweep`` (many seeds, a grid of overrides; local processes or Ray) and
``report`` (a sweep's results), with the seeds' parsing, the progress line and the persistent
compilation cache.
"""

from __future__ import annotations

import argparse
import sys

from ..errors import JaxmanipError, writable_file
from .plan import load_task, refine_settings
from .view import _write_json


class _Progress:
    """A one-line progress display on stderr (seeds done, successes, ETA)."""

    def __init__(self, total: int, label: str = "seeds"):
        import time

        self.total, self.label, self.done, self.ok, self.ticks = total, label, 0, 0, 0
        self.t0 = time.perf_counter()
        self.tty = sys.stderr.isatty()

    def restart(self):
        """Start the clock of the ETA now (after compiling)."""
        import time

        self.t0 = time.perf_counter()

    def seed_done(self, success: bool):
        import time

        self.done += 1
        self.ok += bool(success)
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done)
        msg = f"seeds {self.done}/{self.total}  successes {self.ok}  elapsed {el:.0f} s  ETA {eta:.0f} s"
        width = 30
        bar = "#" * int(width * self.done / max(self.total, 1))
        print(
            ("\r" if self.tty else "") + f"[{bar:<{width}}] {msg}",
            end="" if self.tty else "\n",
            file=sys.stderr,
            flush=True,
        )

    def close(self):
        if self.tty:
            print(file=sys.stderr)


def parse_seeds(text: str) -> list[int]:
    """'0:64' (start:stop), '7', or '1,2,5' -> a list of non-negative seeds."""
    try:
        if ":" in text:
            a, b = text.split(":")
            seeds = list(range(int(a), int(b)))
        else:
            seeds = [int(x) for x in text.split(",")]
    except ValueError:
        raise JaxmanipError(f"--seeds: expected START:STOP, N or N,M,..., got {text!r}") from None
    if not seeds:
        raise JaxmanipError(f"--seeds: {text!r} is empty")
    if min(seeds) < 0:
        raise JaxmanipError(f"--seeds: seeds must be >= 0, got {text!r}")
    if len(set(seeds)) != len(seeds):
        raise JaxmanipError(f"--seeds: {text!r} repeats a seed")
    return seeds


def _use_compilation_cache(folder: str) -> None:
    """``--cache DIR``: the persistent compilation cache moved to ``folder`` (created), for
    this process and the worker processes it starts (:func:`.cache.use_compilation_cache`),
    before anything compiles."""
    from .cache import use_compilation_cache

    use_compilation_cache(folder, "--cache")


def _sweep_refine(args):
    """The ``--refine`` of a sweep (:class:`jaxmanip.study.sweep.SweepRefine`), None without it;
    seeded per record by the plan's seed (TaskRunner)."""
    if not args.refine:
        return None
    from ..study.sweep import SweepRefine

    settings = refine_settings(argparse.Namespace(**vars(args), seed=0))
    return SweepRefine(args.refine_batch, settings)


def validate_sweep(args) -> None:
    """Bad options of ``sweep`` fail here, before anything compiles; a missing Ray or MuJoCo
    now, not after compiling."""
    from pathlib import Path

    parse_seeds(args.seeds)
    if args.batch is not None and args.batch < 1:
        raise JaxmanipError(f"--batch must be >= 1, got {args.batch}")
    if args.workers is not None and args.workers < 1:
        raise JaxmanipError(f"--workers must be >= 1, got {args.workers}")
    if args.address is not None and args.engine != "ray":
        raise JaxmanipError("--address needs --engine ray")
    if args.refine:
        if args.engine == "ray":
            raise JaxmanipError("--refine needs --engine local")
        _sweep_refine(args)
    if args.engine == "ray":
        from ..study.engines import require_ray

        require_ray()
    if args.replay:
        from ..sim import require_mujoco

        require_mujoco()
    out = Path(args.out)
    writable_file(args.out, "--out")
    if out.exists() and out.stat().st_size > 0 and not args.resume:
        raise JaxmanipError(
            f"--out {out} exists; pass --resume to continue it or choose another file"
        )


def grid_sets(args) -> list[str]:
    """The grid's ``--set`` axes; with ``--search`` other than "config", one more single-valued
    axis per search key it sets and ``--set`` does not give (each worker applies a point's overrides to the config it loads)."""
    sets = list(args.set or [])
    from ..config import search_overrides

    given = {t.partition("=")[0].strip() for t in sets}
    sets += [
        f"{k}={str(v).lower() if isinstance(v, bool) else v}"  # TOML's true / false
        for k, v in search_overrides(args.search).items()
        if k not in given
    ]
    return sets


def default_batch(backend: str, workers: int, engine: str, n_seeds: int) -> int:
    """``--batch``'s default: the trees each process grows in lockstep. 16 on a GPU; on a CPU 8
    for a pool of ``workers`` >= 2 local processes, else 1 (measured: bench/RESULTS.md,
    "Planner"); never more than a process's share of the ``n_seeds`` left to plan
    (``n_seeds / workers``, rounded up). In a lockstep batch a seed's ``time_s`` is shared
    with the batch's other trees: per-seed times alone are batch 1's."""
    if backend != "cpu":
        return max(1, min(16, n_seeds))
    if workers > 1 and engine == "local":
        return max(1, min(8, -(-n_seeds // workers)))
    return 1


def cmd_sweep(args) -> int:
    from pathlib import Path

    seeds, out = parse_seeds(args.seeds), Path(args.out)
    cfg, model = load_task(args)
    from ..study.points import grid, point_key, task_groups

    points = grid(cfg, grid_sets(args), args.tasks)  # every point validated before planning
    done: dict = {}
    if out.exists() and out.stat().st_size > 0:
        from ..study.sweep import read_results

        done = read_results(out)
    if args.cache is not None:
        _use_compilation_cache(args.cache)
    import jax

    from ..study.sweep import append_result

    n_todo = sum(len(g) for _, g in task_groups(points, seeds, 1, set(done)))  # left to plan
    if args.batch is not None:
        batch = max(1, min(args.batch, len(seeds)))
    else:  # sized by the seeds left to plan (a resumed sweep's, not all)
        batch = default_batch(jax.default_backend(), args.workers or 1, args.engine, n_todo)
    groups = task_groups(points, seeds, batch, set(done))
    total = len(points) * len(seeds)
    label = "tasks" if len(points) > 1 else "seeds"
    if done:
        print(
            f"resuming: {total - n_todo} of {total} {label} already in {out}",
            file=sys.stderr,
        )
    if len(points) > 1:
        print(f"{len(points)} grid points x {len(seeds)} seeds = {total} tasks", file=sys.stderr)
    if groups:
        progress = _Progress(n_todo, label=label)

        def on_result(c):
            append_result(out, c, config=cfg.path)
            done[(point_key(c.get("overrides") or {}), c["seed"])] = c
            progress.seed_done(c["success"])

        def on_compiled(s):
            print(f"a planner compiled in {s:.1f} s", file=sys.stderr, flush=True)
            progress.restart()

        run = _run_ray if args.engine == "ray" else _run_local
        run(args, cfg, model, points, groups, batch, on_result, on_compiled)
        progress.close()
    _print_summary(points, seeds, done)
    return 0


def _run_ray(args, cfg, model, points, groups, batch, on_result, on_compiled) -> None:
    """The sweep's tasks as Ray tasks (:func:`jaxmanip.study.engines.run_ray`), and a line on the
    workers and compilations."""
    from ..study.engines import run_ray

    print("starting the Ray engine ...", file=sys.stderr, flush=True)
    info = run_ray(
        cfg,
        points,
        groups,
        batch,
        on_result,
        workers=args.workers,
        address=args.address,
        replay=args.replay,
        on_compiled=on_compiled,
    )
    print(
        f"Ray: {info['workers']} workers, compilations per worker {info['compiles']}"
        + (f", {info['lost']} tasks planned again after a lost worker" if info["lost"] else ""),
        file=sys.stderr,
    )


def _run_local(args, cfg, model, points, groups, batch, on_result, on_compiled) -> None:
    """The sweep's tasks on this machine: in this process (one lockstep run per grid point),
    or a pool of ``--workers`` processes (:func:`jaxmanip.study.sweep.run_workers`) taking
    seeds from a shared queue as their lockstep slots free up."""
    from ..study.points import point_runs
    from ..study.sweep import TaskRunner, pool_size

    refine = _sweep_refine(args)
    workers = pool_size(args.workers or 1, groups)
    print(
        f"compiling the local planner (batch {batch}"
        + (f", in each of {workers} processes" if workers > 1 else "")
        + ") ...",
        file=sys.stderr,
        flush=True,
    )
    if workers == 1:
        runner = TaskRunner(cfg, model, points, batch, args.replay, on_compiled, refine=refine)
        for point, seeds in point_runs(groups):  # a freed slot takes the point's next seed
            runner.run(point, seeds, on_result)
    else:
        from ..study.sweep import run_workers

        run_workers(
            cfg.path,
            groups,
            batch,
            workers,
            on_result,
            on_compiled,
            args.replay,
            points,
            refine=refine,
        )


def _print_summary(points, seeds, done) -> None:
    """The sweep's table (Table II rows, or one row per grid point) and its JSON summary line."""
    import json

    from ..study.points import format_points, point_key
    from ..study.report import table

    keys = [(point_key(p), s) for p in points for s in seeds]
    if len(points) == 1:
        print(table([done[k] for k in keys if k in done]))
    else:
        print(format_points(points, seeds, done))
    print(
        json.dumps(
            {
                "seeds": len(seeds),
                "points": len(points),
                "tasks": len(points) * len(seeds),
                "successes": sum(done[k]["success"] for k in keys if k in done),
            }
        )
    )


def cmd_report(args) -> int:
    from ..study.points import format_summary, read_study, summarise

    records = read_study(args.results)
    if args.by is not None and not any(args.by in (r.get("overrides") or {}) for r in records):
        keys = sorted({k for r in records for k in (r.get("overrides") or {})})
        raise JaxmanipError(
            f"--by {args.by}: no record overrides it"
            + (f" (the grid's keys: {', '.join(keys)})" if keys else " (the sweep had no grid)")
        )
    if args.rerun:
        writable_file(args.rerun, "--rerun")
    rows = summarise(records, args.by)
    print(format_summary(rows))
    if args.json:
        writable_file(args.json, "--json")
        _write_json(args.json, {"results": str(args.results), "by": args.by, "groups": rows})
    if args.out:
        from ..viz import parse_size, write_study_figures

        for p in write_study_figures(records, args.out, size=parse_size(args.size)).values():
            print(p)
    if args.rerun:
        from ..viz import record_study

        record_study(records, args.rerun)
        print(f"recording written to {args.rerun}", file=sys.stderr)
    return 0
