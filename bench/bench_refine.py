"""Path refinement (issue 14) on the paper's task: cost, edges and duration before and after,
refinement time beside planning time, every refined plan checked.

    python bench/bench_refine.py --quick   # +-45 deg task (tests/_planner_cases.py), seeds 0-3
    python bench/bench_refine.py           # the default config (the paper's sampling), 16 seeds
    python bench/bench_refine.py --seeds 32 --batch 7 --iterations 10

For each seed, in one process: ``Planner(cfg, model, batch=1).run([seed])`` (its ``time_s``,
compile excluded), then ``Refiner(cfg, model, batch).refine(plan)`` (its ``time_s``, compile
excluded: REACHABLE is compiled once for the batch size, before the first seed), then
``check_plan`` of the input and of the refined plan, whose worst margins (cone, plate edge,
joint limit, torque) are read from the check's own figures (``refine.margins``). The planner
and the refiner run one after the other on the same cores, so the two times of a seed saw the
same load. Cost = eq. (20) summed over the path's edges (each edge in its best mode).

Targets (issue 14): median total cost down >= 30 %, median edges down >= 1, every refined plan
passing check, refinement time <= planning time of the same seed.
"""

from __future__ import annotations

import statistics
import sys
import time

import _harness as H

jax = H.setup_jax()

from jaxmanip import (  # noqa: E402
    Plan,
    Planner,
    Refiner,
    RefineSettings,
    check_plan,
    load_model,
    plan_arrays,
)
from jaxmanip.planning.refine import margins  # noqa: E402

NAME = "bench_refine"


def main(argv=None):
    ap = H.arguments(__doc__, quick="4 seeds of the +-45 deg task")
    ap.add_argument("--seeds", type=int, default=None, help="seeds 0..n-1 (default 16; quick 4)")
    ap.add_argument("--batch", type=int, default=7, help="refiner batch (default 7)")
    ap.add_argument("--iterations", type=int, default=10, help="optimiser iterations at most")
    ap.add_argument("--fixed-durations", action="store_true", help="durations not optimised")
    ap.add_argument(
        "--plate-margin",
        type=float,
        default=None,
        help="refine with this plate margin [m]; results in bench_refine_margin",
    )
    args = H.parse(ap, argv, render)
    name = NAME if args.plate_margin is None else NAME + "_margin"
    mode = "quick" if args.quick else "full"
    n = args.seeds or (4 if args.quick else 16)
    cfg, label = H.paper_task(args.quick)
    model = load_model(cfg)
    info = H.machine("float64")
    print(H.machine_line(info, mode), flush=True)
    planner = Planner(cfg, model, batch=1)
    refiner = Refiner(planner.cfg, model, batch=args.batch)
    print(f"compiled: planner {planner.compile_s:.1f} s, refiner {refiner.compile_s:.1f} s",
          flush=True)  # fmt: skip
    rows = []
    out = dict(
        mode=mode, machine=info, task=label, batch=args.batch, iterations=args.iterations,
        durations=not args.fixed_durations, plate_margin=args.plate_margin,
        planner_compile_s=planner.compile_s,
        refiner_compile_s=refiner.compile_s, rows=rows,
    )  # fmt: skip
    for seed in range(n):
        (res,) = planner.run([seed], explain=False)
        row = dict(seed=seed, success=res.success, plan_s=res.time_s, candidates=res.candidates)
        rows.append(row)
        if not res.success:
            print(f"seed {seed}: no plan ({res.stop})", flush=True)
            continue
        plan = Plan.from_arrays(plan_arrays(res, planner.cfg, model))
        settings = RefineSettings(
            iterations=args.iterations,
            seed=seed,
            durations=not args.fixed_durations,
            plate_margin=args.plate_margin,
        )
        r = refiner.refine(plan, settings, check=False)  # checked here, timed on its own
        ri = r.info
        t0 = time.perf_counter()
        before = margins(check_plan(plan))
        after = margins(check_plan(Plan.from_arrays(r.arrays)))
        row.update(
            refine_s=ri.time_s, shortcut_s=ri.shortcut_s, calls=ri.calls,
            iterations=ri.iterations, cost_before=ri.cost_before,
            cost_after=ri.cost_after, cost_shortcut=ri.stages.get("shortcut"),
            edges_before=ri.edges_before, edges_after=ri.edges_after,
            duration_before=ri.duration_before, duration_after=ri.duration_after,
            changed=ri.changed, margins_before=before, margins_after=after,
            check_s=time.perf_counter() - t0,
        )  # fmt: skip
        print(f"seed {seed}: plan {res.time_s:.2f} s, refine {ri.time_s:.2f} s "
              f"({ri.calls} calls); cost {ri.cost_before:.3f} -> {ri.cost_after:.3f}, "
              f"edges {ri.edges_before} -> {ri.edges_after}, duration "
              f"{ri.duration_before:.2f} -> {ri.duration_after:.2f} s; check "
              f"{'pass' if after['ok'] else 'FAIL'} (input {'pass' if before['ok'] else 'FAIL'})",
              flush=True)  # fmt: skip
        H.write_json(name + ".partial", out)
    H.finish(info)
    out["summary"] = summary(rows)
    H.publish(name, out, render, write_md=not args.no_md)
    for f in (f"{name}.partial.json", f"{name}.partial.{mode}.json"):
        (H.results_dir() / f).unlink(missing_ok=True)
    return out


