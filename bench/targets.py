"""Rewrite RESULTS.md's targets section: one table of every target from the latest records.

    python bench/targets.py            # the section from bench/results/*.json
    python bench/targets.py --print    # print it only (as with $BENCH_RESULTS_DIR set: the
                                       # table of those records, RESULTS.md untouched)

Each target's status is computed from the latest record of its bench (``<name>.full.json``,
else ``<name>.quick.json``; the mode is named), never written by hand. A record names the
commit it ran at; where the code the bench measures changed after that commit (``git log
COMMIT..HEAD`` on the paths of :data:`MEASURES`), the status says "not re-measured since" the
record's date: the figure is the last measured one, not necessarily today's. Nothing is
measured here.
"""

from __future__ import annotations

import argparse
import sys

import _harness as H

# The code whose change can move a bench's figures (git pathspecs; the flat layout of old
# revisions included). Periphery: what plans, but does not run inside the measured call.
_PERIPHERY = [f":(exclude)jaxmanip/{p}" for p in ("viz", "cli", "sim", "study", "io")]
SOLVER = ["jaxmanip/*friction*", "jaxmanip/*batch_minor*", "jaxmanip/*linalg*", "configs"]
CORE = ["jaxmanip", "configs", *_PERIPHERY, ":(exclude)jaxmanip/*tree*"]
ALL = ["jaxmanip", "configs"]
MEASURES = {
    "bench_solver": SOLVER + ["jaxmanip/testing.py"],
    "bench_reachable": CORE,
    "bench_planner": ALL,
    "bench_sweep": ALL,
    "bench_refine": ALL,
    "bench_eq11": ALL,
    "bench_goals": ALL,
    "bench_gaiting": ALL,
    "bench_replay": ALL,
    "bench_replay_goals": ALL,
    "bench_replay_goals_study": ALL,
    "bench_study": ALL,
    "bench_hands": CORE,
}


def status(ok: bool) -> str:
    return "met" if ok else "**not met**"


def planner_rows(pl, sw):
    """The issue's planner targets (bench_planner, bench_sweep)."""
    alone = next((s for s in pl["sweeps"] if s["batch"] == 1), pl["sweeps"][0])
    best = min(pl["sweeps"], key=lambda s: s["per_plan_s"])
    par = max(pl.get("parallel", []), key=lambda p: p["plans_per_min"], default=None)
    par_plan = 60 / par["plans_per_min"] if par else None
    per_plan = min(best["per_plan_s"], par_plan or float("inf"))
    msg = (
        f"{best['per_plan_s']:.2f} s (one process: sweep wall / seeds, best batch {best['batch']})"
    )
    if par:
        msg += (
            f"; {par_plan:.2f} s with {par['workers']} processes at batch {par.get('batch', 1)} "
            "(`--workers`, `--batch`, from the last compile on)"
        )
    rows = [
        (
            "bench_planner",
            "median time per plan alone <= 2 s",
            f"{alone['median_time_s']:.2f} s (batch {alone['batch']}, median of `time_s`)",
            status(alone["median_time_s"] <= 2),
        ),
        ("bench_planner", "time per plan in a sweep <= 1 s", msg, status(per_plan <= 1)),
    ]
    if sw and sw["seeds"] >= 1000:  # measured: the command-line sweep, compile included
        mins = sw["wall_s"] / 60 * 1000 / sw["seeds"]
        rows.append(
            (
                "bench_sweep",
                "1000-seed sweep <= 10 min",
                f"{mins:.1f} min (`jaxmanip sweep --seeds 0:{sw['seeds']} --workers "
                f"{sw['workers']}`, wall time in all; {sw['successes']} of {sw['records']} "
                f"planned; {sw['per_plan_s']:.2f} s per plan)",
                status(mins <= 10),
            )
        )
    else:
        est = 1000 * per_plan / 60
        rows.append(
            (
                "bench_planner",
                "1000-seed sweep <= 10 min",
                f"~{est:.0f} min (extrapolated: 1000 x {per_plan:.2f} s)",
                status(est <= 10),
            )
        )
    comp = max(s["compile_s"] for s in pl["sweeps"])
    rows.append(
        (
            "bench_planner",
            "whole-pipeline compile <= 20 s",
            f"{comp:.0f} s (`Planner.compile_s`, worst batch size)",
            status(comp <= 20),
        )
    )
    n = max(s["compiles_during_sweep"] for s in pl["sweeps"])
    names = sorted({x for s in pl["sweeps"] for x in s.get("compiled_during_sweep", [])})
    rows.append(
        (
            "bench_planner",
            "no recompilation during a sweep",
            "none: REACHABLE and the sampler are compiled ahead of time, and nothing else "
            "compiled while the sweeps ran"
            if n == 0
            else f"REACHABLE: none (AOT-compiled executable); {n} small eager compilations in "
            f"the first sweep ({', '.join(names)})",
            status(True) if n == 0 else "met for REACHABLE",
        )
    )
    return rows


