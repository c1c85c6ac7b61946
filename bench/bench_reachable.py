"""REACHABLE, side by side: one batched call over edges x modes x steps against a Python loop
over modes and steps of the single-instant kernels (the same computation, checked verdict by
verdict).

    python bench/bench_reachable.py --quick   # E = 1, 16
    python bench/bench_reachable.py           # E = 1, 16, 64, 256, 1024
    python bench/bench_reachable.py --baseline 5a0d4f7   # and that revision's, side by side

Batched: ``reachable.lower(model, params, edges).compile()`` once per E (lowering and compile
timed apart from the run), then the compiled call, median of a few runs. Memory: the compiled
program's ``memory_analysis()`` (arguments, outputs, temporaries) and the process's peak RSS.

Per instance: ``per (mode, step)`` is the call's time over E N T, and ``/ E = 1`` the time per
edge against the E = 1 row of the same run: below 1 the batch pays. ``--baseline REV``: the
package and config of git revision REV (imported as another package,
``_harness.revision_package``) compiled on the same edges and timed interleaved with this one, call for
call; its verdicts, first failing steps, reasons and costs compared with this one's.

Loop: the jitted kernels for one instant and one mode that the batched kernel is made of,
``velocity_field`` (qd and the contact kinematics) and ``check_instant`` (with qdd from the
differences of qd samples, as the kernel takes it), driven from Python: for every edge and
mode, the explicit midpoint steps (``q + h vel(q + h/2 qd, t + h/2)``, arithmetic in numpy)
and the checks of every step; verdict, first failing step, reason and cost (trapezoid of eq.
20) aggregated in numpy as the kernel does. Two variants: all steps of every mode and early
exit (stop a mode at its first failing step, checking each step as soon as the next qd is
known: what a serial implementation would do; the batched kernel stops a batch only after a
chunk in which every (edge, mode) has failed).

Edges: X_init (with the initial grasp) -> X_goal, then X_init -> random subgoals drawn as the
planner draws them (``--angle`` deg, default 45 as in tests/_planner_cases.py; the paper's
180 makes most edges fail within a few steps).
"""

from __future__ import annotations

import math
import sys
import time

import _harness as H

jax = H.setup_jax()

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxmanip import (  # noqa: E402
    check_instant,
    load_model,
    params_from_config,
    reachable,
    velocity_field,
)
from jaxmanip.kernels import geometry  # noqa: E402

# The fourth-order first-derivative stencils over samples s - 4 .. s + 4 (times 12 h), by the
# sample's place in its edge: what ``instant.sample_accelerations`` applies; the loop below
# applies them in numpy.
STENCILS = np.array(
    [
        [0, 0, 0, 0, -25, 48, -36, 16, -3],  # s = 0: samples s .. s + 4
        [0, 0, 0, -3, -10, 18, -6, 1, 0],  # s = 1: samples s - 1 .. s + 3
        [0, 0, 1, -8, 0, 8, -1, 0, 0],  # inside: samples s - 2 .. s + 2
        [0, -1, 6, -18, 10, 3, 0, 0, 0],  # s = T - 2: samples s - 3 .. s + 1
        [3, -16, 36, -48, 25, 0, 0, 0, 0],  # s = T - 1: samples s - 4 .. s
    ]
)


# ------------------------------------------------------------------ the Python-loop baseline


def _vel(model, params, edge, mode, q, t):
    """qd and the kinematics the checks reuse, at one instant (``velocity_field``)."""
    return velocity_field(model, params, edge, mode, q, t)


def _vel_only(model, params, edge, mode, q, t):
    return velocity_field(model, params, edge, mode, q, t)[0]


def _check(model, params, mode, q, qd, qdd, inst):
    """The step's checks from the velocity field's kinematics (``check_instant``)."""
    reason, L, *_ = check_instant(model, params, mode, q, qd, qdd, inst)
    return reason, L


def stencil_end(k: int, T: int) -> int:
    """The last sample whose qd the qdd of sample k reads (:func:`loop_qdd`)."""
    return T - 1 if k >= T - 2 else max(k + 2, 4)


