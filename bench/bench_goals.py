"""The search on goals other than the paper's: success and time per search option.

    python bench/bench_goals.py --quick            # 8 goals: paper, defaults
    python bench/bench_goals.py                    # 64 goals: paper, defaults (issue 22's suite)
    python bench/bench_goals.py --variants "paper,partial 0.3" --goals 12 --suite-seed 7
    python bench/bench_goals.py --variants ceiling --only-failed defaults --first 6 --resume

A suite of random goals (:func:`jaxmanip.study.tasks.random_goals`, suite seed 0: axis uniform on the
sphere, angle 10-60 deg, each translation component within +-3 cm; everything else the paper's
config) is planned once per variant, a variant being a set of ``[planner]`` / ``[trajectory]``
overrides (:data:`VARIANTS`); planner seed = goal index. Each process compiles one planner and
moves it from task to task with ``Planner.set_task`` (a planner per shape key: a variant that
changes ``planner.slip_targets`` or ``planner.capacity`` compiles its own). Every plan found is
written and checked by ``jaxmanip.check.check_plan``; every failure keeps its diagnosis (why
the run stopped, the closest node, the static grasp at the goal). Records go to
``bench/results/goals.jsonl`` as they finish (``--resume`` skips those already there); the
summary goes to RESULTS.md. The paper task (8 seeds) runs beside, for the time ratio.
"""

from __future__ import annotations

import signal
import statistics
import sys
import tempfile
from pathlib import Path

import _harness as H

# Each variant: config overrides on top of the paper's config. The paper's algorithm first.
VARIANTS = {
    "paper": {},
    "random dT": {"trajectory.random_dT": True},
    "bias 0.2": {"planner.goal_bias": 0.2},
    "steer 0.04 + bias 0.2": {"planner.steer_step": 0.04, "planner.goal_bias": 0.2},
    "steer 0.04 + bias 0.2 + geodesic 45": {
        "planner.steer_step": 0.04,
        "planner.goal_bias": 0.2,
        "planner.sampling": "geodesic",
        "planner.angle_range_deg": 45.0,
    },
    "partial 0.3": {"planner.partial_extension": 0.3},
    "partial 0.3 + bias 0.2": {"planner.partial_extension": 0.3, "planner.goal_bias": 0.2},
    "partial 0.3 + steer 0.04 + bias 0.2": {
        "planner.partial_extension": 0.3,
        "planner.steer_step": 0.04,
        "planner.goal_bias": 0.2,
    },
    "partial 0.3 + slip 5": {"planner.partial_extension": 0.3, "planner.slip_targets": 5},
    "partial 0.3 + slip 5 + margin 0.02": {
        "planner.partial_extension": 0.3,
        "planner.slip_targets": 5,
        "planner.margin_weight": 0.02,
    },
    "partial 0.1 + slip 5": {"planner.partial_extension": 0.1, "planner.slip_targets": 5},
    "partial 0.3 + slip 9": {"planner.partial_extension": 0.3, "planner.slip_targets": 9},
    "partial 0.3 + slip 5 at 0.8": {
        "planner.partial_extension": 0.3,
        "planner.slip_targets": 5,
        "planner.slip_target_radius": 0.8,
    },
    "partial 0.3 + slip 5 + recentre 0.3": {
        "planner.partial_extension": 0.3,
        "planner.slip_targets": 5,
        "planner.recentre_margin": 0.3,
    },
    # what a far larger budget reaches: the defaults with 5x the candidates and 4x the capacity
    "ceiling": {"planner.max_iterations": 5000, "planner.capacity": 2048},
    "margin 0.02": {"planner.margin_weight": 0.02},
    "partial 0.3 + margin 0.02": {"planner.partial_extension": 0.3, "planner.margin_weight": 0.02},
}
# "defaults": what a config that leaves the search keys out gets (PlannerSection's defaults)
VARIANTS["defaults"] = {}
# the object-path search (planner.search = "path") with the other keys at their defaults: the
# tree goes on from its nodes where it fails (planner.path_fallback); "path alone" stops there
VARIANTS["path"] = {"planner.search": "path"}
VARIANTS["path alone"] = {"planner.search": "path", "planner.path_fallback": False}
# the tree with the budget the path search and the tree after it spend at most together
VARIANTS["tree 2x"] = {"planner.max_iterations": 2000}


