"""The whole planner on the paper's task, side by side with the paper's Table II, and sweep
throughput (plans per minute) against the batch size.

    python bench/bench_planner.py --quick   # +-45 deg task (tests/_planner_cases.py), seeds 0-3,
                                            # batch 1 vs 4
    python bench/bench_planner.py           # the default config (+-180 deg, the paper's
                                            # sampling), seeds 0-7, batch 1 vs 8
    python bench/bench_planner.py --seeds 16 --batches 1,4,16

For each batch size: ``Planner(cfg, model, batch)`` (its ``compile_s``: REACHABLE and the
sampler lowered and compiled), then ``run(seeds)``; wall time of the sweep, per-seed
``PlanResult.time_s`` (compile excluded) and the Table II counts. Backend compilations during
the sweep are counted through ``jax.monitoring`` (``/jax/core/compile/backend_compile_duration``).

Caveats: in a batch, ``time_s`` is the wall time a seed's tree was in its slot, shared with
the other trees of the batch, so it is not the time the seed would take alone (the batch-1
rows give that); the sweep's throughput is the figure to compare across batch sizes. Empty
slots (fewer live trees than the batch, at the end of a sweep or when seeds < batch) carry
a dummy edge of NaN duration, which fails at its first sample: REACHABLE drops it after one
chunk. The paper's times are minutes of MATLAB on a
Pentium IV 1.4 GHz; our candidates/subgoals come from our own sampler and seeds.
"""

from __future__ import annotations

import statistics
import sys
import time

import _harness as H

jax = H.setup_jax()

from jax import monitoring  # noqa: E402

from jaxmanip import Planner, load_config, load_model  # noqa: E402
from jaxmanip.study.report import PAPER_TABLE_II  # noqa: E402

COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


class CompileCounter:
    """Backend compilations (count, seconds, function names) while active."""

    def __init__(self):
        self.count, self.seconds, self.names, self.active = 0, 0.0, [], False
        monitoring.register_event_duration_secs_listener(self._on)

    def _on(self, event, duration, **kw):
        if self.active and event == COMPILE_EVENT:
            self.count += 1
            self.seconds += duration
            self.names.append(str(kw.get("fun_name", "?")))

    def __enter__(self):
        self.count, self.seconds, self.names, self.active = 0, 0.0, [], True
        return self

    def __exit__(self, *exc):
        self.active = False


def main(argv=None):
    ap = H.arguments(__doc__)
    ap.add_argument("--seeds", type=int, default=None, help="seeds 0..n-1")
    ap.add_argument("--batches", type=str, default=None, help="comma-separated batch sizes")
    ap.add_argument(
        "--workers", type=str, default=None, help="comma-separated process counts (batch 1 each)"
    )
    ap.add_argument(
        "--worker-batches",
        type=str,
        default=None,
        help="comma-separated lockstep batches of each process (default 1, full run: 1 and 16)",
    )
    args = H.parse(ap, argv, render)
    mode = "quick" if args.quick else "full"
    worker_counts = [int(w) for w in (args.workers or ("" if args.quick else "2")).split(",") if w]
    n_seeds = args.seeds or (4 if args.quick else 16)
    batches = [int(b) for b in (args.batches or ("1,4" if args.quick else "1,4,16")).split(",")]
    worker_batches = [
        int(b) for b in (args.worker_batches or ("1" if args.quick else "1,16")).split(",")
    ]
    cfg, label = H.paper_task(args.quick)
    model = load_model(cfg)
    seeds = list(range(n_seeds))
    info = H.machine("float64")
    print(H.machine_line(info, mode), flush=True)
    counter = CompileCounter()

    sweeps = []
    for B in batches:
        t0 = time.perf_counter()
        planner = Planner(cfg, model, batch=B)
        init_s = time.perf_counter() - t0
        calls = [0]
        with counter:
            t0 = time.perf_counter()
            step = lambda live, queued: calls.__setitem__(0, calls[0] + 1)  # noqa: B023, E731
            results = planner.run(seeds, on_step=step)
            wall = time.perf_counter() - t0
        rows = [r.counts() for r in results]
        times = [r["time_s"] for r in rows]
        ok = [r for r in rows if r["success"]]
        sweep = dict(
            batch=B, seeds=len(seeds), compile_s=planner.compile_s, init_s=init_s, wall_s=wall,
            plans_per_min=60 * len(seeds) / wall, per_plan_s=wall / len(seeds),
            median_time_s=statistics.median(times), reach_calls=calls[0],
            per_call_s=wall / max(calls[0], 1), successes=len(ok),
            compiles_during_sweep=counter.count, compile_s_during_sweep=counter.seconds,
            compiled_during_sweep=sorted(set(counter.names)),
            rows=rows,
        )  # fmt: skip
        sweeps.append(sweep)
        print(f"batch {B}: compile {planner.compile_s:.1f} s; sweep {wall:.1f} s for {len(seeds)} "
              f"seeds = {sweep['plans_per_min']:.2f} plans/min; median time_s "
              f"{sweep['median_time_s']:.2f} s; {calls[0]} REACHABLE calls "
              f"({H.fmt_time(sweep['per_call_s'])} each); {counter.count} compilations during the "
              "sweep", flush=True)  # fmt: skip
        for r in rows:
            print(f"  seed {r['seed']}: {'ok' if r['success'] else 'FAIL'} {r['time_s']:.2f} s, "
                  f"{r['candidates']} candidates, {r['subgoals']} subgoals, {r['edges']} edges, "
                  f"{'-'.join(r['mode_sequence'])}", flush=True)  # fmt: skip
        del planner

    parallel = [run_parallel(cfg, seeds, W, b) for W in worker_counts for b in worker_batches]
    H.finish(info)
    out = dict(
        mode=mode, machine=info, task=label, seeds=seeds, sweeps=sweeps, paper=PAPER_TABLE_II,
        parallel=parallel,
    )  # fmt: skip
    H.publish("bench_planner", out, render, write_md=not args.no_md)
    return out