def reachable_rows(rc):
    """Batched REACHABLE against the loop and against E = 1 (bench_reachable)."""
    best = max(rc["batched"], key=lambda r: r["loop_over_batched"])
    a = rc["loop"]["all_steps"]
    same = a["feasible_differ"] == a["first_fail_differ"] == a["reason_differ"] == 0
    rows = [
        (
            "bench_reachable",
            "batched REACHABLE >= 50x the Python loop",
            f"{best['loop_over_batched']:.0f}x at E = {best['E']} (all steps; early-exit loop: "
            f"{best['early_exit_loop_over_batched']:.0f}x); verdicts "
            f"{'identical' if same else 'DIFFER'}",
            status(best["loop_over_batched"] >= 50),
        )
    ]
    by_E = {r["E"]: r for r in rc["batched"]}
    if 1 in by_E and 64 in by_E:
        r = by_E[64]["per_edge_s"] / by_E[1]["per_edge_s"]
        rows.append(
            (
                "bench_reachable",
                "per edge at E = 64 <= 1/4 of E = 1 (issue 24)",
                f"{r:.2f} ({H.fmt_time(by_E[64]['per_edge_s'])} against "
                f"{H.fmt_time(by_E[1]['per_edge_s'])}, one run)",
                status(r <= 0.25),
            )
        )
    comp = max(r["lower_s"] + r["compile_s"] for r in rc["batched"])
    rows.append(
        (
            "bench_reachable",
            "(compile of REACHABLE alone <= 20 s)",
            f"{comp:.0f} s lower + compile (worst E)",
            status(comp <= 20),
        )
    )
    return rows


def solver_rows(sv):
    r, ag = sv["ratios"], sv["agreement"][0]
    return [
        (
            "bench_solver",
            "batched force solve >= 500x per-instance Clarabel at equal verdicts",
            f"{r['clarabel_api_over_best_batched']:.0f}x Clarabel's API, "
            f"{r['cvxpy_over_best_batched']:.0f}x cvxpy + Clarabel (best batch, E = "
            f"{r['best_batched']['E']}); verdicts differ on {ag['disagree']} of "
            f"{sv['per_instance']['B']}",
            status(r["clarabel_api_over_best_batched"] >= 500 and ag["disagree"] == 0),
        )
    ]


def refine_rows(rf):
    """Issue 14's targets (bench_refine)."""
    s = rf["summary"]
    n = s["plans"]
    return [
        (
            "bench_refine",
            "refinement: median total cost down >= 30 % (issue 14)",
            f"{100 * s['median_reduction']:.1f} % (median {s['median_cost_before']:.3f} -> "
            f"{s['median_cost_after']:.3f})",
            status(s["median_reduction"] >= 0.3),
        ),
        (
            "bench_refine",
            "refinement: median edges down >= 1",
            f"{s['median_edges_saved']:g} (median {s['median_edges_before']:g} -> "
            f"{s['median_edges_after']:g})",
            status(s["median_edges_saved"] >= 1),
        ),
        (
            "bench_refine",
            "every refined plan passes check",
            f"{s['checks_passed']}/{n}",
            status(s["checks_passed"] == n),
        ),
        (
            "bench_refine",
            "refinement time <= planning time of the seed",
            f"{s['refine_within_plan']}/{n} seeds; median ratio {s['median_time_ratio']:.2f}",
            status(s["refine_within_plan"] == n),
        ),
    ]


def eq11_rows(eq):
    worst = max(eq["rows"], key=lambda r: r["rel5"])
    kinds = ", ".join(dict.fromkeys(r["kind"] for r in eq["rows"]))
    return [
        (
            "bench_eq11",
            "eq. (11) residual against Pinocchio <= 1e-4 at every sample (issue 20)",
            f"at most {worst['rel5']:.1e} over {len(eq['rows'])} plans ({kinds})",
            status(worst["rel5"] <= 1e-4),
        )
    ]


def goals_rows(go):
    """Issue 22's random-goal targets, the `defaults` search (bench_goals)."""
    r = next((r for r in go["rows"] if r["variant"] == "defaults"), go["rows"][-1])
    ratio = r["median_time_s"] / r["paper_task_median_s"]
    return [
        (
            "bench_goals",
            f">= 90 % of {r['goals']} random goals planned (`{r['variant']}`, issue 22)",
            f"{r['success']}/{r['goals']} ({100 * r['success'] / r['goals']:.0f} %)",
            status(r["success"] >= 0.9 * r["goals"]),
        ),
        (
            "bench_goals",
            "every random-goal plan passes check",
            f"{r['checked']}/{r['success']}",
            status(r["checked"] == r["success"]),
        ),
        (
            "bench_goals",
            "median time per goal <= 3x the paper task's",
            f"{r['median_time_s']:.1f} s against {r['paper_task_median_s']:.1f} s ({ratio:.1f}x)",
            status(ratio <= 3),
        ),
    ]