def overrides(variant: str) -> dict:
    """The config overrides of a variant; "defaults" sets every search key (SEARCH_KEYS) to
    its default, as a config that leaves them out has it; "ceiling" is the defaults with its
    budget raised (so is "tree 2x"); "path" and "path alone" the defaults with the object-path
    search."""
    if variant not in ("defaults", "ceiling", "path", "path alone", "tree 2x"):
        return VARIANTS[variant]
    from jaxmanip.config import search_defaults

    return {**search_defaults(), **VARIANTS[variant]}


QUICK_VARIANTS = FULL_VARIANTS = ("paper", "defaults", "path")
OUT = "goals.jsonl"  # in the records' folder (``_harness.results_dir``)


def _worker(tasks, results, max_iterations):
    H.setup_jax()
    from jaxmanip import check_plan, load_model, plan_arrays, read_plan, write_plan
    from jaxmanip.study.tasks import goal_task, with_overrides

    base = H.paper_config()
    if max_iterations:
        base = with_overrides(base, {"planner.max_iterations": max_iterations})
    model = load_model(base)
    planners: dict = {}  # one compiled planner per shape key (planner.slip_targets, ...)
    tmp = Path(tempfile.mkdtemp(prefix="bench-goals-"))

    def handle(item, say) -> dict:
        variant, index, goal = item
        cfg = with_overrides(base, overrides(variant))
        if goal is not None:  # else the paper's own task, seed = index
            cfg = goal_task(cfg, goal)
        planner = H.planner_for(planners, cfg, model, say)
        (r,) = planner.run([index])
        rec = dict(variant=variant, goal_index=index, goal=goal, **r.record())
        if r.success:
            path = tmp / "plan.npz"
            write_plan(path, plan_arrays(r, planner.cfg, model))
            checks = check_plan(read_plan(path))
            rec["check_failed"] = [c.name for c in checks if not c.ok]
        return rec

    H.serve(tasks, results, handle)


def _key(r: dict) -> tuple:
    return (r["variant"], r["goal_index"], r["goal"] is None)


def _read_done(path: Path) -> dict:
    return {_key(r): r for r in H.read_jsonl(path)}


def summarise(records: list[dict], variants, n_goals: int) -> list[dict]:
    rows = []
    paper_times = [
        r["time_s"]
        for r in records
        if r["goal"] is None and r["variant"] == "paper" and r["success"]
    ]
    paper_median = statistics.median(paper_times) if paper_times else float("nan")
    for v in variants:
        rs = [r for r in records if r["variant"] == v and r["goal"] is not None]
        ok = [r for r in rs if r["success"]]
        fails = [r for r in rs if not r["success"]]
        times = [r["time_s"] for r in rs]
        ptask = [r for r in records if r["variant"] == v and r["goal"] is None]
        no_grasp = sum(
            1 for r in fails if not r["diagnosis"].get("goal_grasp", {}).get("feasible", True)
        )
        stops: dict[str, int] = {}
        for r in fails:
            stops[r["stop"]] = stops.get(r["stop"], 0) + 1
        rows.append(
            dict(
                variant=v,
                goals=len(rs),
                success=len(ok),
                checked=sum(1 for r in ok if not r.get("check_failed")),
                median_time_s=statistics.median(times) if times else float("nan"),
                median_time_ok_s=statistics.median([r["time_s"] for r in ok])
                if ok
                else float("nan"),
                total_time_s=sum(times),
                median_candidates_ok=statistics.median([r["candidates"] for r in ok])
                if ok
                else None,
                direct=sum(1 for r in ok if r["edges"] == 1),
                failures_no_static_grasp=no_grasp,
                failure_stops=stops,
                paper_task=f"{sum(r['success'] for r in ptask)}/{len(ptask)}",
                paper_task_median_s=(
                    statistics.median([r["time_s"] for r in ptask]) if ptask else float("nan")
                ),
                paper_median_s=paper_median,
            )
        )
    return rows


