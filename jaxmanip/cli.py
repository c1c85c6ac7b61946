"""Command line: ``jaxmanip COMMAND``: grasp, goal, plan, sweep, report, check, replay, show, figures.

Bad input (a config, model or plan file, an option) prints one line ``jaxmanip: error: ...`` on
stderr and exits with status 2; no traceback. Heavy imports happen inside the commands.
"""

from __future__ import annotations

import argparse
import sys

from .errors import JaxmanipError, writable_file


def _x64():
    import jax

    jax.config.update("jax_enable_x64", True)


def cmd_grasp(args) -> int:
    _x64()
    from .config import load_config, load_model

    cfg = load_config(args.config)
    model = load_model(cfg)
    from .grasp import format_grasp, initial_grasp

    g = initial_grasp(cfg, model)
    print(format_grasp(g, model, cfg))
    return 0 if g.feasible else 1


def cmd_goal(args) -> int:
    _x64()
    cfg, model = _load(args)
    from .goal import format_goal, goal_grasp, summary

    s = summary(goal_grasp(cfg, model), model)
    print(f"static grasp at the goal  ({cfg.path})")
    print(format_goal(s, cfg))
    return 0 if s["feasible"] else 1


def _load(args):
    from .config import load_config, load_model

    cfg = load_config(args.config)
    return cfg, load_model(cfg)


def cmd_plan(args) -> int:
    if args.seed < 0:
        raise JaxmanipError(f"--seed must be >= 0, got {args.seed}")
    if args.refine:
        _refine_settings(args)  # bad refinement options fail before anything compiles
    if args.out:
        writable_file(args.out, "--out")
    if args.rerun:
        writable_file(args.rerun, "--rerun")
    _x64()
    cfg, model = _load(args)
    from .report import table
    from .tree import Planner

    print(f"compiling the local planner for {cfg.path} ...", file=sys.stderr, flush=True)
    planner = Planner(cfg, model, batch=1)
    print(
        f"compiled in {planner.compile_s:.1f} s; planning seed {args.seed}",
        file=sys.stderr,
        flush=True,
    )
    progress = _PlanProgress(planner, cfg.planner.max_iterations)
    (res,) = planner.run([args.seed], on_step=lambda live, queued: progress.tick())
    progress.close()
    print(table([res.counts()]))
    if not res.success:
        from .report import format_diagnosis

        print(format_diagnosis(res.diagnosis(), cfg), file=sys.stderr)
        return 1
    print("mode sequence: " + " -> ".join(res.mode_sequence))
    if args.out or args.rerun or args.refine:
        from .planfile import plan_arrays, write_plan

        arrays = plan_arrays(res, cfg, model)
    if args.refine:
        from .planfile import as_plan

        arrays, info, before, after = _refine_and_check(
            as_plan(arrays), args, None, cfg=planner.cfg, model=model
        )
        print(_refine_line(info))
        print(_margin_line("planned", before))
        print(_margin_line("refined", after))
    if args.out:
        write_plan(args.out, arrays)
        print(f"plan written to {args.out}")
    if args.rerun:
        from .viz import record_plan

        record_plan(arrays, args.rerun, cfg=cfg, model=model)
        print(f"rerun recording written to {args.rerun}")
    return 1 if args.refine and not after["ok"] else 0  # refined: checked (exit 1 as check)


class _PlanProgress:
    """Candidates tried, subgoals and elapsed time of one search on stderr: rewritten in place
    on a terminal, otherwise a line at the first batched call and then every 5 s."""

    def __init__(self, planner, max_iterations: int):
        import time

        self.planner, self.max = planner, max_iterations
        self.tty = sys.stderr.isatty()
        self.last = time.perf_counter() - 10.0  # the first call shows
        self.shown = False

    def tick(self):
        import time

        now = time.perf_counter()
        if not self.tty and now - self.last < 5.0:
            return
        self.last = now
        for t in self.planner.live():
            msg = (
                f"candidates {t['candidates']}/{self.max}  subgoals {t['subgoals']}  "
                f"elapsed {t['elapsed_s']:.0f} s"
            )
            print(
                ("\r  " if self.tty else "  ") + msg,
                end="" if self.tty else "\n",
                file=sys.stderr,
                flush=True,
            )
            self.shown = True

    def close(self):
        if self.tty and self.shown:
            print(file=sys.stderr)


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
    """Persistent XLA compilation cache in ``folder`` (created), for this process and the
    worker processes it starts (they inherit the variable); before anything compiles."""
    import os

    import jax

    from .errors import writable_folder

    path = writable_folder(folder, "--cache")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = str(path.resolve())
    jax.config.update("jax_compilation_cache_dir", str(path.resolve()))


