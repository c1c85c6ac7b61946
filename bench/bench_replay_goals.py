"""Plans of random goals executed in MuJoCo, both hands, per controller: open loop at the
config's gains and at softer joint servos, and with object feedback.

    python bench/bench_replay_goals.py --quick     # 8 goals per hand
    python bench/bench_replay_goals.py             # 32 goals per hand

A suite per hand (:func:`jaxmanip.study.tasks.random_goals`, suite seed 1): three fingers
(configs/yashima2004.toml) at 10-40 deg, where the tree plans nearly every goal, and four
fingers with finger gaiting (configs/yashima4f.toml) at 10-60 deg; each translation component
within +-3 cm. Each goal is planned once by the tree with the search defaults and a capped
budget (planner seed = goal index; plans written under ``--plans``, read back on a rerun), every
plan checked by ``check_plan``, then replayed per :data:`CONTROLLERS` on the nominal model and
under the issue's fixed model error (friction -20 %, object mass +10 %, torque noise 5 %),
judged at the ``[replay]`` tolerances (nominal) and the robust ones (fixed error). Records go to
``bench/results/replay_goals.jsonl`` as each plan finishes (``--resume`` skips those there).
"""

from __future__ import annotations

import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import _harness as H

OUT = "replay_goals.jsonl"
OUT_NAME = OUT  # --out
FIXED = "friction=0.8,mass=1.1,torque_noise=0.05"
# hand: (config, angle range [deg], planner.max_iterations)
HANDS = {
    "3 fingers": ("configs/yashima2004.toml", (10.0, 40.0), 300),
    "4 fingers, gaiting": ("configs/yashima4f.toml", (10.0, 60.0), 120),
}
# controller: [replay] overrides (the config's kp is 200 N m/rad)
CONTROLLERS = {
    "open loop": {},
    "open loop, kp 100": {"kp": 100.0},
    "open loop, kp 50": {"kp": 50.0},
    "object feedback": {"feedback": "object", "object_bandwidth": 100.0},
}

# the ablation, on the plans outside tolerance open loop: one [replay] setting changed at a time
ABLATION = {
    "as configured": {},
    "kp 50": {"kp": 50.0},
    "kp 800": {"kp": 800.0},
    "contacts 2x stiffer (timeconst 1 ms)": {"solref_timeconst": 0.001},
    "contacts 2x softer (timeconst 4 ms)": {"solref_timeconst": 0.004},
    "timestep 0.25 ms, timeconst 1 ms": {"timestep": 0.00025, "solref_timeconst": 0.001},
    "impedance 0.9-0.95": {"solimp_dmin": 0.9, "solimp_dmax": 0.95},
    "impratio 1": {"impratio": 1.0},
    "impratio 100": {"impratio": 100.0},
    "slip v_eps 0.5 mm/s": {"slip_regularisation": 0.0005},
    "slip v_eps 10 mm/s": {"slip_regularisation": 0.01},
}


def _ablation(plan, settings) -> dict:
    """Nominal replays of ``plan`` per :data:`ABLATION` entry: within, force error, goal error."""
    from jaxmanip import sim as rp

    out = {}
    for name, over in ABLATION.items():
        n, _ = rp.replay(plan, dataclasses.replace(settings, **over))
        out[name] = {k: n[k] for k in ("within", "force_err_median", "wrench_err_median", "pos_err_final",
                                       "rot_err_final_deg")}  # fmt: skip
    return out


def _replays(plan, settings, fixed) -> dict:
    from jaxmanip import sim as rp

    out = {}
    for name, over in CONTROLLERS.items():
        s = dataclasses.replace(settings, **over)
        n, _ = rp.replay(plan, s)
        x, _ = rp.replay(plan, s, fixed, seed=0)
        out[name] = {
            "within": n["within"],
            "failures": n["failures"],
            "pos_err_final": n["pos_err_final"],
            "rot_err_final_deg": n["rot_err_final_deg"],
            "force_err_median": n["force_err_median"],
            "wrench_err_median": n["wrench_err_median"],
            "fixed_within": x["within_robust"],
            "fixed_pos": x["pos_err_final"],
            "fixed_rot_deg": x["rot_err_final_deg"],
        }
    return out