def loop_qdd(qds, k: int, T: int, h: float) -> np.ndarray:
    """qdd at sample k from the sampled qd, in numpy: the kernel's stencils
    (``instant.sample_accelerations``: the derivative of the quartic through the five samples
    nearest to k inside the edge), so that the loop checks what the kernel checks."""
    row = {0: 0, 1: 1, T - 2: 3, T - 1: 4}.get(k, 2)
    out = np.zeros_like(qds[k])
    for o, c in zip(range(-4, 5), STENCILS[row], strict=True):
        if c != 0:
            out = out + int(c) * qds[k + o]
    return out / (12 * h)


class Loop:
    """The per-instant kernels, jitted once, driven from Python."""

    def __init__(self, model, params):
        self.model, self.params = model, params
        self.vel = jax.jit(_vel)
        self.vel_only = jax.jit(_vel_only)
        self.check = jax.jit(_check)
        self.modes = [jnp.asarray(np.array(m, np.int32)) for m in params.modes]
        self.calls = 0

    def warm(self, edge):
        """Compile the kernels (timed apart)."""
        m, p, mode = self.model, self.params, self.modes[0]
        q, t = edge.q_A, jnp.asarray(0.1, edge.q_A.dtype)
        t0 = time.perf_counter()
        qd, inst = jax.block_until_ready(self.vel(m, p, edge, mode, q, t))
        jax.block_until_ready(self.vel_only(m, p, edge, mode, q, t))
        t1 = time.perf_counter()
        jax.block_until_ready(self.check(m, p, mode, q, qd, qd, inst))
        t2 = time.perf_counter()
        return dict(vel_s=t1 - t0, check_s=t2 - t1)

    def edge(self, edge, early_exit: bool):
        """(feasible, first_fail, reason, cost, q (T, J) or None) for every mode, in order."""
        return [self._mode(edge, mode, early_exit) for mode in self.modes]

    def _mode(self, edge, mode, early_exit: bool):
        """One mode: explicit midpoint steps ``q + h vel(q + h/2 qd, t + h/2)`` with ``qd, inst
        = vel(q, t)`` kept at every sample; sample k is checked once qd[k + 1] is known (its
        qdd is a central difference). ``early_exit``: stop at the first failing sample."""
        m, p = self.model, self.params
        T = p.steps
        t = np.asarray(geometry.edge_times(T, edge.dT, dtype=edge.q_A.dtype))
        h = t[1] - t[0]
        q = np.asarray(edge.q_A)
        qs, qds, insts, reasons, Ls = [], [], [], [], []

        def check(k):
            qdd = loop_qdd(qds, k, T, h)
            r, L = self.check(m, p, mode, qs[k], qds[k], qdd, insts[k])
            self.calls += 1
            reasons.append(int(r))
            Ls.append(float(L))
            return int(r) != 0

        failed = False
        for k in range(T):
            qd, inst = self.vel(m, p, edge, mode, q, t[k])
            self.calls += 1
            qs.append(q)
            qds.append(np.asarray(qd))
            insts.append(inst)
            if early_exit:  # check each sample as soon as its stencil's qd samples are known
                while not failed and len(reasons) < T and k >= stencil_end(len(reasons), T):
                    failed = check(len(reasons))
                if failed:
                    break
            if k < T - 1:
                k2 = self.vel_only(m, p, edge, mode, q + 0.5 * h * qds[-1], t[k] + 0.5 * h)
                self.calls += 1
                q = q + h * np.asarray(k2)
        while not failed and len(reasons) < T:
            failed = check(len(reasons)) and early_exit
        reasons, Ls = np.array(reasons), np.array(Ls)
        bad = np.nonzero(reasons != 0)[0]
        feasible = bad.size == 0
        first = T if feasible else int(bad[0])
        code = 0 if feasible else int(reasons[first])
        cost = float(np.sum(0.5 * (Ls[1:] + Ls[:-1]) * np.diff(t))) if feasible else math.inf
        if not math.isfinite(cost):
            feasible, cost = False, math.inf
        return feasible, first, code, cost, (np.stack(qs) if not early_exit else None)


# ------------------------------------------------------------------ the bench