def summary(rows) -> dict:
    ok = [r for r in rows if "cost_after" in r]
    if not ok:
        return {}
    red = [1 - r["cost_after"] / r["cost_before"] for r in ok]
    red_short = [1 - r["cost_shortcut"] / r["cost_before"] for r in ok if r["cost_shortcut"]]
    ratio = [r["refine_s"] / r["plan_s"] for r in ok]
    return dict(
        plans=len(ok),
        seeds=len(rows),
        median_cost_before=statistics.median(r["cost_before"] for r in ok),
        median_cost_after=statistics.median(r["cost_after"] for r in ok),
        median_reduction=statistics.median(red),
        min_reduction=min(red),
        median_reduction_shortcut=statistics.median(red_short) if red_short else None,
        median_edges_before=statistics.median(r["edges_before"] for r in ok),
        median_edges_after=statistics.median(r["edges_after"] for r in ok),
        median_edges_saved=statistics.median(r["edges_before"] - r["edges_after"] for r in ok),
        median_duration_before=statistics.median(r["duration_before"] for r in ok),
        median_duration_after=statistics.median(r["duration_after"] for r in ok),
        checks_passed=sum(r["margins_after"]["ok"] for r in ok),
        inputs_passed=sum(r["margins_before"]["ok"] for r in ok),
        median_plan_s=statistics.median(r["plan_s"] for r in ok),
        median_refine_s=statistics.median(r["refine_s"] for r in ok),
        median_time_ratio=statistics.median(ratio),
        refine_within_plan=sum(x <= 1 for x in ratio),
        total_plan_s=sum(r["plan_s"] for r in ok),
        total_refine_s=sum(r["refine_s"] for r in ok),
        median_calls=statistics.median(r["calls"] for r in ok),
        never_worse=all(r["cost_after"] <= r["cost_before"] for r in ok),
    )


def _m(m, k, spec):
    v = m.get(k)
    return "-" if v is None else format(v, spec)