HAND_ONLY = ""  # --hand: "3" or "4", one hand only
PLAN_SET: dict = {}  # --plan-set: planning overrides on top of the hand's config (a study's)


def _plan(hand: str, index: int, goal: dict, planners: dict, plans: Path):
    """The plan of goal ``index`` of ``hand``: read from ``plans`` when there, else planned
    (one planner per hand, moved between goals) and written. Returns (plan or None, seconds)."""
    from jaxmanip import Plan, load_config, load_model, plan_arrays
    from jaxmanip.config import search_defaults, with_overrides
    from jaxmanip.io.planfile import read_plan, write_plan
    from jaxmanip.planning.planners import make_planner
    from jaxmanip.study.tasks import goal_task

    path = plans / f"{hand.split()[0]}f_{index:02d}.npz"
    none = path.with_suffix(".none")  # planned before, no plan found: its time inside
    if path.exists():
        return read_plan(path), 0.0
    if none.exists():
        return None, float(none.read_text())
    config, _, budget = HANDS[hand]
    base = with_overrides(
        load_config(H.ROOT / config),
        {
            **search_defaults(),
            "planner.search": "tree",
            "planner.max_iterations": budget,
            **PLAN_SET,
        },  # fmt: skip
    )
    if hand not in planners:
        model = load_model(base)
        planners[hand] = (make_planner(base, model), model)
    planner, model = planners[hand]
    cfg = goal_task(base, goal)
    planner.set_task(cfg)
    (res,) = planner.run([index], explain=False)
    if not res.success:
        none.write_text(f"{res.time_s}")
        return None, res.time_s
    arrays = plan_arrays(res, cfg, model)
    write_plan(path, arrays)
    return Plan.from_arrays(arrays), res.time_s


def run(n: int, plans: Path, resume: bool) -> list[dict]:
    """Every goal of every hand: planned (or read), checked and replayed per controller."""
    H.setup_jax()
    from jaxmanip import check_plan
    from jaxmanip import sim as rp
    from jaxmanip.study.tasks import random_goals

    out = H.results_dir() / OUT_NAME
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.exists() and not resume:
        out.unlink()
    done = {(r["hand"], r["goal_index"]): r for r in H.read_jsonl(out)}
    fixed = rp.parse_perturbation(FIXED)
    planners: dict = {}
    for hand, (_, angles, _) in HANDS.items():
        if HAND_ONLY and not hand.startswith(HAND_ONLY):
            continue
        for i, goal in enumerate(random_goals(n, seed=1, angle_deg=angles, translation=0.03)):
            if (hand, i) in done:
                continue
            plan, plan_s = _plan(hand, i, goal, planners, plans)
            rec = {"hand": hand, "goal_index": i, "goal": goal, "success": plan is not None}
            rec["plan_s"] = plan_s
            if plan is not None:
                from jaxmanip.io.planfile import plan_model

                mode = plan.edges.mode
                rec["modes"] = ["".join("RSF"[c] for c in row) for row in mode]
                rec["sliding"] = bool((mode == 1).any())
                rec["regrasps"] = int((mode == 2).any(axis=1).sum())
                rec["check"] = all(c.ok for c in check_plan(plan))
                settings = plan_model(plan)[0].replay
                rec["replay"] = _replays(plan, settings, fixed)
                if rec["replay"]["open loop"]["force_err_median"] > settings.force_tol:
                    rec["ablation"] = _ablation(plan, settings)
            done[(hand, i)] = rec
            H.append_jsonl(out, rec)
            r = rec.get("replay", {}).get("open loop")
            print(f"{hand} goal {i} ({goal['goal_angle_deg']:.0f} deg): "
                  + (f"{rec['modes']}, open loop {'within' if r['within'] else 'OUTSIDE'} "
                     f"(force {100 * r['force_err_median']:.1f} %), fixed error "
                     f"{'within' if r['fixed_within'] else 'OUTSIDE'}" if r else "no plan"),
                  flush=True)  # fmt: skip
    return [done[k] for k in sorted(done)]