def cmd_sweep(args) -> int:
    import json
    from pathlib import Path

    seeds = parse_seeds(args.seeds)
    if args.batch is not None and args.batch < 1:
        raise JaxmanipError(f"--batch must be >= 1, got {args.batch}")
    if args.workers is not None and args.workers < 1:
        raise JaxmanipError(f"--workers must be >= 1, got {args.workers}")
    if args.address is not None and args.engine != "ray":
        raise JaxmanipError("--address needs --engine ray")
    refine = None
    if args.refine:
        if args.engine == "ray":
            raise JaxmanipError("--refine needs --engine local")
        # seeded per record by the plan's seed (TaskRunner)
        refine = (args.refine_batch, _refine_settings(argparse.Namespace(**vars(args), seed=0)))
    if args.engine == "ray":
        from .engines import require_ray

        require_ray()  # a missing Ray is an error now, not after compiling
    if args.replay:
        from .replay import _mujoco

        _mujoco()  # a missing MuJoCo is an error now, not after the first plan
    out = Path(args.out)
    writable_file(args.out, "--out")
    if out.exists() and out.stat().st_size > 0 and not args.resume:
        raise JaxmanipError(
            f"--out {out} exists; pass --resume to continue it or choose another file"
        )
    cfg, model = _load(args)
    from .study import grid, point_key, task_groups

    points = grid(cfg, args.set or [], args.tasks)  # every point validated before planning
    done: dict = {}
    if out.exists() and out.stat().st_size > 0:
        from .sweep import read_results

        done = read_results(out)
    _x64()
    if args.cache is not None:
        _use_compilation_cache(args.cache)
    import jax

    from .report import table
    from .sweep import TaskRunner, append_result

    # lockstep batches pay on a GPU; on the CPU one tree at a time was fastest (bench/)
    default_batch = 1 if jax.default_backend() == "cpu" else 16
    batch = max(1, min(args.batch or default_batch, len(seeds)))
    groups = task_groups(points, seeds, batch, set(done))
    n_todo = sum(len(g) for _, g in groups)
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

        if args.engine == "ray":
            from .engines import run_ray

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
                + (
                    f", {info['lost']} tasks planned again after a lost worker"
                    if info["lost"]
                    else ""
                ),
                file=sys.stderr,
            )
        else:
            workers = min(args.workers or 1, len(groups))
            print(
                f"compiling the local planner (batch {batch}"
                + (f", in each of {workers} processes" if workers > 1 else "")
                + ") ...",
                file=sys.stderr,
                flush=True,
            )
            if workers == 1:
                runner = TaskRunner(
                    cfg, model, points, batch, args.replay, on_compiled, refine=refine
                )
                for point, group in groups:
                    runner.run(point, group, on_result)
            else:
                from .sweep import run_workers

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
        progress.close()
    keys = [(point_key(p), s) for p in points for s in seeds]
    if len(points) == 1:
        print(table([done[k] for k in keys if k in done]))
    else:
        from .study import format_points

        print(format_points(points, seeds, done))
    print(
        json.dumps(
            {
                "seeds": len(seeds),
                "points": len(points),
                "tasks": total,
                "successes": sum(done[k]["success"] for k in keys if k in done),
            }
        )
    )
    return 0


def _refine_settings(args):
    """RefineSettings from the refinement options (:func:`_refine_options`), seeded by --seed."""
    from .refine import RefineSettings

    if args.iterations < 0:
        raise JaxmanipError(f"--iterations must be >= 0, got {args.iterations}")
    if args.refine_batch < 3:
        raise JaxmanipError(f"--refine-batch must be >= 3, got {args.refine_batch}")
    seed = args.seed
    if seed < 0:
        raise JaxmanipError(f"--seed must be >= 0, got {seed}")
    if args.plate_margin is not None and args.plate_margin < 0:
        raise JaxmanipError(f"--plate-margin must be >= 0, got {args.plate_margin}")
    return RefineSettings(
        iterations=args.iterations,
        seed=seed,
        durations=not args.fixed_durations,
        plate_margin=args.plate_margin,
    )