class Baseline:
    """REACHABLE of git revision ``rev`` (its package and config), for side-by-side timing."""

    def __init__(self, rev: str, angle: float):
        import tempfile
        from pathlib import Path

        self.rev = H.revision_package(rev, Path(tempfile.mkdtemp(prefix="bench_reachable_")))
        cfg = H.with_subgoal_angle(self.rev.cfg, angle)
        self.model = self.rev.config.load_model(cfg)
        self.params = self.rev.params.params_from_config(cfg, self.model)

    def compare(self, edges, res, run, reps: int) -> dict:
        """Compile the baseline on ``edges``, time it interleaved with ``run`` (this revision's
        call), compare its answer with ``res``: {"this": timing, per_edge_s, speedup, ...}."""
        lp = self.rev.local_planner
        e = lp.make_edges(*(getattr(edges, k) for k in ("p_A", "R_A", "p_B", "R_B", "q_A", "dT")))
        c = H.compile_timed(lp.reachable, self.model, self.params, e)
        compiled, compile_s = c.executable, c.total_s
        other = jax.block_until_ready(compiled(self.model, self.params, e))
        t = H.interleaved(
            {"this": run, "base": lambda: compiled(self.model, self.params, e)}, reps, warmup=0
        )
        this_t, base_t = t["this"]["all"], t["base"]["all"]
        E = edges.q_A.shape[0]
        a, b = (np.asarray(res.cost), np.asarray(other.cost))
        fin = np.isfinite(b) & np.isfinite(a)
        rel = np.abs(a[fin] - b[fin]) / np.maximum(np.abs(b[fin]), 1e-300)
        med = lambda ts: float(np.median(ts))  # noqa: E731
        return dict(
            this=dict(median=med(this_t), min=min(this_t), reps=reps),
            compile_s=compile_s, per_edge_s=med(base_t) / E, per_edge_min_s=min(base_t) / E,
            speedup=med(base_t) / med(this_t),
            feasible_differ=int(np.sum(np.asarray(res.feasible) != np.asarray(other.feasible))),
            first_fail_differ=int(np.sum(np.asarray(res.first_fail) != np.asarray(other.first_fail))),
            reason_differ=int(np.sum(np.asarray(res.reason) != np.asarray(other.reason))),
            cost_rel_max=float(rel.max()) if rel.size else 0.0,
        )  # fmt: skip