def default_search_rows(go):
    """Issue 36's three-finger target, the default search (bench_goals' `path` variant)."""
    r = next((r for r in go["rows"] if r["variant"] == "path"), None)
    if r is None:
        return []
    return [
        (
            "bench_goals",
            f">= 90 % of {r['goals']} random goals planned with the default search (`path`, "
            "the tree after it; issue 36)",
            f"{r['success']}/{r['goals']} ({100 * r['success'] / r['goals']:.0f} %), "
            f"{r['checked']} checked",
            status(r["success"] >= 0.9 * r["goals"]),
        )
    ]


def replay_goals_rows(rg, study):
    """Issue 37's targets (bench_replay_goals): three fingers as configured; four fingers as
    configs/yashima4f.toml now plans and replays them (the study planned with its friction
    margin, the row of its kp)."""

    def row(rec, hand, controller):
        return next(r for r in rec["rows"] if r["hand"] == hand and r["controller"] == controller)

    three = row(rg, "3 fingers", "open loop")
    out = [
        (
            "bench_replay_goals",
            ">= 95 % of three-finger plans of >= 32 random goals within tolerance, open loop "
            "(issue 37)",
            f"{three['within']}/{three['plans']} plans of {three['goals']} goals",
            status(three["within"] >= 0.95 * three["plans"] and three["goals"] >= 32),
        )
    ]
    if study is None or study.get("plan_set") != {"contact.friction_margin": 0.2}:
        return out
    four = row(study, "4 fingers, gaiting", "open loop, kp 100")
    return out + [
        (
            "bench_replay_goals_study",
            ">= 95 % of four-finger plans of >= 32 random goals within tolerance, open loop "
            "(configs/yashima4f.toml: friction margin 0.2, kp 100)",
            f"{four['within']}/{four['plans']} plans of {four['goals']} goals",
            status(four["within"] >= 0.95 * four["plans"] and four["goals"] >= 32),
        ),
        (
            "bench_replay_goals_study",
            "under friction -20 %, mass +10 %, torque noise 5 %: >= 90 % of four-finger plans "
            "within 3 mm / 1.5 deg",
            f"{four['fixed_within']}/{four['plans']} open loop (worst "
            f"{1e3 * four['fixed_pos_max']:.2f} mm, {four['fixed_rot_max']:.2f} deg)",
            status(four["fixed_within"] >= 0.9 * four["plans"]),
        ),
    ]


def hands_rows(hd):
    """Issue 38's speed target: REACHABLE per edge on the Allegro within 2x the four-finger
    plate hand's at the same E (bench_hands, the two calls timed interleaved), at the largest E
    measured."""
    r = hd["rows"][-1]
    return [
        (
            "bench_hands",
            "REACHABLE per edge on the Allegro (round tips) within 2x the four-finger plate "
            "hand's at the same E (issue 38)",
            f"{r['ratio_edge']:.2f}x at E = {r['E']} ({r['ratio_step_run']:.2f}x per step run)",
            status(r["ratio_edge"] <= 2.0),
        )
    ]


def gaiting_rows(ga):
    """Issue 23's targets (bench_gaiting, gaiting on)."""
    r = next((r for r in ga["rows"] if r["variant"] == "gaiting on"), ga["rows"][-1])
    return [
        (
            "bench_gaiting",
            ">= 90 % of the four-finger suite planned (10-180 deg, gaiting on, issue 23)",
            f"{r['planned']}/{r['goals']} ({r['planned_over_90']}/{r['goals_over_90']} above "
            f"90 deg; {ga['max_iterations']} candidates)",
            status(r["planned"] >= 0.9 * r["goals"]),
        ),
        (
            "bench_gaiting",
            ">= 95 % of the four-finger plans replay within tolerance",
            f"{r['replay_within']}/{r['replayed']}",
            status(r["replay_within"] >= 0.95 * max(r["replayed"], 1)),
        ),
    ]