def run_parallel(cfg, seeds, workers, batch: int = 1) -> dict:
    """``jaxmanip sweep --workers W --batch b`` (jaxmanip.study.sweep.run_workers): wall
    time from the start of the processes, and from the moment the last one had compiled (the
    sweep proper; workers that compiled earlier had already started planning)."""
    from jaxmanip.study.sweep import run_workers

    if load_config(cfg.path) != cfg:  # the processes read the task from its file
        raise SystemExit("bench_planner: --workers needs the task as its config file has it")
    t0 = time.perf_counter()
    compiled, rows = [], []
    run_workers(
        cfg.path,
        seeds,
        batch,
        workers,
        on_result=rows.append,
        on_compiled=lambda s: compiled.append((time.perf_counter(), s)),
    )
    end = time.perf_counter()
    last = max(t for t, _ in compiled)
    res = dict(
        workers=workers, batch=batch, seeds=len(seeds), total_s=end - t0, sweep_s=end - last,
        compile_s=[s for _, s in compiled], plans_per_min=60 * len(seeds) / (end - last),
        successes=sum(r["success"] for r in rows),
        candidates=sorted((r["seed"], r["candidates"]) for r in rows),
    )  # fmt: skip
    print(f"{workers} workers, batch {batch}: {res['sweep_s']:.1f} s after the last compile "
          f"({res['total_s']:.1f} s in all) = {res['plans_per_min']:.2f} plans/min; compile "
          f"{', '.join(f'{c:.1f}' for c in res['compile_s'])} s", flush=True)  # fmt: skip
    return res


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return sum(xs) / len(xs) if xs else None


def _f(x, spec=".1f"):
    return "-" if x is None else format(x, spec)


def _slot_use(s) -> float:
    """Share of the batch's edge slots that carried a live tree's edge (the rest: dummies)."""
    return sum(r["iterations"] for r in s["rows"]) / max(s["reach_calls"] * s["batch"], 1)


def _edges_per_s(s) -> float:
    """Live trees' edges tested per second of sweep."""
    return sum(r["iterations"] for r in s["rows"]) / s["wall_s"]


