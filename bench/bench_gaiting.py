"""Finger gaiting (issue 23): the four-finger hand on large random rotations, gaiting on and off.

    python bench/bench_gaiting.py --quick          # 4 goals, both variants
    python bench/bench_gaiting.py                  # 24 goals (issue 23's suite), both variants
    python bench/bench_gaiting.py --goals 24 --resume

A suite of random goals (:func:`jaxmanip.study.tasks.random_goals`: axis uniform on the sphere,
angle uniform in 10-180 deg, each translation component within +-3 cm) for
``configs/yashima4f.toml`` with the search keys at their defaults (``config.search_defaults()``,
what ``jaxmanip plan --search defaults`` uses), planned once with ``planner.gaiting`` off and
once on, planner seed = goal index, ``--max-iterations`` candidates (default 300, the same for
both). Every plan found is written, checked (``jaxmanip.check.check_plan``) and replayed in
MuJoCo on the nominal model (``jaxmanip.sim.replay``, the config's ``[replay]`` tolerances).
Each worker process compiles one planner per variant and moves it from goal to goal with
``Planner.set_task``. Records go to ``bench/results/gaiting.jsonl`` as they finish
(``--resume`` skips those there); the summary to RESULTS.md.
"""

from __future__ import annotations

import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

import _harness as H

CONFIG = H.ROOT / "configs" / "yashima4f.toml"
VARIANTS = {
    "gaiting off": {"planner.gaiting": False},
    "gaiting on": {"planner.gaiting": True},
    # the object-path search with gaiting; its budget counts edges (planner.path_batch a call)
    "path": {"planner.gaiting": True, "planner.search": "path", "planner.max_iterations": 1000},
}
OUT = "gaiting.jsonl"  # in the records' folder (``_harness.results_dir``)
ANGLES = (10.0, 180.0)


def _worker(tasks, results, max_iterations):
    H.setup_jax()
    from jaxmanip import check_plan, load_config, load_model, plan_arrays, read_plan, write_plan
    from jaxmanip.config import search_defaults
    from jaxmanip.study.tasks import goal_task, with_overrides

    base = with_overrides(
        load_config(CONFIG), {**search_defaults(), "planner.max_iterations": max_iterations}
    )
    model = load_model(base)
    planners: dict = {}
    tmp = Path(tempfile.mkdtemp(prefix="bench-gaiting-"))

    def handle(item, say) -> dict:
        variant, index, goal = item
        cfg = goal_task(with_overrides(base, VARIANTS[variant]), goal)
        planner = H.planner_for(planners, cfg, model, say)
        (r,) = planner.run([index], explain=False)
        rec = dict(variant=variant, goal_index=index, goal=goal, **r.record())
        if r.success:
            path = tmp / "plan.npz"
            write_plan(path, plan_arrays(r, planner.cfg, model))
            plan = read_plan(path)
            rec["check_failed"] = [c.name for c in check_plan(plan) if not c.ok]
            try:
                from jaxmanip import sim

                t0 = time.perf_counter()
                rep, _ = sim.replay(plan)
                rec["replay"] = dict(
                    within=bool(rep["within"]),
                    failures=list(rep["failures"]),
                    pos_err_final=float(rep["pos_err_final"]),
                    rot_err_final_deg=float(rep["rot_err_final_deg"]),
                    wall_s=time.perf_counter() - t0,
                )
            except Exception as e:  # noqa: BLE001 - a replay error is a record, not a crash
                rec["replay"] = dict(within=False, failures=[f"{type(e).__name__}: {e}"])
        return rec

    H.serve(tasks, results, handle)


def _read_done(path: Path) -> dict:
    return {(r["variant"], r["goal_index"]): r for r in H.read_jsonl(path)}


def summarise(records: list[dict], variants, n_goals: int) -> list[dict]:
    rows = []
    for v in variants:
        rs = [r for r in records if r["variant"] == v and r["goal_index"] < n_goals]
        ok = [r for r in rs if r["success"]]
        rep = [r["replay"] for r in ok if "replay" in r]
        big = [r for r in rs if r["goal"]["goal_angle_deg"] > 90]
        rows.append(
            dict(
                variant=v,
                goals=len(rs),
                planned=len(ok),
                planned_over_90=sum(r["success"] for r in big),
                goals_over_90=len(big),
                check_passed=sum(not r.get("check_failed") for r in ok),
                replay_within=sum(x["within"] for x in rep),
                replayed=len(rep),
                relocations_median=statistics.median([r["relocations"] for r in ok])
                if ok
                else None,
                relocations_max=max([r["relocations"] for r in ok], default=None),
                time_median_s=statistics.median([r["time_s"] for r in rs]) if rs else None,
                time_median_planned_s=statistics.median([r["time_s"] for r in ok]) if ok else None,
            )
        )
    return rows