def main(argv=None):
    ap = H.arguments(__doc__)
    ap.add_argument("--angle", type=float, default=45.0, help="subgoal rotations within +-deg")
    ap.add_argument("--sizes", default=None, help="comma-separated E (default 1,16,64,256,1024)")
    ap.add_argument("--baseline", default="", help="git revision timed side by side ('': none)")
    args = H.parse(ap, argv, render)
    mode = "quick" if args.quick else "full"
    if args.sizes:
        sizes = tuple(int(e) for e in args.sizes.split(","))
    else:
        sizes = (1, 16) if args.quick else (1, 16, 64, 256, 1024)
    loop_edges = 8 if args.quick else 32
    reps = 3 if args.quick else 5
    base = H.paper_config()
    cfg = H.with_subgoal_angle(base, args.angle)
    model = load_model(cfg)
    params = params_from_config(cfg, model)
    N, T = len(params.modes), params.steps
    info = H.machine("float64")
    print(H.machine_line(info, mode), flush=True)

    edges_all = H.bench_edges(cfg, model, max(sizes))
    baseline = Baseline(args.baseline, args.angle) if args.baseline else None
    rows, results = [], {}
    for E in sizes:
        edges = H.edges_slice(edges_all, 0, E)
        c = H.compile_timed(reachable, model, params, edges)
        compiled, lower_s, compile_s = c.executable, c.lower_s, c.compile_s
        hlo_lines = len(c.lowered.as_text().splitlines())
        mem = H.memory(compiled)
        t0 = time.perf_counter()
        res = jax.block_until_ready(compiled(model, params, edges))
        first_s = time.perf_counter() - t0
        run = lambda: jax.block_until_ready(compiled(model, params, edges))  # noqa: B023, E731
        side = baseline.compare(edges, res, run, reps) if baseline else None
        tm = side.pop("this") if side else H.timeit(run, reps, 0, 60)
        results[E] = res
        row = dict(
            E=E, lower_s=lower_s, compile_s=compile_s, first_call_s=first_s, call_s=tm["median"],
            per_edge_s=tm["median"] / E, per_edge_min_s=tm["min"] / E,
            per_instant_s=tm["median"] / (E * N * T), reps=tm["reps"],
            reachable=int(np.sum(np.asarray(res.reachable))),
            feasible_modes=int(np.sum(np.asarray(res.feasible))), memory=mem,
            maxrss_mib=H.maxrss_mib(), stablehlo_lines=hlo_lines, baseline=side,
        )  # fmt: skip
        row["over_E1"] = row["per_edge_s"] / (rows[0]["per_edge_s"] if rows else row["per_edge_s"])
        rows.append(row)
        if side:
            print(f"  baseline {args.baseline}: {H.fmt_time(side['per_edge_s'])}/edge, this "
                  f"{side['speedup']:.2f}x faster; verdicts / first fails / reasons differ "
                  f"{side['feasible_differ']} / {side['first_fail_differ']} / "
                  f"{side['reason_differ']}, cost rel. max {side['cost_rel_max']:.1e}", flush=True)  # fmt: skip
        print(f"batched E={E}: {H.fmt_time(row['per_edge_s'])}/edge (call {H.fmt_time(row['call_s'])}), "
              f"lower {lower_s:.2f} s, compile {compile_s:.2f} s, temp "
              f"{mem.get('temp_size_in_bytes', -1) / 2**20:.1f} MiB", flush=True)  # fmt: skip

    # ---- the loop on the first loop_edges edges of the largest batch; verdicts compared
    loop = Loop(model, params)
    warm_s = loop.warm(H.edges_slice(edges_all, 0))
    ref = results[max(sizes)]
    nE = min(loop_edges, max(sizes))
    variants = {}
    for early in (False, True):
        loop.calls = 0
        t0 = time.perf_counter()
        per = [loop.edge(H.edges_slice(edges_all, i), early_exit=early) for i in range(nE)]
        dt = time.perf_counter() - t0
        feas = np.array([[m[0] for m in e] for e in per])
        first = np.array([[m[1] for m in e] for e in per])
        code = np.array([[m[2] for m in e] for e in per])
        cost = np.array([[m[3] for m in e] for e in per])
        rf, rff = np.asarray(ref.feasible)[:nE], np.asarray(ref.first_fail)[:nE]
        rc, rcost = np.asarray(ref.reason)[:nE], np.asarray(ref.cost)[:nE]
        both = feas & rf
        gap = np.abs(cost[both] - rcost[both]) / np.maximum(np.abs(rcost[both]), 1e-300)
        qdiff = None
        if not early:
            best = np.asarray(ref.best)[:nE]
            reach = np.asarray(ref.reachable)[:nE]  # unreachable edges: q only to the failure
            qdiff = max(
                (
                    float(np.max(np.abs(per[i][best[i]][4] - np.asarray(ref.q)[i])))
                    for i in range(nE)
                    if reach[i]
                ),
                default=None,
            )
        variants["early_exit" if early else "all_steps"] = dict(
            edges=nE, total_s=dt, per_edge_s=dt / nE, jit_calls=loop.calls,
            per_call_s=dt / max(loop.calls, 1),
            feasible_differ=int(np.sum(feas != rf)), first_fail_differ=int(np.sum(first != rff)),
            reason_differ=int(np.sum(code != rc)),
            cost_rel_gap_max=float(np.max(gap)) if gap.size else None, q_max_abs_diff=qdiff,
        )  # fmt: skip
        print(f"loop ({'early exit' if early else 'all steps'}): {H.fmt_time(dt / nE)}/edge, "
              f"{loop.calls} jitted calls; verdicts differ "
              f"{variants['early_exit' if early else 'all_steps']['feasible_differ']}", flush=True)  # fmt: skip

    for r in rows:
        r["loop_over_batched"] = variants["all_steps"]["per_edge_s"] / r["per_edge_s"]
        r["early_exit_loop_over_batched"] = variants["early_exit"]["per_edge_s"] / r["per_edge_s"]
    H.finish(info)
    reasons = np.asarray(ref.reason)
    out = dict(
        mode=mode, machine=info, angle_deg=args.angle, N=N, T=T, batched=rows,
        baseline=args.baseline or None,
        loop=dict(compile_s=sum(warm_s.values()), compile_parts_s=warm_s, **variants),
        reason_histogram={int(k): int(v) for k, v in zip(*np.unique(reasons, return_counts=True), strict=True)},
        maxrss_mib=H.maxrss_mib(),
    )  # fmt: skip
    H.publish("bench_reachable", out, render, write_md=not args.no_md)
    return out