def render(o) -> str:
    lines = [
        "### Planner (`bench/bench_planner.py`)",
        "",
        H.machine_line(o["machine"], o["mode"]),
        f"Task: {o['task']}; seeds {o['seeds'][0]}..{o['seeds'][-1]}.",
        "",
        "Sweeps (compile apart; throughput = seeds / wall time of `Planner.run`):",
        "",
        H.md_table(
            [
                "batch",
                "compile",
                "sweep wall",
                "plans / min",
                "wall / plan",
                "median time_s",
                "REACHABLE calls",
                "per call",
                "success",
                "compilations in sweep",
                "slot use",
                "edges / s",
                "edges / s, all slots",
            ],
            [
                [
                    s["batch"],
                    f"{s['compile_s']:.1f} s",
                    f"{s['wall_s']:.1f} s",
                    f"{s['plans_per_min']:.2f}",
                    f"{s['per_plan_s']:.2f} s",
                    f"{s['median_time_s']:.2f} s",
                    s["reach_calls"],
                    H.fmt_time(s["per_call_s"]),
                    f"{s['successes']}/{s['seeds']}",
                    f"{s['compiles_during_sweep']} ({s['compile_s_during_sweep']:.2f} s)",
                    f"{_slot_use(s):.0%}",
                    f"{_edges_per_s(s):.1f}",
                    f"{s['batch'] / s['per_call_s']:.1f}",
                ]
                for s in o["sweeps"]
            ],
        ),  # fmt: skip
        "",
    ]
    if o.get("parallel"):
        lines += [
            "Processes (`jaxmanip sweep --workers W --batch b`, seeds from a shared queue; "
            "throughput from the moment the last process had compiled; the first process "
            "compiles, the others load its executable from the pool's compilation cache; runs "
            "before 2026-12-22 13:45 UTC compiled in every process in parallel):",
            "",
            H.md_table(
                [
                    "workers",
                    "batch",
                    "compile (each)",
                    "sweep wall",
                    "in all",
                    "plans / min",
                    "wall / plan",
                    "success",
                ],
                [
                    [
                        p["workers"],
                        p.get("batch", 1),
                        ", ".join(f"{c:.1f} s" for c in p["compile_s"]),
                        f"{p['sweep_s']:.1f} s",
                        f"{p['total_s']:.1f} s",
                        f"{p['plans_per_min']:.2f}",
                        f"{60 / p['plans_per_min']:.2f} s",
                        f"{p['successes']}/{p['seeds']}",
                    ]
                    for p in o["parallel"]
                ],
            ),
            "",
        ]
    alone = o["sweeps"][0]
    lines += [
        f"Per seed (batch {alone['batch']}; time_s excludes compile), beside the paper's Table II "
        "(MATLAB, Pentium IV 1.4 GHz; times in minutes). `switches` = mode changes between "
        "consecutive edges; the paper's 'Switching' compares with `edges - 1` "
        "(see jaxmanip/study/report.py).",
        "",
    ]
    rows = []
    for r in alone["rows"]:
        rows.append([
            f"seed {r['seed']}", "yes" if r["success"] else "no", f"{r['time_s']:.2f} s",
            r["candidates"], r["subgoals"], _f(r["ratio"], ".2f"), r["switches"], r["edges"],
            "-".join(r["mode_sequence"]) or "-",
        ])  # fmt: skip
    ok = [r for r in alone["rows"] if r["success"]]
    rows.append([
        "ours, mean of successes", f"{len(ok)}/{len(alone['rows'])}",
        _f(_mean([r["time_s"] for r in ok]), ".2f") + " s",
        _f(_mean([r["candidates"] for r in ok])), _f(_mean([r["subgoals"] for r in ok])),
        _f(_mean([r["ratio"] for r in ok]), ".2f"), _f(_mean([r["switches"] for r in ok])),
        _f(_mean([r["edges"] for r in ok])), "",
    ])  # fmt: skip
    for k, v in o["paper"].items():
        rows.append([
            f"paper {k}", "yes", f"{v['time_min']} min", v["candidates"], v["subgoals"],
            f"{v['ratio']:.1f}", f"({v['switches']})", "", "",
        ])  # fmt: skip
    lines.append(
        H.md_table(
            [
                "run",
                "success",
                "time",
                "candidates",
                "subgoals",
                "ratio",
                "switches",
                "edges",
                "modes",
            ],
            rows,
        )  # fmt: skip
    )
    lines += [
        "",
        "Slot use = live trees' edges / (REACHABLE calls x batch): below 100 % the batch carried "
        "dummy edges, because a sweep ends with its slowest seed (with seeds = batch the sweep "
        "lasts as long as the slowest seed). Edges / s counts live edges only; 'all slots' is "
        "batch / per-call time, the rate a sweep with many more seeds than slots would keep.",
        "",
        "Paper 'Switching' shown in parentheses under `switches`; it compares with our `edges - 1`.",
        "Compiled during the sweeps (eager host-side helpers, not REACHABLE, whose executable is "
        "compiled ahead of time): "
        + ", ".join(sorted({n for s in o["sweeps"] for n in s["compiled_during_sweep"]}) or ["-"])
        + ".",
        "Caveats: in a batch, `time_s` is the wall time a tree held its slot, shared with the "
        "other trees, so only the batch-1 rows are per-seed times alone; empty slots (end of the "
        "sweep, or seeds < batch) carry a dummy edge (NaN duration) that REACHABLE drops after "
        "its first chunk.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