def _top(hist_by_mode: dict, k: int = 3) -> str:
    total: dict[str, int] = {}
    for h in hist_by_mode.values():
        for name, n in h.items():
            if name != "ok":
                total[name] = total.get(name, 0) + n
    return ", ".join(f"{a} {b}" for a, b in sorted(total.items(), key=lambda kv: -kv[1])[:k])


def explained(variants) -> str:
    """The variant whose failures the per-goal table explains: "defaults" when run."""
    return "defaults" if "defaults" in variants else variants[0]


def per_goal(records: list[dict], variants, goals) -> list[list]:
    by = {(r["variant"], r["goal_index"]): r for r in records if r["goal"] is not None}
    who = explained(variants)
    rows = []
    for i, g in enumerate(goals):
        marks = "".join(
            "?" if (v, i) not in by else ("Y" if by[(v, i)]["success"] else "-") for v in variants
        )
        p = by.get((who, i))
        row = [i, f"{g['goal_angle_deg']:.1f} deg",
               f"{1e3 * sum(x * x for x in g['goal_translation']) ** 0.5:.0f} mm", marks]  # fmt: skip
        if p is not None and not p["success"]:
            d = p["diagnosis"]
            gg = d.get("goal_grasp", {})
            c = d["closest"]
            row += [
                (f"{gg['held']}/{gg['starts']}" if gg else "-"),
                f"{1e3 * c['distance_m']:.0f} mm, {c['angle_deg']:.0f} deg",
                _top(d["rejections"]["-> goal"]),
                _top(d["rejections"]["near -> rand"]),
            ]
        else:
            row += ["", "", "", ""]
        rows.append(row)
    return rows


def render(out: dict) -> str:
    m = out["machine"]
    # the variant the per-goal table explains (records before it was named: the first)
    who = out.get("explained", out["variants"][0])
    lines = [
        "### Random goals: success and time per search option",
        "",
        H.machine_line(m, out["mode"]),
        "",
        f"Suite: {out['goals']} random goals (`jaxmanip.study.tasks.random_goals`, suite seed "
        f"{out['suite_seed']}: axis uniform on the sphere, angle 10-60 deg, each translation "
        "component within +-3 cm), the paper's config otherwise, default limits "
        f"(planner.max_iterations = {out['max_iterations']}), planner seed = goal index, "
        f"{out['workers']} processes. `time` is `PlanResult.time_s` (compile excluded); "
        "`checked`: plans passing every `jaxmanip check`; `no static grasp`: failures whose goal "
        "admits no static grasp (`jaxmanip goal`); `paper task`: the paper's goal, seeds 0-7, "
        "with the same options.",
        "",
    ]
    rows = []
    for r in out["rows"]:
        rows.append(
            [
                r["variant"],
                f"{r['success']}/{r['goals']}",
                r["checked"],
                r["direct"],
                H.fmt_time(r["median_time_s"]),
                H.fmt_time(r["median_time_ok_s"]),
                f"{r['total_time_s'] / 60:.1f} min",
                r["median_candidates_ok"] if r["median_candidates_ok"] is not None else "-",
                f"{r['failures_no_static_grasp']}",
                ", ".join(f"{k} {v}" for k, v in r["failure_stops"].items()) or "-",
                r["paper_task"],
                H.fmt_time(r["paper_task_median_s"]),
            ]
        )
    lines.append(
        H.md_table(
            [
                "variant",
                "planned",
                "checked",
                "direct edge",
                "median time",
                "median time (planned)",
                "total",
                "median candidates (planned)",
                "no static grasp",
                "failures stopped by",
                "paper task",
                "paper task median",
            ],
            rows,
        )
    )
    lines.append("")
    lines.append(
        "Per goal: planned (Y) or not (-) per variant in the order above; for the goals the "
        f"`{who}` search does not plan, whether the goal admits a static grasp (start "
        "postures that hold it, of those tried), how close its tree came, and the first failing "
        "checks most often met, over every mode, on the edges to the goal and on the candidate "
        "edges."
    )
    lines.append("")
    lines.append(H.md_table(
        ["goal", "angle", "translation", "planned", "static grasp", f"closest ({who})",
         f"edges -> goal ({who})", f"candidate edges ({who})"],
        out["per_goal"],
    ))  # fmt: skip
    lines.append("")
    lines.append(
        "Overrides per variant: "
        + "; ".join(
            f"`{v}`: " + (", ".join(f"{k} = {x}" for k, x in overrides(v).items()) or "none")
            for v in out["variants"]
        )
    )
    return "\n".join(lines)