def _refine_line(info: dict) -> str:
    """One summary line of a refinement: cost, edges and duration before -> after."""
    pct = 100.0 * (1.0 - info["cost_after"] / info["cost_before"]) if info["cost_before"] else 0.0
    return (
        f"refined: cost {info['cost_before']:.4g} -> {info['cost_after']:.4g} "
        f"(-{pct:.1f} %), edges {info['edges_before']} -> {info['edges_after']}, duration "
        f"{info['duration_before']:.2f} -> {info['duration_after']:.2f} s; {info['iterations']} "
        f"iterations, {info['calls']} REACHABLE calls, {info['time_s']:.1f} s"
        + ("" if info["changed"] else " (nothing better found: the input path is kept)")
    )


def _margin_line(name: str, m: dict) -> str:
    f = lambda v, fmt: "-" if v is None else format(v, fmt)  # noqa: E731
    return (
        f"{name}: check {'passes' if m['ok'] else 'FAILS'}; worst margins: cone "
        f"{f(m['cone_N'], '.3g')} N, plate {f(m['plate'], '.3f')}, joint limit "
        f"{f(m['joint_rad'], '.3f')} rad, torque {f(m['torque'], '.3f')}"
    )


def _refine_and_check(plan, args, source, refiner=None, cfg=None, model=None):
    """Refine a read plan with progress on stderr; check the input and the output
    (check_plan); returns (arrays, info, margins before, margins after)."""
    from .check import check_plan
    from .planfile import as_plan
    from .refine import Refiner, margins, refined_arrays

    settings = _refine_settings(args)
    if refiner is None:
        if cfg is None:
            from .planfile import plan_model

            cfg, model = plan_model(plan)
        print(
            f"compiling the local planner for refinement (batch {args.refine_batch}) ...",
            file=sys.stderr,
            flush=True,
        )
        refiner = Refiner(cfg, model, batch=args.refine_batch)
        print(f"compiled in {refiner.compile_s:.1f} s", file=sys.stderr, flush=True)

    def on_iteration(it, best):
        print(f"  iteration {it + 1}/{settings.iterations}: cost {best:.4g}", file=sys.stderr,
              flush=True)  # fmt: skip

    path, info = refiner.refine(plan, settings, on_iteration=on_iteration)
    arrays = refined_arrays(plan, path, info, source)
    before = margins(check_plan(plan))
    checks = check_plan(as_plan(arrays))
    after = margins(checks)
    if before["ok"] and not after["ok"]:  # never worse: the input path, which passes
        from .refine import path_of_plan

        failed = [c.name for c in checks if not c.ok]
        print(
            f"jaxmanip: the refined plan fails check ({', '.join(failed)}); keeping the input path",
            file=sys.stderr,
        )
        path = path_of_plan(plan, refiner.W)
        info.update(
            changed=False,
            cost_after=path.cost,
            edges_after=path.n_edges,
            duration_after=path.duration,
            rejected_by_check=failed,
        )
        after = before
    info["margins_before"], info["margins_after"] = before, after
    arrays = refined_arrays(plan, path, info, source)  # meta with the margins
    return arrays, info, before, after


def cmd_refine(args) -> int:
    from pathlib import Path

    from .planfile import read_plan, write_plan

    writable_file(args.out, "--out")
    _refine_settings(args)  # bad options fail before anything compiles
    plan = read_plan(args.plan)
    _x64()
    arrays, info, before, after = _refine_and_check(plan, args, Path(args.plan).name)
    print(_refine_line(info))
    print(_margin_line("input", before))
    print(_margin_line("refined", after))
    write_plan(args.out, arrays)
    print(f"refined plan written to {args.out}")
    return 0 if after["ok"] else 1


def cmd_check(args) -> int:
    from .planfile import read_plan

    plan = read_plan(args.plan)
    from .check import check_plan

    checks = check_plan(plan)
    for c in checks:
        print(c.line())
    failed = [c for c in checks if not c.ok]
    print(f"{len(checks) - len(failed)} passed, {len(failed)} failed")
    return 1 if failed else 0