def summarise(records: list[dict]) -> list[dict]:
    rows = []
    for hand in HANDS:
        ok = [r for r in records if r["hand"] == hand and r["success"]]
        n_goals = sum(r["hand"] == hand for r in records)
        for ctl in CONTROLLERS:
            rep = [r["replay"][ctl] for r in ok]
            med = lambda v: statistics.median(v) if v else float("nan")  # noqa: E731
            pairs = list(zip(ok, rep, strict=True))
            slid = sum(x["within"] for r, x in pairs if r["sliding"])
            rows.append({
                "hand": hand, "controller": ctl, "goals": n_goals, "plans": len(ok),
                "checked": sum(r["check"] for r in ok),
                "sliding": sum(r["sliding"] for r in ok),
                "regrasp": sum(r["regrasps"] > 0 for r in ok),
                "within": sum(x["within"] for x in rep),
                "within_rolling_only": sum(x["within"] for x in rep) - slid,
                "within_sliding": slid,
                "force_median": med([x["force_err_median"] for x in rep]),
                "wrench_median": med([x["wrench_err_median"] for x in rep]),
                "force_max": max((x["force_err_median"] for x in rep), default=float("nan")),
                "pos_max": max((x["pos_err_final"] for x in rep), default=float("nan")),
                "fixed_within": sum(x["fixed_within"] for x in rep),
                "fixed_pos_max": max((x["fixed_pos"] for x in rep), default=float("nan")),
                "fixed_rot_max": max((x["fixed_rot_deg"] for x in rep), default=float("nan")),
            })  # fmt: skip
    return rows


def summarise_ablation(records: list[dict]) -> list[dict]:
    rows = []
    for hand in HANDS:
        failed = [r for r in records if r["hand"] == hand and "ablation" in r]
        for name in ABLATION:
            a = [r["ablation"][name] for r in failed]
            med = lambda v: statistics.median(v) if v else float("nan")  # noqa: E731
            rows.append({
                "hand": hand, "setting": name, "failed": len(failed),
                "within": sum(x["within"] for x in a),
                "force_median": med([x["force_err_median"] for x in a]),
                "wrench_median": med([x["wrench_err_median"] for x in a]),
                "pos_median": med([x["pos_err_final"] for x in a]),
                "rot_median": med([x["rot_err_final_deg"] for x in a]),
            })  # fmt: skip
    return rows