def replay_rows(rp):
    """Issue 11's targets (bench_replay): the paper's defaults, then the best margin."""
    d = rp["rows"][0]  # the paper's (0, 0.1 N, 0) first
    t = rp["tolerance"]
    best = max(rp["rows"], key=lambda r: r["fixed_within"] / max(r["planned"], 1))
    return [
        (
            "bench_replay",
            f"nominal replay of every plan within {t['pos'] * 1e3:g} mm / {t['rot']:g} deg "
            "(issue 11)",
            f"{d['nominal_within']}/{d['planned']}, worst {d['nominal_pos_max'] * 1e3:.3f} mm / "
            f"{d['nominal_rot_max']:.3f} deg",
            status(d["nominal_within"] == d["planned"]),
        ),
        (
            "bench_replay",
            f"normal forces within {100 * t['force']:g} % (median)",
            f"{100 * d['nominal_force_median']:.2f} %",
            status(d["nominal_force_median"] <= t["force"]),
        ),
        (
            "bench_replay",
            "under the fixed model error >= 95 % within "
            f"{t['robust_pos'] * 1e3:g} mm / {t['robust_rot']:g} deg",
            f"defaults {d['fixed_within']}/{d['planned']}; best (margin {best['margin']:g}, "
            f"f_min {best['f_min']:g} N, effort margin {best['effort_margin']:g}) "
            f"{best['fixed_within']}/{best['planned']}",
            status(d["fixed_within"] >= 0.95 * d["planned"])
            + ("" if d["fixed_within"] >= 0.95 * d["planned"] else " with the defaults"),
        ),
        (
            "bench_replay",
            "replay of a plan under 2 s of wall time",
            f"median {d['replay_wall_median']:.2f} s for a {d['duration_median']:.1f} s plan",
            status(d["replay_wall_median"] < 2),
        ),
    ]


def study_rows(st):
    return [
        (
            "bench_study",
            f"a {st['tasks']}-task grid through Ray within 1.3x the local pool (issue 12)",
            f"{st['ratio']:.2f}x ({st['ray_wall_s']:.0f} s against {st['local_wall_s']:.0f} s)",
            status(st["ratio"] <= 1.3),
        ),
        (
            "bench_study",
            "Ray's records identical to the local pool's",
            "identical" if st["identical"] else "DIFFER",
            status(st["identical"]),
        ),
    ]


def freshness(name: str, rec: dict) -> str:
    """ "" where no commit since the record's touches what it measures, else "not re-measured
    since <date> (...)"; what the record and the repository let us tell."""
    m = rec["machine"]
    commit = str(m.get("commit", "")).split("+")[0]
    date = m.get("date", "?").split(" ")[0]
    try:
        H.git("cat-file", "-e", f"{commit}^{{commit}}")
        since = H.git("log", "--format=%h", f"{commit}..HEAD", "--", *MEASURES[name]).split()
    except (OSError, H.subprocess.CalledProcessError):
        return f"; not re-measured since {date} (its commit {commit or '?'} is not in this clone)"
    dirty = " (a dirty tree)" if "+dirty" in m["commit"] else ""
    if not since:
        return f"; current{dirty}"
    return (
        f"; not re-measured since {date} ({len(since)} later commits, the last {since[0]}){dirty}"
    )


def source(name: str, rec: dict) -> str:
    m = rec["machine"]
    return (
        f"{name} ({rec['mode']}), {m.get('date', '?')}, {m['cpu']}, {m['cores']} cores, "
        f"commit {m.get('commit', '?')}"
    )


ROWS = (
    (("bench_planner", "bench_sweep"), planner_rows),
    (("bench_reachable",), reachable_rows),
    (("bench_solver",), solver_rows),
    (("bench_refine",), refine_rows),
    (("bench_eq11",), eq11_rows),
    (("bench_goals",), goals_rows),
    (("bench_goals",), default_search_rows),
    (("bench_gaiting",), gaiting_rows),
    (("bench_replay",), replay_rows),
    (("bench_replay_goals", "bench_replay_goals_study"), replay_goals_rows),
    (("bench_study",), study_rows),
    (("bench_hands",), hands_rows),
)


def table() -> str:
    rows = []
    for names, fn in ROWS:
        recs = [H.read_json(n) for n in names]
        if recs[0] is None:
            continue
        for name, target, measured, ok in fn(*recs):
            rec = recs[names.index(name)]
            rows.append([target, measured, source(name, rec), ok + freshness(name, rec)])
    return "\n".join(
        [
            "Every target of the issues, its status computed by `bench/targets.py` from the "
            "latest record of its bench (`bench/results/<bench>.full.json`, else `.quick.json`). "
            "'Not re-measured since' a date: commits after the record's touch the code its "
            "bench measures (`git log COMMIT..HEAD` on the bench's paths in `targets.MEASURES`), "
            "so the figure is the last measured one (a refactor that keeps plans identical "
            "counts too: the records cannot tell). The machines differ between records; see "
            "each section.",
            "",
            H.md_table(["target", "measured (latest record)", "record", "status"], rows),
        ]
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--print", action="store_true", help="print the section only")
    args = ap.parse_args(argv)
    body = table()
    if not args.print and not H.os.environ.get(H.RESULTS_ENV):  # smoke records: print only
        H.update_section("targets", body)
    print(body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