def cmd_replay(args) -> int:
    from .planfile import plan_model, read_plan
    from .replay import (
        Perturbation,
        format_edges,
        format_report,
        format_robustness,
        parse_perturbation,
        replay,
        robustness,
    )

    plan = read_plan(args.plan)
    if args.config:
        from .config import load_config

        settings = load_config(args.config).replay
    else:
        settings = plan_model(plan)[0].replay
    pert = parse_perturbation(args.perturb) if args.perturb else Perturbation()
    if args.robustness is not None:
        if args.robustness < 1:
            raise JaxmanipError(f"--robustness must be >= 1, got {args.robustness}")
        if args.perturb:
            raise JaxmanipError(
                "--perturb and --robustness exclude each other (--robustness draws its own)"
            )
        if args.rerun:
            raise JaxmanipError("--rerun records one replay: leave out --robustness")
    if args.seed < 0:
        raise JaxmanipError(f"--seed must be >= 0, got {args.seed}")
    for path, what in ((args.json, "--json"), (args.rerun, "--rerun")):
        if path:
            writable_file(path, what)
    if args.robustness is not None:

        def on_run(r, row):
            print(
                f"  run {r + 1}/{args.robustness}: {'ok  ' if row['within_robust'] else 'FAIL'} "
                f"{row['pos_err_final'] * 1e3:.2f} mm / {row['rot_err_final_deg']:.2f} deg"
                f"{' DROPPED' if row['dropped'] else ''}  ("
                + ",".join(f"{k}={v:.3g}" for k, v in row["perturbation"].items())
                + ")",
                file=sys.stderr,
                flush=True,
            )

        rob = robustness(plan, settings, args.robustness, args.seed, on_run=on_run)
        print(format_robustness(rob))
        if args.json:
            _write_json(args.json, {"plan": str(args.plan), "robustness": rob})
        return 0 if rob["fraction"] >= settings.robust_fraction else 1
    rep, trace = replay(plan, settings, pert, seed=args.seed)
    print(format_edges(rep))
    if not pert.is_nominal():
        print(f"perturbation: {pert.spec()}")
    print(format_report(rep))
    if args.json:
        _write_json(args.json, {"plan": str(args.plan), **rep})
    if args.rerun:
        from .viz import record_replay

        record_replay(plan, trace, rep, args.rerun)
        print(f"recording written to {args.rerun}", file=sys.stderr)
    return 0 if rep["within"] else 1


def _write_json(path: str, obj) -> None:
    """Write ``obj`` as JSON atomically (NaN written as null)."""
    import json
    import math

    from .files import atomic_open

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    with atomic_open(path, "w") as f:
        json.dump(clean(obj), f, indent=1)