def render(out: dict) -> str:
    m = out["machine"]
    lines = [
        "### Finger gaiting (bench_gaiting.py, issue 23)",
        "",
        H.machine_line(m, out["mode"]),
        "",
        f"{out['goals']} random goals (suite seed {out['suite_seed']}: axis on the sphere, angle "
        f"uniform in {ANGLES[0]:.0f}-{ANGLES[1]:.0f} deg, +-3 cm) for `configs/yashima4f.toml` with the "
        f"search keys at their defaults, at most {out['max_iterations']} candidates per goal, "
        f"planner seed = goal index, {out['workers']} worker processes sharing the cores (times "
        "compare within this table only). Replay: MuJoCo, nominal model, the config's "
        "`[replay]` tolerances.",
        "",
    ]
    rows = [
        [
            r["variant"],
            f"{r['planned']}/{r['goals']} ({100 * r['planned'] / max(1, r['goals']):.0f} %)",
            f"{r['planned_over_90']}/{r['goals_over_90']}",
            f"{r['check_passed']}/{r['planned']}",
            f"{r['replay_within']}/{r['replayed']}",
            "-"
            if r["relocations_median"] is None
            else f"{r['relocations_median']:g} (max {r['relocations_max']})",
            H.fmt_time(r["time_median_s"]),
            H.fmt_time(r["time_median_planned_s"]),
        ]
        for r in out["rows"]
    ]
    lines.append(
        H.md_table(
            [
                "variant",
                "planned",
                "planned > 90 deg",
                "check passed",
                "replay within",
                "relocations per plan (median)",
                "time per goal (median)",
                "per planned goal",
            ],
            rows,
        )  # fmt: skip
    )
    lines.append("")
    lines.append("Per goal (angle; planned in s / FAILED (stop), relocations):")
    lines.append("")
    head = ["goal", "angle"] + list(out["variants"])
    body = []
    by = {(r["variant"], r["goal_index"]): r for r in out["records"]}
    for i in range(out["goals"]):
        any_r = next((by[(v, i)] for v in out["variants"] if (v, i) in by), None)
        if any_r is None:
            continue
        cells = [str(i), f"{any_r['goal']['goal_angle_deg']:.0f}"]
        for v in out["variants"]:
            r = by.get((v, i))
            if r is None:
                cells.append("-")
            elif r["success"]:
                rp = r.get("replay", {})
                cells.append(
                    f"{r['time_s']:.0f} s, {r['relocations']} reloc"
                    + ("" if not r.get("check_failed") else f", check failed {r['check_failed']}")
                    + ("" if rp.get("within", True) else ", replay outside")
                )
            else:
                cells.append(f"FAILED ({r['stop']})")
        body.append(cells)
    lines.append(H.md_table(head, body))
    return "\n".join(lines)


def main() -> int:
    ap = H.arguments(__doc__.split("\n")[0], quick="4 goals")
    ap.add_argument("--goals", type=int, default=None)
    ap.add_argument("--suite-seed", type=int, default=0)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-iterations", type=int, default=300)
    ap.add_argument("--out", default=None, help=f"records (default: {OUT} in the records' folder)")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument(
        "--report",
        action="store_true",
        help="plan nothing: summarise --out (pass the run's --max-iterations and --workers)",
    )
    args = H.parse(ap, render=render)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # the finally stops the workers
    n_goals = args.goals or (4 if args.quick else 24)
    variants = args.variants.split(",")
    for v in variants:
        if v not in VARIANTS:
            sys.exit(f"bench_gaiting: unknown variant {v!r} (one of {', '.join(VARIANTS)})")
    H.setup_jax()
    machine = H.machine("float64")
    from jaxmanip.study.tasks import random_goals

    goals = random_goals(n_goals, args.suite_seed, angle_deg=ANGLES)
    out_path = Path(args.out) if args.out else H.results_dir() / OUT
    out_path.parent.mkdir(parents=True, exist_ok=True)
    if out_path.exists() and not (args.resume or args.report):
        out_path.unlink()
    done = _read_done(out_path)
    items = [(v, i, g) for i, g in enumerate(goals) for v in variants]  # goal-major
    todo = [] if args.report else [it for it in items if (it[0], it[1]) not in done]
    print(f"{len(todo)} runs to do ({len(items) - len(todo)} already in {out_path})", flush=True)

    def on_record(n: int, val: dict, elapsed: float) -> None:
        done[(val["variant"], val["goal_index"])] = val
        rp = val.get("replay", {})
        print(
            f"[{n}/{len(todo)} {elapsed:.0f} s] {val['variant']}: goal {val['goal_index']} "
            f"({val['goal']['goal_angle_deg']:.0f} deg) "
            + (
                f"planned in {val['time_s']:.1f} s, {val['relocations']} relocations, "
                f"check failed {val.get('check_failed')}, replay within {rp.get('within')}"
                if val["success"]
                else f"FAILED ({val['stop']}) in {val['time_s']:.1f} s"
            ),
            flush=True,
        )

    workers = args.workers if args.report else max(1, min(args.workers, len(todo)))
    wall = H.run_pool(_worker, (args.max_iterations,), todo, workers, out_path, on_record)
    records = [r for r in done.values() if r["variant"] in variants and r["goal_index"] < n_goals]
    H.finish(machine)
    out = dict(
        mode="quick" if args.quick else "full",
        machine=machine,
        goals=n_goals,
        suite_seed=args.suite_seed,
        workers=workers,
        max_iterations=args.max_iterations,
        variants=variants,
        wall_s=wall,
        rows=summarise(records, variants, n_goals),
        records=sorted(records, key=lambda r: (r["goal_index"], r["variant"])),
    )
    H.publish("bench_gaiting", out, render, write_md=not args.no_md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
