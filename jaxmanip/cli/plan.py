"""The planning commands: ``grasp``, ``goal``, ``plan``, ``refine``, ``check``.

Each ``validate_*`` checks a command's options before JAX is set up (:func:`jaxmanip.cli.main`
calls it first); each ``cmd_*`` runs the command and returns its exit status.
"""

from __future__ import annotations

import sys

from ..errors import JaxmanipError, writable_file


def load_task(args):
    """(config, hand model) of ``--config`` (the paper's task without it), with the search
    of ``--search`` (:func:`jaxmanip.config.with_search`)."""
    from ..config import load_config, load_model, with_search

    cfg = with_search(load_config(args.config), getattr(args, "search", "config"))
    return cfg, load_model(cfg)


def cmd_grasp(args) -> int:
    cfg, model = load_task(args)
    from ..planning.grasp import format_grasp
    from ..planning.task import task_from_config

    task = task_from_config(cfg, model)  # resolved once: the grasp and the position shown
    print(format_grasp(task.grasp, model, cfg, x0=task.x0))
    return 0 if task.grasp.feasible else 1


def cmd_goal(args) -> int:
    cfg, model = load_task(args)
    from ..planning.goal import format_goal, goal_grasp, summary

    s = summary(goal_grasp(cfg, model), model)
    print(f"static grasp at the goal  ({cfg.path})")
    print(format_goal(s, cfg))
    return 0 if s["feasible"] else 1


def validate_plan(args) -> None:
    """Bad options of ``plan`` fail here, before anything compiles."""
    if args.seed < 0:
        raise JaxmanipError(f"--seed must be >= 0, got {args.seed}")
    if args.refine:
        refine_settings(args)
    if args.out:
        writable_file(args.out, "--out")
    if args.rerun:
        writable_file(args.rerun, "--rerun")


def cmd_plan(args) -> int:
    cfg, model = load_task(args)
    from ..planning.planners import make_planner
    from ..study.report import table

    print(
        f"compiling the local planner for {cfg.path} ({cfg.planner.search} search) ...",
        file=sys.stderr,
        flush=True,
    )
    planner = make_planner(cfg, model, batch=1)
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
        from ..study.report import format_diagnosis

        print(format_diagnosis(res.diagnosis(), cfg), file=sys.stderr)
        return 1
    _print_plan(res, cfg)
    if args.out or args.rerun or args.refine:
        from ..io.planfile import plan_arrays, write_plan

        arrays = plan_arrays(res, cfg, model)
    if args.refine:
        from ..io.planfile import as_plan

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
        from ..viz import record_plan

        record_plan(arrays, args.rerun, cfg=cfg, model=model)
        print(f"rerun recording written to {args.rerun}")
    return 1 if args.refine and not after["ok"] else 0  # refined: checked (exit 1 as check)


def _print_plan(res, cfg) -> None:
    """A found plan's lines after Table II's row: the mode sequence, the object-path search's
    waypoints, finger gaiting's relocations."""
    print("mode sequence: " + " -> ".join(res.mode_sequence))
    if res.path_search is not None:
        from ..study.report import format_path_search

        print(format_path_search(res.path_search))
    if cfg.planner.gaiting:
        from ..planning.search_tree import EdgeKind

        regrasps = res.tried(EdgeKind.REGRASP)
        made = sum(r.node >= 0 for r in regrasps)
        print(
            f"finger gaiting: {res.relocations} relocations on the path (F: the finger lifted); "
            f"{made} of {len(regrasps)} regrasps tried were made in the tree"
        )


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


def refine_settings(args):
    """RefineSettings from the refinement options (:func:`jaxmanip.cli.parser.
    refine_options`), seeded by --seed."""
    from ..planning.refine import RefineSettings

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


def _refine_line(info) -> str:
    """One summary line of a refinement (:class:`jaxmanip.planning.refine.RefineInfo`): cost, edges and
    duration before -> after."""
    pct = 100.0 * (1.0 - info.cost_after / info.cost_before) if info.cost_before else 0.0
    return (
        f"refined: cost {info.cost_before:.4g} -> {info.cost_after:.4g} "
        f"(-{pct:.1f} %), edges {info.edges_before} -> {info.edges_after}, duration "
        f"{info.duration_before:.2f} -> {info.duration_after:.2f} s; {info.iterations} "
        f"iterations, {info.calls} REACHABLE calls, {info.time_s:.1f} s"
        + ("" if info.changed else " (nothing better found: the input path is kept)")
    )


def _margin_line(name: str, m: dict) -> str:
    f = lambda v, fmt: "-" if v is None else format(v, fmt)  # noqa: E731
    return (
        f"{name}: check {'passes' if m['ok'] else 'FAILS'}; worst margins: cone "
        f"{f(m['cone_N'], '.3g')} N, plate {f(m['plate'], '.3f')}, joint limit "
        f"{f(m['joint_rad'], '.3f')} rad, torque {f(m['torque'], '.3f')}"
    )


def _refine_and_check(plan, args, source, cfg=None, model=None):
    """Refine a read plan with progress on stderr, checked (:meth:`jaxmanip.planning.refine.Refiner.
    refine`: a refined plan that fails check where the input passed is dropped); returns
    (arrays, info, margins before, margins after)."""
    from ..planning.refine import Refiner

    settings = refine_settings(args)
    if cfg is None:
        from ..io.planfile import plan_model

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

    r = refiner.refine(plan, settings, on_iteration=on_iteration, source=source)
    if r.info.rejected_by_check:
        print(
            f"jaxmanip: the refined plan fails check ({', '.join(r.info.rejected_by_check)}); "
            "keeping the input path",
            file=sys.stderr,
        )
    return r.arrays, r.info, r.info.margins_before, r.info.margins_after


def validate_refine(args) -> None:
    """Bad options of ``refine`` fail here, before anything compiles."""
    writable_file(args.out, "--out")
    refine_settings(args)


def cmd_refine(args) -> int:
    from pathlib import Path

    from ..io.planfile import read_plan, write_plan

    plan = read_plan(args.plan)
    arrays, info, before, after = _refine_and_check(plan, args, Path(args.plan).name)
    print(_refine_line(info))
    print(_margin_line("input", before))
    print(_margin_line("refined", after))
    write_plan(args.out, arrays)
    print(f"refined plan written to {args.out}")
    return 0 if after["ok"] else 1


def cmd_check(args) -> int:
    from ..io.planfile import read_plan

    plan = read_plan(args.plan)
    from ..check import check_plan

    checks = check_plan(plan)
    for c in checks:
        print(c.line())
    failed = [c for c in checks if not c.ok]
    print(f"{len(checks) - len(failed)} passed, {len(failed)} failed")
    return 1 if failed else 0