def render(o) -> str:
    s = o.get("summary") or {}
    lines = [
        "### Path refinement (`bench/bench_refine.py`"
        + (f" --plate-margin {o['plate_margin']:g}" if o.get("plate_margin") is not None else "")
        + ")",
        "",
        H.machine_line(o["machine"], o["mode"]),
        f"Task: {o['task']}; seeds 0..{len(o['rows']) - 1}; refiner batch {o['batch']}, at most "
        f"{o['iterations']} iterations, durations {'optimised' if o['durations'] else 'fixed'}"
        + (
            f", new edges {1000 * o['plate_margin']:g} mm inside the plate edges"
            if o.get("plate_margin") is not None
            else ""
        )
        + "; "
        f"compile apart (planner {o['planner_compile_s']:.1f} s, refiner "
        f"{o['refiner_compile_s']:.1f} s).",
        "",
    ]
    if s:
        lines += [
            H.md_table(
                ["target (issue 14)", "measured", "status"],
                [
                    [
                        "median total cost down >= 30 %",
                        f"{100 * s['median_reduction']:.1f} % (median {s['median_cost_before']:.3f} "
                        f"-> {s['median_cost_after']:.3f}; shortcuts alone "
                        f"{_pct(s['median_reduction_shortcut'])}; least {100 * s['min_reduction']:.1f} %)",
                        "met" if s["median_reduction"] >= 0.3 else "**not met**",
                    ],
                    [
                        "median edges down >= 1",
                        f"{s['median_edges_saved']:g} (median {s['median_edges_before']:g} -> "
                        f"{s['median_edges_after']:g})",
                        "met" if s["median_edges_saved"] >= 1 else "**not met**",
                    ],
                    [
                        "every refined plan passes check",
                        f"{s['checks_passed']}/{s['plans']} (inputs {s['inputs_passed']}/{s['plans']})",
                        "met" if s["checks_passed"] == s["plans"] else "**not met**",
                    ],
                    [
                        "refinement time <= planning time of the seed",
                        f"{s['refine_within_plan']}/{s['plans']} seeds; median ratio "
                        f"{s['median_time_ratio']:.2f} (median {s['median_refine_s']:.2f} s against "
                        f"{s['median_plan_s']:.2f} s; all seeds {s['total_refine_s']:.1f} s against "
                        f"{s['total_plan_s']:.1f} s; median {s['median_calls']:g} REACHABLE calls "
                        f"of {o['batch']} edges)",
                        "met"
                        if s["refine_within_plan"] == s["plans"]
                        else f"**not met** ({s['plans'] - s['refine_within_plan']} seeds slower)",
                    ],
                ],
            ),  # fmt: skip
            "",
            f"Never costlier than the input: {'yes' if s['never_worse'] else 'NO'}; median "
            f"duration {s['median_duration_before']:.2f} -> {s['median_duration_after']:.2f} s.",
            "",
        ]
    rows = []
    for r in o["rows"]:
        if "cost_after" not in r:
            rows.append([r["seed"], f"{r['plan_s']:.2f} s", "no plan"] + [""] * 7)
            continue
        mb, ma = r["margins_before"], r["margins_after"]
        rows.append([
            r["seed"], f"{r['plan_s']:.2f} s", f"{r['refine_s']:.2f} s ({r['calls']})",
            f"{r['cost_before']:.3f} -> {r['cost_after']:.3f}",
            f"{r['edges_before']} -> {r['edges_after']}",
            f"{r['duration_before']:.2f} -> {r['duration_after']:.2f} s",
            f"{_m(mb, 'cone_N', '.2g')} -> {_m(ma, 'cone_N', '.2g')}",
            f"{_m(mb, 'plate', '.2f')} -> {_m(ma, 'plate', '.2f')}",
            f"{_m(mb, 'joint_rad', '.2f')} -> {_m(ma, 'joint_rad', '.2f')}",
            f"{_m(mb, 'torque', '.2f')} -> {_m(ma, 'torque', '.2f')}"
            + ("" if ma["ok"] else " FAIL"),
        ])  # fmt: skip
    lines.append(
        H.md_table(
            [
                "seed",
                "plan",
                "refine (calls)",
                "cost",
                "edges",
                "duration",
                "cone margin [N]",
                "plate margin",
                "joint margin [rad]",
                "torque margin",
            ],
            rows,
        )  # fmt: skip
    )
    lines += [
        "",
        "Margins (worst over the plan, from `jaxmanip check`'s own figures): cone = min mu f_n - "
        "|f_t| [N] (torque-optimal forces sit on the cone: 0 before and after); plate = 1 - the "
        "largest contact coordinate over the plate's half size; joint = least distance to a "
        "limit; torque = 1 - max |tau| / effort. Times exclude compilation; plan and refine of a "
        "seed ran one after the other in one process.",
    ]
    return "\n".join(lines)


def _pct(x):
    return "-" if x is None else f"{100 * x:.1f} %"


def rerender() -> None:
    """Rewrite the RESULTS.md section from ``results/bench_refine.json`` (no new run)."""
    import json

    o = json.loads((H.results_dir() / f"{NAME}.json").read_text())
    o["summary"] = summary(o["rows"])
    H.publish(NAME, o, render)


if __name__ == "__main__":
    if sys.argv[1:] == ["--rerender"]:
        rerender()
        sys.exit(0)
    sys.exit(0 if main() else 1)