def cmd_report(args) -> int:
    from .study import format_summary, read_study, summarise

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
        from .viz import parse_size, write_study_figures

        for p in write_study_figures(records, args.out, size=parse_size(args.size)).values():
            print(p)
    if args.rerun:
        from .viz import record_study

        record_study(records, args.rerun)
        print(f"recording written to {args.rerun}", file=sys.stderr)
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit status 2."""

    def error(self, message):
        print(f"{self.prog}: error: {message} (see {self.prog.split()[0]} --help)", file=sys.stderr)
        sys.exit(2)


def _has_display() -> bool:
    import os

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def cmd_show(args) -> int:
    from pathlib import Path

    from .planfile import read_plan

    plan = read_plan(args.plan)
    if args.rerun:
        writable_file(args.rerun, "--rerun")
    _x64()
    from .viz import ViewerUnavailable, record_plan

    if args.rerun:
        record_plan(plan, args.rerun)
        print(f"rerun recording written to {args.rerun}")
        return 0
    if _has_display():
        try:
            record_plan(plan, None, spawn=True)
            print("plan sent to the rerun viewer")
            return 0
        except ViewerUnavailable as e:
            print(f"jaxmanip: cannot start the rerun viewer ({e}); saving instead", file=sys.stderr)
    out = Path(args.plan).with_suffix(".rrd")
    writable_file(str(out), "recording")
    record_plan(plan, out)
    print(f"rerun recording written to {out}; view it with: rerun {out}")
    return 0


def cmd_figures(args) -> int:
    from .planfile import read_plan
    from .viz import parse_size

    size = parse_size(args.size)
    plan = read_plan(args.plan)
    _x64()
    from .viz import write_figures

    paths = write_figures(plan, args.out, size=size)
    if args.replay:
        import json
        from pathlib import Path

        try:
            report = json.loads(Path(args.replay).read_text())
        except (OSError, ValueError) as e:
            raise JaxmanipError(
                f"--replay {args.replay}: not a readable replay JSON ({e})"
            ) from None
        if not isinstance(report, dict) or "series" not in report:
            raise JaxmanipError(
                f"--replay {args.replay}: not a replay report (write one with jaxmanip replay "
                "PLAN --json FILE)"
            )
        from .viz import replay_figure

        paths["replay"] = Path(args.out) / "replay.png"
        replay_figure(plan, report, paths["replay"], size=size)
    for p in paths.values():
        print(f"{p}")
    return 0


def _refine_options(p, prefix: str = "") -> None:
    """The refinement options shared by refine, plan --refine and sweep --refine."""
    p.add_argument(
        "--iterations",
        type=int,
        default=10,
        help=prefix + "optimiser iterations at most (default 10; 0: shortcuts only)",
    )
    p.add_argument(
        "--refine-batch",
        type=int,
        default=7,
        help=prefix + "edges per batched REACHABLE call: the path and (batch - 1) // 2 "
        "antithetic perturbation pairs (default 7)",
    )
    p.add_argument(
        "--fixed-durations",
        action="store_true",
        help=prefix + "keep every edge's duration (default: durations within trajectory.dT_range "
        "are optimised too)",
    )
    p.add_argument(
        "--plate-margin",
        type=float,
        default=None,
        metavar="M",
        help=prefix + "every new edge keeps its contacts M metres inside the plate edges "
        "(default: the plan's contact.plate_margin)",
    )


TASK_CONFIG = "task config TOML (default: the paper's task)"


def _config_option(p, help: str = TASK_CONFIG) -> None:
    """The ``--config PATH`` option of a command (one definition for all of them)."""
    p.add_argument("--config", default=None, help=help)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jaxmanip", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    g = sub.add_parser("grasp", help="solve and print the initial grasp and its statics")
    _config_option(g)
    g.set_defaults(func=cmd_grasp)
    gl = sub.add_parser(
        "goal",
        help="whether the goal pose admits a static grasp (exit 1 when none of the postures "
        "tried holds it)",
    )
    _config_option(gl)
    gl.set_defaults(func=cmd_goal)
    p_plan = sub.add_parser(
        "plan", help="plan one seed on a task (default: the paper's) and print its Table II row"
    )
    _config_option(p_plan)
    p_plan.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p_plan.add_argument("--out", default=None, help="write the plan file (.npz) here")
    p_plan.add_argument("--rerun", default=None, help="write a rerun recording (.rrd) here")
    p_plan.add_argument(
        "--refine",
        action="store_true",
        help="refine the plan (jaxmanip refine, seeded by --seed) before writing it",
    )
    _refine_options(p_plan, "with --refine: ")
    p_plan.set_defaults(func=cmd_plan)
    sw = sub.add_parser(
        "sweep",
        help="plan many seeds, over a grid of config overrides too; one JSON line per task",
    )
    _config_option(sw)
    sw.add_argument("--seeds", required=True, help="START:STOP, N, or N,M,...")
    sw.add_argument(
        "--batch",
        type=int,
        default=None,
        help="trees grown in lockstep per process (default 1 on a CPU, 16 on a GPU)",
    )
    sw.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes (or Ray workers), each with its own compiled planner, taking tasks from "
        "a shared queue (default 1; with --engine ray, one per CPU of the cluster)",
    )
    sw.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="KEY=V1,V2,...",
        help="a grid axis over any config key (repeatable: the grid is the product), e.g. "
        "--set task.goal_angle_deg=10,30,50 --set contact.friction=0.4,0.5",
    )
    sw.add_argument(
        "--tasks",
        default=None,
        metavar="random:N[:SEED]",
        help="N random goals drawn from the config's [tasks] ranges, as grid points",
    )
    sw.add_argument(
        "--engine",
        choices=("local", "ray"),
        default="local",
        help="local: a process pool on this machine (default); ray: Ray tasks on a Ray cluster",
    )
    sw.add_argument(
        "--address",
        default=None,
        help="with --engine ray: the cluster to join (e.g. ray://head:10001 or auto); default a "
        "local Ray instance started for the sweep",
    )
    sw.add_argument(
        "--out", required=True, help="results file (.jsonl), appended as each seed finishes"
    )
    sw.add_argument("--resume", action="store_true", help="skip the seeds already in --out")
    sw.add_argument(
        "--replay",
        action="store_true",
        help="replay each successful plan in MuJoCo (jaxmanip replay) and add its figures to "
        "the seed's record and a replay column to the table",
    )
    sw.add_argument(
        "--cache",
        default=None,
        metavar="DIR",
        help="persistent compilation cache: a later sweep of the same task loads the compiled "
        "planner from DIR; with --workers the first process compiles, the others load it",
    )
    sw.add_argument(
        "--refine",
        action="store_true",
        help="refine each successful plan (jaxmanip refine, seeded by its seed); its record "
        "gains cost, edges and duration before and after under 'refine'",
    )
    _refine_options(sw, "with --refine: ")
    sw.set_defaults(func=cmd_sweep)
    ck = sub.add_parser(
        "check", help="re-verify a plan file from its samples and the model it names"
    )
    ck.add_argument("plan", help="plan file (.npz)")
    ck.set_defaults(func=cmd_check)
    rf = sub.add_parser(
        "refine",
        help="shorten and cheapen a plan with the batched local planner: shortcuts, then its "
        "subgoals and durations optimised (Adam); a normal plan file, checked",
    )
    rf.add_argument("plan", help="plan file (.npz)")
    rf.add_argument("--out", required=True, help="write the refined plan file (.npz) here")
    rf.add_argument("--seed", type=int, default=0, help="seed of the perturbations (default 0)")
    _refine_options(rf)
    rf.set_defaults(func=cmd_refine)
    sh = sub.add_parser(
        "show",
        help="the plan's rerun recording: tree, Gauss map, hand and object animated, plots",
    )
    sh.add_argument("plan", help="plan file (.npz)")
    sh.add_argument(
        "--rerun",
        default=None,
        help="write the recording (.rrd) here; without it, open the rerun viewer when a display "
        "is available, else write PLAN.rrd beside the plan",
    )
    sh.set_defaults(func=cmd_show)
    rpt = sub.add_parser(
        "report",
        help="a study's results: success rate with its 95 %% interval, times, candidates and "
        "reasons per grid point; figures (capability map, times, reasons)",
    )
    rpt.add_argument("results", help="results file of jaxmanip sweep (.jsonl)")
    rpt.add_argument(
        "--by", default=None, metavar="KEY", help="group by this grid key instead of per point"
    )
    rpt.add_argument(
        "--out", default=None, help="folder for capability.png, times.png, reasons.png"
    )
    rpt.add_argument("--size", default="1200x900", help="WIDTHxHEIGHT of the PNGs")
    rpt.add_argument("--rerun", default=None, help="write a rerun recording (.rrd) here")
    rpt.add_argument("--json", default=None, help="write the per-group figures here")
    rpt.set_defaults(func=cmd_report)
    rp = sub.add_parser(
        "replay",
        help="execute a plan in MuJoCo (an independent physics engine) and report how it tracks; "
        "exit 1 outside the [replay] tolerances",
    )
    rp.add_argument("plan", help="plan file (.npz)")
    _config_option(rp, "take the [replay] section from this config (default: the plan's own)")
    rp.add_argument("--json", default=None, help="write the figures (per edge, at the goal) here")
    rp.add_argument(
        "--rerun", default=None, help="write a recording of the replay over the plan (.rrd) here"
    )
    rp.add_argument(
        "--perturb",
        default=None,
        metavar="SPEC",
        help="model error in the simulator, e.g. friction=0.8,mass=1.1,radii=1.02,"
        "torque_noise=0.05,pose=0.002 (factors, a noise level, an offset in m)",
    )
    rp.add_argument(
        "--robustness",
        type=int,
        default=None,
        metavar="N",
        help="N replays under perturbations drawn from the [replay] ranges; exit 0 when at "
        "least replay.robust_fraction of them are within the robust tolerances",
    )
    rp.add_argument(
        "--seed", type=int, default=0, help="seed of the noise and of --robustness (default 0)"
    )
    rp.set_defaults(func=cmd_replay)
    fg = sub.add_parser(
        "figures",
        help="static PNGs: tree.png (Fig. 8), gauss.png (Fig. 9), hand.png (Fig. 10), timeseries.png",
    )
    fg.add_argument("plan", help="plan file (.npz)")
    fg.add_argument("--out", required=True, help="folder for the PNGs (created if missing)")
    fg.add_argument(
        "--replay",
        default=None,
        metavar="JSON",
        help="also replay.png from a replay report of this plan (jaxmanip replay PLAN --json JSON)",
    )
    fg.add_argument(
        "--size",
        default="1200x900",
        help="WIDTHxHEIGHT of every figure in pixels (default 1200x900)",
    )
    fg.set_defaults(func=cmd_figures)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from .xla_flags import apply_cpu_defaults

    apply_cpu_defaults()  # before any JAX computation: XLA reads its flags once
    try:
        return args.func(args)
    except JaxmanipError as e:
        print(f"jaxmanip: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxmanip: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