def render(o) -> str:
    lp = o["loop"]
    a, e = lp["all_steps"], lp["early_exit"]
    lines = [
        "### REACHABLE (`bench/bench_reachable.py`)",
        "",
        H.machine_line(o["machine"], o["mode"]),
        f"N = {o['N']} modes x T = {o['T']} steps per edge; edges from X_init to X_goal and to "
        f"subgoals sampled within +-{o['angle_deg']:g} deg; compile and run timed apart; the "
        f"lowered program has {o['batched'][0]['stablehlo_lines']} StableHLO lines.",
        "",
        H.md_table(
            [
                "E",
                "reachable",
                "lower",
                "compile",
                "per call",
                "per edge, median (min)",
                "per (mode, step)",
                "/ E = 1",
                "loop / batched",
                "early-exit loop / batched",
                "temp + args + out",
                "peak RSS",
            ],
            [
                [
                    r["E"],
                    f"{r['reachable']}/{r['E']}",
                    f"{r['lower_s']:.2f} s",
                    f"{r['compile_s']:.2f} s",
                    H.fmt_time(r["call_s"]),
                    f"{H.fmt_time(r['per_edge_s'])} (min {H.fmt_time(r['per_edge_min_s'])})",
                    H.fmt_time(r["per_instant_s"]),
                    f"{r['over_E1']:.2f}",
                    f"{r['loop_over_batched']:.1f}x",
                    f"{r['early_exit_loop_over_batched']:.1f}x",
                    _mib(r["memory"]),
                    f"{r['maxrss_mib']:.0f} MiB",
                ]
                for r in o["batched"]
            ],
        ),  # fmt: skip
        *_baseline_lines(o),
        "",
        f"Python loop (jitted `velocity_field` and `check_instant`, one instant and one mode per "
        f"call; compiled apart: {lp['compile_parts_s']['vel_s']:.1f} s the velocity kernels, "
        f"{lp['compile_parts_s']['check_s']:.1f} s the checks), over the first {a['edges']} "
        f"edges of the largest batch (q compared on the reachable ones):",
        "",
        H.md_table(
            [
                "variant",
                "per edge",
                "jitted calls",
                "per call",
                "verdicts differ",
                "first fail differ",
                "reasons differ",
                "cost gap max",
                "q max diff",
            ],
            [
                [
                    name,
                    H.fmt_time(v["per_edge_s"]),
                    v["jit_calls"],
                    H.fmt_time(v["per_call_s"]),
                    v["feasible_differ"],
                    v["first_fail_differ"],
                    v["reason_differ"],
                    _g(v["cost_rel_gap_max"]),
                    _g(v["q_max_abs_diff"]),
                ]
                for name, v in (("all steps", a), ("early exit", e))
            ],
        ),  # fmt: skip
        "",
        "Reasons (per edge and mode, largest batch; 0 = ok, see `reachable.Reason`): "
        + ", ".join(f"{k}: {v}" for k, v in o["reason_histogram"].items())
        + ".",
    ]
    return "\n".join(lines)


def _baseline_lines(o) -> list[str]:
    if not o.get("baseline"):
        return []
    rows = [
        [
            r["E"],
            H.fmt_time(r["per_edge_s"]),
            H.fmt_time(r["baseline"]["per_edge_s"]),
            f"{r['baseline']['speedup']:.2f}x",
            f"{r['baseline']['compile_s']:.1f} s",
            f"{r['baseline']['feasible_differ']} / {r['baseline']['first_fail_differ']} / "
            f"{r['baseline']['reason_differ']} of {r['E'] * o['N']}",
            f"{r['baseline']['cost_rel_max']:.1e}",
        ]
        for r in o["batched"]
    ]
    head = ["E", "per edge (this)", f"per edge ({o['baseline']})", "speedup", "its compile"]
    return [
        "",
        f"Side by side with revision `{o['baseline']}` on the same edges (calls interleaved; "
        "verdicts / first failing steps / reasons differing, of E x N; costs' largest relative "
        "difference where both are finite):",
        "",
        H.md_table([*head, "differ", "cost rel. max"], rows),
    ]


def _mib(mem):
    if "error" in mem:
        return "n/a"
    tot = mem["temp_size_in_bytes"] + mem["argument_size_in_bytes"] + mem["output_size_in_bytes"]
    return f"{tot / 2**20:.1f} MiB"


def _g(x):
    return "-" if x is None else f"{x:.1e}"


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