def main() -> int:
    ap = H.arguments(__doc__.split("\n")[0], quick="8 goals")
    ap.add_argument("--goals", type=int, default=None)
    ap.add_argument("--suite-seed", type=int, default=0)
    ap.add_argument("--variants", default=None, help="comma-separated names of VARIANTS")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--paper-seeds", type=int, default=8)
    ap.add_argument("--max-iterations", type=int, default=None, help="override (exploration only)")
    ap.add_argument("--out", default=None, help=f"records (default: {OUT} in the records' folder)")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--first", type=int, default=None, help="with --only-failed: its first N")
    ap.add_argument(
        "--only-failed",
        default=None,
        metavar="VARIANT",
        help="plan only the goals VARIANT failed (its records in --out; for the ceiling)",
    )
    ap.add_argument(
        "--report", action="store_true", help="plan nothing: summarise the records in --out"
    )
    args = H.parse(ap, render=render)
    # a SIGTERM runs the finally below (the workers stopped), as Ctrl-C does
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    n_goals = args.goals or (8 if args.quick else 64)
    variants = (
        args.variants.split(",")
        if args.variants
        else list(QUICK_VARIANTS if args.quick else FULL_VARIANTS)
    )
    for v in variants:
        if v not in VARIANTS:
            sys.exit(f"bench_goals: unknown variant {v!r} (one of {', '.join(VARIANTS)})")
    H.setup_jax()
    machine = H.machine("float64")
    from jaxmanip.study.tasks import random_goals

    goals = random_goals(n_goals, args.suite_seed)
    out_path = Path(args.out) if args.out else H.results_dir() / OUT
    out_path.parent.mkdir(parents=True, exist_ok=True)
    if out_path.exists() and not (args.resume or args.report):
        out_path.unlink()
    done = _read_done(out_path)
    # goal-major order: a run cut short has every variant on the same first goals
    items = [(v, i, g) for i, g in enumerate(goals) for v in variants]
    if args.only_failed:
        failed = {i for (v, i, paper), r in done.items()
                  if v == args.only_failed and not paper and not r["success"]}  # fmt: skip
        if args.first:
            failed = set(sorted(failed)[: args.first])
        items = [it for it in items if it[1] in failed]
    items += [(v, s, None) for s in range(args.paper_seeds) for v in variants]
    todo = [] if args.report else [it for it in items if (it[0], it[1], it[2] is None) not in done]
    print(f"{len(todo)} runs to do ({len(items) - len(todo)} already in {out_path})", flush=True)

    def on_record(n: int, val: dict, elapsed: float) -> None:
        done[_key(val)] = val
        tag = "paper task" if val["goal"] is None else "goal"
        print(
            f"[{n}/{len(todo)} {elapsed:.0f} s] {val['variant']}: {tag} {val['goal_index']} "
            + ("planned" if val["success"] else f"FAILED ({val['stop']})")
            + f" in {val['time_s']:.1f} s, {val['candidates']} candidates",
            flush=True,
        )

    workers = max(1, min(args.workers, len(todo)))
    wall = H.run_pool(_worker, (args.max_iterations,), todo, workers, out_path, on_record)
    records = [r for r in done.values() if r["variant"] in variants]
    H.finish(machine)
    out = dict(
        mode="quick" if args.quick else "full",
        machine=machine,
        goals=n_goals,
        suite_seed=args.suite_seed,
        workers=workers,
        max_iterations=args.max_iterations or 1000,
        variants=variants,
        wall_s=wall,
        rows=summarise(records, variants, n_goals),
        per_goal=per_goal(records, variants, goals),
        explained=explained(variants),
    )
    H.publish("bench_goals", out, render, write_md=not args.no_md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