def render(out: dict) -> str:
    m = out["machine"]
    lines = [
        "## Plans of random goals in MuJoCo, per controller (bench_replay_goals.py, issue 37)",
        "",
        H.machine_line(m, out["mode"]),
        "",
        f"{out['goals']} random goals per hand (suite seed 1; three fingers 10-40 deg, four "
        "fingers with gaiting 10-60 deg, +-3 cm), planned by the tree (search defaults, capped "
        "budget), every plan checked; replayed on the nominal model (judged at the [replay] "
        "tolerances: 1 mm, 0.5 deg, 2 % median normal-force error of the net wrench, rolling "
        "slip within 1 mm, no contact lost in more than 10 % of its steps) and under the fixed model "
        "error (friction -20 %, mass +10 %, torque noise 5 %; judged at 3 mm / 1.5 deg). "
        "Open loop is the joint servos with the plan's torques; object feedback adds a grasp "
        "impedance on the object's pose (100 rad/s) and is reported apart.",
        "",
    ]
    if out.get("plan_set"):
        lines += [f"Planned with {out['plan_set']} on top of the hand's config.", ""]
    rows = []
    for r in out["rows"]:
        f = lambda x, s=100, p=1: "-" if x != x else f"{x * s:.{p}f}"  # noqa: E731
        rows.append([
            r["hand"], r["controller"], f"{r['plans']}/{r['goals']} ({r['checked']} check)",
            f"{r['sliding']} / {r['regrasp']}",
            f"{r['within']}/{r['plans']}",
            f"{r['within_rolling_only']}/{r['plans'] - r['sliding']}",
            f"{r['within_sliding']}/{r['sliding']}",
            f"{f(r['wrench_median'], 100, 2)} %",
            f"{f(r['force_median'])} % / {f(r['force_max'])} %",
            f"{f(r['pos_max'], 1e3, 3)} mm",
            f"{r['fixed_within']}/{r['plans']}",
            f"{f(r['fixed_pos_max'], 1e3, 2)} mm, {f(r['fixed_rot_max'], 1, 2)} deg",
        ])  # fmt: skip
    lines.append(H.md_table(
        ["hand", "controller", "planned", "with sliding / regrasps", "nominal within",
         "rolling only within", "with sliding within", "net-wrench force error (median)",
         "with the internal force (median / max)",
         "nominal goal error (max)", "fixed error within", "fixed error goal (max)"], rows))  # fmt: skip
    lines += [
        "",
        "The ablation: the plans whose per-finger normal forces (internal force included) are "
        "off by more than 2 % open loop, replayed on the nominal model with "
        "one [replay] setting changed at a time (medians over those plans).",
        "",
    ]
    rows = [
        [r["hand"], r["setting"], f"{r['within']}/{r['failed']}",
         f"{100 * r['wrench_median']:.2f} %", f"{100 * r['force_median']:.2f} %",
         f"{1e3 * r['pos_median']:.3f} mm",
         f"{r['rot_median']:.3f} deg"]
        for r in out.get("ablation", [])
    ]  # fmt: skip
    lines.append(H.md_table(["hand", "setting", "now within", "net-wrench force error",
                             "with the internal force", "goal error",
                             "goal rotation"], rows))  # fmt: skip
    lines.append(f"\nTotal {out['total_s'] / 60:.1f} min.")
    return "\n".join(lines)


def main() -> int:
    ap = H.arguments(__doc__.split("\n")[0], quick="8 goals per hand")
    ap.add_argument("--goals", type=int, default=None)
    ap.add_argument(
        "--plans", default=None, help="folder of the plan files (default: a temporary one)"
    )
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--hand", choices=("3", "4"), default=None, help="one hand only (fingers)")
    ap.add_argument(
        "--plan-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="plan with this config override too (e.g. contact.friction_margin=0.2)",
    )
    ap.add_argument("--out", default=OUT, help=f"records in the results folder (default {OUT})")
    a = H.parse(ap, render=render)
    global HAND_ONLY, OUT_NAME
    HAND_ONLY, OUT_NAME = a.hand or "", a.out
    from jaxmanip.study.points import _value

    for item in a.plan_set:
        key, _, text = item.partition("=")
        PLAN_SET[key.strip()] = _value(key.strip(), text.strip())
    n = a.goals or (8 if a.quick else 32)
    H.setup_jax()
    mach = H.machine("float64")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        plans = Path(a.plans or tmp)
        plans.mkdir(parents=True, exist_ok=True)
        records = run(n, plans, a.resume)
    out = {"mode": "quick" if a.quick else "full", "machine": mach, "goals": n,
           "plan_set": PLAN_SET,
           "controllers": CONTROLLERS, "rows": summarise(records),
           "ablation": summarise_ablation(records),
           "total_s": time.perf_counter() - t0}  # fmt: skip
    H.finish(mach)
    name = "bench_replay_goals" + ("_study" if PLAN_SET or HAND_ONLY else "")
    H.publish(name, out, render, write_md=not a.no_md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
