"""One REACHABLE call by stage (issue 15): where the time of a (mode, step) goes, and how many
flops it does there.

    python bench/bench_stages.py --quick                # E = 1, 16
    python bench/bench_stages.py --sizes 1,16,64,256    # the full run (also the default)

Edges: ``_harness.bench_edges``, bench_reachable's (X_init -> X_goal, then X_init -> subgoals within
``--angle`` deg). For every E the whole ``reachable()`` call is compiled and timed, then each
stage of its chunk loop, the planner's own functions (``local_planner.chunk_step`` and the
stages it is made of), as its own jitted program on the inputs the real call gives it:

- inputs: ``chunk_step`` (the real loop's body) in a scan over all K chunks records each
  chunk's ``ChunkTrace`` (instances that failed keep re-computing their frozen state, as in the
  real call); the verdicts, first failing steps, reasons and costs of its last state
  (``instance_result``) are checked against ``reachable()``'s, and only the chunks the real
  while loop runs (while any instance is alive) are used;
- velocity field: ``velocity_field_batch`` over the B = E N (edge, mode) instances, in a
  ``lax.scan`` over the samples, twice per sample (at q and at the midpoint), as
  ``integrate_chunk`` calls it;
- integration: ``integrate_chunk`` (the velocity field included), chunk by chunk from each
  chunk's starting q; "integration less velocity field" is the difference;
- geometric checks: ``batch_geometric_checks`` over the B C samples of a chunk (the exact plate
  distances only for the lanes read), chunk by chunk;
- solve inputs: ``batch_force_problems``: the object wrench (eq. 10), the free-hand inverse
  dynamics (eq. 11) and the relative contact velocities of each sample;
- force solve: ``friction_batch.solve_forces_batch`` over the B C samples of a chunk with the real
  call's ``active`` mask and ``params.solver``;
- bookkeeping: the whole call less integration, geometric checks, solve inputs and force solve
  (the window and accelerations, the verdicts, the buffers, the cost, OPTIMAL_CM's pick);
- reference (not with ``--quick`` unless ``--checks``): ``check_instant`` vmapped over the
  chunk (all of the checks, ``vmap(solve_forces)``: its force solves' costs are compared with
  the stage's).

Times: once every program of an E is compiled and has run once (the warm-up), they are timed
in rounds, each once per round (``_harness.interleaved``), so that all see the same load; the least
of the rounds (other sessions share the cores; medians and all times are in the JSON), given
per (mode, step): divided by E N T (T samples per edge), whatever the real call computes
besides (padded samples, dead instances). Flops:
XLA's ``cost_analysis()['flops']``, which counts the body of a loop once whatever its trip
count: each stage program's loop body (one sample or one chunk of the batch) times its trip
count (the geometric checks' round of exact plate distances counted once per chunk), and for
the force solve ``solve_forces_batch`` over 8 lanes, traced with its loops unrolled
(``early_exit`` off, 1 and 2 blocks): per lane setup + blocks x (one block), with the blocks
``solve_forces_batch`` runs (its visits: groups of pending lanes, each at most
``VISIT_BLOCKS`` blocks from where it stopped, as many blocks as the group's slowest; every lane
of a group computes every block, see ``solve_schedule``); the
share of those flops that active lanes need is shown too.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import sys
import time

import _harness as H

jax = H.setup_jax()

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxmanip import (  # noqa: E402
    load_model,
    params_from_config,
    reachable,
    solve_forces_batch,
)
from jaxmanip.kernels import friction_batch  # noqa: E402
from jaxmanip.kernels.collision import plate_pairs  # noqa: E402
from jaxmanip.planning.local_planner import (  # noqa: E402
    _choices,
    _chunks,
    batch_force_problems,
    batch_geometric_checks,
    check_instant,
    chunk_step,
    initial_state,
    instance_result,
    instances,
    integrate_chunk,
    velocity_field_batch,
)

lax = jax.lax

SUMMED = ("integration", "geometric", "solve_inputs", "solve")  # what bookkeeping is the rest of
STAGES = (
    ("velocity", "velocity field (2 per step)"),
    ("integration_rest", "integration less velocity field"),
    ("geometric", "geometric checks"),
    ("solve_inputs", "solve inputs (eq. 10, 11, v_rel)"),
    ("solve", "force solve"),
    ("bookkeeping", "bookkeeping (total - the others)"),
)


# ------------------------------------------------------------------ the real call's inputs


def capture(model, params, edges):
    """``local_planner.chunk_step``, the real loop's body, as a scan over all K chunks: each
    chunk's ``ChunkTrace`` (leading axis K) and the verdicts of the last state. The chunks it
    runs while some instance is alive see exactly the real call's values (after that every
    instance keeps its state, as in the real loop)."""
    edge, mode, _ = _choices(params, edges)
    b = instances(params, edge, mode)
    K = _chunks(params)[1]
    step = lambda s, _: chunk_step(model, params, b, s)  # noqa: E731
    s, trace = lax.scan(step, initial_state(model, params, b), None, length=K)
    res = instance_result(params, edge, s)
    verdict = dict(
        feasible=res.feasible, first_fail=res.first_fail, reason=res.reason, cost=res.cost
    )
    return verdict, trace


capture_jit = jax.jit(capture)


# ------------------------------------------------------------------ the stages


def st_velocity(model, params, b, q_s, qm_s, t_s, tm_s):
    """The velocity field at every sample (S, B, ...) and its midpoint, in a scan, as
    ``integrate_chunk`` calls it (``velocity_field_batch``)."""

    def vel(e, m, q, t, xi):
        return velocity_field_batch(model, params, e, m, q, t, xi)

    def step(_, x):
        q, qm, t, tm = x
        k1, inst = vel(b.edge, b.mode, q, t, b.xi)
        k2, _ = vel(b.edge, b.mode, qm, tm, b.xi)
        return None, (k1, k2, inst)

    return lax.scan(step, None, (q_s, qm_s, t_s, tm_s))[1]


def st_integration(model, params, b, q0_k, i0_k):
    """``integrate_chunk`` of every chunk (K', B, J) from its first q."""
    return lax.map(lambda x: integrate_chunk(model, params, b, *x), (q0_k, i0_k))


def st_geometric(model, params, steps_k, read_k):
    """``batch_geometric_checks`` of every chunk's B C steps."""
    return lax.map(lambda x: batch_geometric_checks(model, params, *x), (steps_k, read_k))


def st_solve_inputs(model, params, steps_k, needed_k, geo_k):
    """``batch_force_problems`` of every chunk's B C steps."""
    f = functools.partial(batch_force_problems, model, params)
    return lax.map(lambda x: f(*x), (steps_k, needed_k, geo_k))


def st_solve(params, problem_k, active_k):
    """``friction_batch.solve_forces_batch`` of every chunk's B C force problems."""
    f = lambda p, a: solve_forces_batch(*p, params.solver, a)  # noqa: E731
    return lax.map(lambda x: f(*x), (problem_k, active_k))


def st_checks(model, params, steps_k, needed_k, geo_k):
    """The reference: ``check_instant`` vmapped over every chunk's B C steps."""
    f = jax.vmap(functools.partial(check_instant, model, params))
    return lax.map(
        lambda x: f(x[0].mode, x[0].q, x[0].qd, x[0].qdd, x[0].inst, *x[1:]),
        (steps_k, needed_k, geo_k),
    )


# ------------------------------------------------------------------ flops


def cost(compiled) -> tuple[float, int]:
    """XLA's flop count of a compiled program and the number of loops in its optimised HLO
    (XLA counts a loop's body once, whatever its trip count)."""
    ca = compiled.cost_analysis()
    if isinstance(ca, list | tuple):  # a list of per-module dicts in some jax versions
        ca = ca[0] if ca else {}
    return float((ca or {}).get("flops", float("nan"))), compiled.as_text().count(" while(")


@contextlib.contextmanager
def unrolled_loops(while_trips: int):
    """``jax.lax.fori_loop`` and ``while_loop`` unrolled in Python while active (static bounds;
    a while loop runs ``while_trips`` times: the solver's blocks without its early exit), so
    that XLA's flop count sees every iteration. For counting only."""
    saved = jax.lax.fori_loop, jax.lax.while_loop

    def fori_loop(lo, hi, body, init, **_):
        for i in range(int(lo), int(hi)):
            init = body(i, init)
        return init

    def while_loop(cond, body, init):
        for _ in range(while_trips):
            init = body(init)
        return init

    jax.lax.fori_loop, jax.lax.while_loop = fori_loop, while_loop
    try:
        yield
    finally:
        jax.lax.fori_loop, jax.lax.while_loop = saved


def solver_flops(params, args, lanes: int = 8) -> dict:
    """Flops per lane of ``solve_forces_batch`` over ``lanes`` lanes of ``args`` (G, w, Jc,
    tau0, sliding, slip with a leading lane axis): setup, and one block of ``inner`` ADMM
    steps, from the solver traced with its loops unrolled, 1 and 2 blocks (``early_exit``
    off: the blocks the batched while loop runs are counted from its iteration counts)."""
    G, w, Jc, tau0, sliding, slip = jax.tree.map(lambda a: a[:lanes], args)
    W, on = jnp.broadcast_to(params.W, tau0.shape), jnp.ones((lanes,), bool)
    out = {}
    for blocks in (1, 2):
        s = dataclasses.replace(params.solver, outer_iterations=blocks, early_exit=False)
        with unrolled_loops(blocks):
            f = jax.jit(lambda *a, s=s: solve_forces_batch(*a, s, on))
            out[blocks] = cost(f.lower(G, w, Jc, tau0, W, sliding, slip).compile())
    block = (out[2][0] - out[1][0]) / lanes
    return dict(
        setup=out[1][0] / lanes - block, block=block, loops=max(out[1][1], out[2][1]), lanes=lanes
    )


# ------------------------------------------------------------------ one batch size


def compiled_stage(fn, args):
    """Compile ``jit(fn)`` for ``args``, call it once (the warm-up); (its output, facts, a
    timed call)."""
    c = H.compile_timed(jax.jit(fn), *args)
    compiled, compile_s = c.executable, c.total_s
    flops, loops = cost(compiled)
    out = jax.block_until_ready(compiled(*args))
    info = dict(compile_s=compile_s, flops_body=flops, loops=loops)
    return out, info, lambda: jax.block_until_ready(compiled(*args))


def round_robin(calls: dict, reps: int, budget: float) -> dict:
    """Every program once per round, ``reps`` rounds or until ``budget`` seconds, all warmed
    up already (``_harness.interleaved``): per program its least (``time``), median, all."""
    return {
        k: dict(time=v["min"], **v)
        for k, v in H.interleaved(calls, reps, warmup=0, budget_s=budget).items()
    }


def solve_schedule(blocks, active, settings) -> tuple[float, float, list]:
    """What ``friction_batch.solve_forces_batch`` runs for one chunk of L lanes, from the blocks each
    lane ran (``iterations // inner``, (L,)) and the active mask (L,): (lane-blocks run, lane
    setups run, the blocks of each visit; every lane of a visit's group computes every block of
    it). Up to ``LOCKSTEP_LANES`` lanes (or without the early exit) one lockstep run; else the
    visits of ``friction_batch._visits``: the pending lanes, first in index order, gathered into
    the smallest group of ``group_sizes(L)`` that holds them all (else the largest), each at most
    ``VISIT_BLOCKS`` blocks from where it stopped."""
    L = blocks.shape[0]
    need = np.where(active, blocks, 0)
    most = int(need.max()) if need.size else 0
    if not settings.early_exit or L <= friction_batch.LOCKSTEP_LANES:
        return float(L * most), float(L), [most]
    sizes, done, runs, work = friction_batch.group_sizes(L), np.zeros(L, int), [], 0.0
    while (pending := np.flatnonzero(done < need)).size:
        cap = next((c for c in sizes if c >= pending.size), sizes[-1])
        idx = pending[:cap]
        step = np.minimum(need[idx] - done[idx], friction_batch.VISIT_BLOCKS)
        done[idx] += step
        runs.append(int(step.max()))
        work += cap * runs[-1]
    return work, float(L), runs


def _same(x, y) -> bool:
    """Two pytrees of the same structure with equal leaves (NaN equal to NaN)."""
    lx, ly = [[np.asarray(a) for a in jax.tree.leaves(t)] for t in (x, y)]
    eq = lambda a, b: np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")  # noqa: E731
    return len(lx) == len(ly) and all(eq(a, b) for a, b in zip(lx, ly, strict=True))


def _max_rel(x, y) -> float:
    """The largest relative difference between the finite float leaves of two pytrees of the
    same structure (0 where both are equal, NaN at equal places counted equal)."""
    worst = 0.0
    for a, b in zip(jax.tree.leaves(x), jax.tree.leaves(y), strict=True):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype.kind != "f":
            continue
        both = np.isfinite(a) & np.isfinite(b)
        d = np.abs(a - b)[both] / np.maximum(np.maximum(np.abs(a), np.abs(b))[both], 1e-300)
        worst = max(worst, float(d.max()) if d.size else 0.0)
    return worst


def real_call(model, params, edges, row: dict):
    """The whole call compiled and run, and its inputs by stage (``capture``): (its timed
    call, the traces of the chunks the real while loop runs); ``row`` gets the facts and how
    many (edge, mode) verdicts of the capture differ from the call's."""
    E, N, K = edges.q_A.shape[0], len(params.modes), _chunks(params)[1]
    c = H.compile_timed(reachable, model, params, edges)
    comp, row["total_compile_s"] = c.executable, c.total_s
    res = jax.block_until_ready(comp(model, params, edges))
    row["reachable"] = int(np.sum(np.asarray(res.reachable)))
    t0 = time.perf_counter()
    verdict, rec = jax.block_until_ready(capture_jit(model, params, edges))
    row["capture_s"] = time.perf_counter() - t0  # compile (cached for the first E) and run
    diff = {}
    for key in ("feasible", "first_fail", "reason", "cost"):
        a = np.asarray(verdict[key]).reshape(E, N)
        b = np.asarray(getattr(res, key))
        same = (a == b) | (np.isinf(a) & np.isinf(b)) if key == "cost" else a == b
        diff[key] = int(np.sum(~same))
    row["capture_differs"] = diff
    alive = np.asarray(jnp.any(rec.alive, axis=1))
    kf = int(np.argmin(alive)) if not alive.all() else K  # chunks the real while loop runs
    row["chunks_run"], row["chunks"], row["chunk"] = kf, K, params.chunk
    call = lambda: jax.block_until_ready(comp(model, params, edges))  # noqa: E731
    return call, jax.tree.map(lambda a: a[:kf], rec)


def stage_programs(model, params, edges, rec, with_checks, row: dict):
    """Every stage as its own compiled program on the recorded inputs ``rec`` (K' chunks):
    (facts per stage, a timed call per stage, the outputs the flop count needs)."""
    kf, C_ = row["chunks_run"], params.chunk
    bi = instances(params, *_choices(params, edges)[:2])
    B, S = bi.h.shape[0], kf * C_  # instances, samples integrated
    per_sample = lambda a: jnp.swapaxes(a, 1, 2).reshape(S, B, -1)  # noqa: E731  (K', B, C, J)
    q_s, qd_s = per_sample(rec.chunk.q), per_sample(rec.chunk.qd)  # (S, B, J)
    t_s = bi.edge.dT[None, :] * (jnp.arange(S, dtype=bi.h.dtype)[:, None] / bi.denom)  # (S, B)
    qm_s, tm_s = q_s + 0.5 * bi.h[None, :, None] * qd_s, t_s + 0.5 * bi.h[None, :]
    steps = rec.window.steps
    programs = dict(
        velocity=(st_velocity, (model, params, bi, q_s, qm_s, t_s, tm_s)),
        integration=(st_integration, (model, params, bi, rec.chunk.q[:, :, 0], rec.chunk.i0)),
        geometric=(st_geometric, (model, params, steps, rec.read)),
        solve_inputs=(st_solve_inputs, (model, params, steps, rec.needed, rec.geo)),
        solve=(st_solve, (params, rec.problem, rec.active)),
    )
    if with_checks:  # the reference: all of check_instant, vmap(solve_forces) for the solves
        programs["checks"] = (st_checks, (model, params, steps, rec.needed, rec.geo))
    stages, calls, out = {}, {}, {}
    for k, (fn, args) in programs.items():
        out[k], stages[k], calls[k] = compiled_stage(fn, args)
    # each stage's answer against the one the real loop's body computed on the way (compiled
    # alone, a stage may round differently in the last bit: XLA fuses it otherwise)
    row["stage_outputs_differ"] = dict(
        geometric=not _same(out["geometric"], rec.geo),
        solve_inputs=not _same(out["solve_inputs"], (rec.problem, rec.active)),
    )
    row["solve_inputs_max_rel"] = _max_rel(out["solve_inputs"], (rec.problem, rec.active))
    if with_checks:  # the force solves against check_instant's own (its L)
        a_np, sol = np.asarray(rec.active), out["solve"]
        L, cost = np.asarray(out["checks"].L)[a_np], np.asarray(sol.cost)[a_np]
        row["solve_cost_differs"] = int(np.sum(L != cost))
        # the batch-minor solve sums in another order than vmap(solve_forces): rounding only
        both = np.isfinite(L) & np.isfinite(cost)
        rel = np.abs(L - cost)[both] / np.maximum(np.abs(L[both]), 1e-300)
        row["solve_cost_max_rel"] = float(rel.max()) if rel.size else 0.0
        row["solve_cost_finite_differs"] = int(np.sum(np.isfinite(L) != np.isfinite(cost)))
    return stages, calls, out


def stage_flops(model, params, rec, stages, sol, row: dict, cache) -> dict:
    """Flops executed (every lane of every batched op), per stage: the stage programs' loop
    bodies (one sample, or one chunk) times their trip counts; the force solve from its
    unrolled lanes and the blocks ``solve_forces_batch`` ran (``row["solve_detail"]``, with
    the share the active lanes need)."""
    kf, S = row["chunks_run"], row["chunks_run"] * params.chunk
    a_np = np.asarray(rec.active)
    blocks = np.asarray(sol.iterations) // params.solver.inner_iterations  # (kf, B C) per lane
    sched = [solve_schedule(bl, ac, params.solver) for bl, ac in zip(blocks, a_np, strict=True)]
    if "solver" not in cache:  # per lane: the same for every E
        p0 = jax.tree.map(lambda a: a[0], rec.problem)
        cache["solver"] = solver_flops(params, (p0.G, p0.w, p0.Jc, p0.tau0, p0.sliding, p0.slip))
    sf = row["solver_flops"] = cache["solver"]
    solve_exec = sum(sf["setup"] * n_setup + sf["block"] * n_block for n_block, n_setup, _ in sched)
    solve_useful = float(np.sum(a_np * (sf["setup"] + blocks * sf["block"])))
    body = {k: stages[k]["flops_body"] for k in ("velocity", "integration", "geometric")}
    body["solve_inputs"] = stages["solve_inputs"]["flops_body"]
    # the scans over chunks and samples; the geometric checks' round of exact plate distances
    expected_loops = dict(velocity=1, integration=2, solve_inputs=1)
    expected_loops["geometric"] = 2 if plate_pairs(model) else 1
    row["extra_loops"] = {
        k: stages[k]["loops"] - n for k, n in expected_loops.items() if stages[k]["loops"] != n
    }
    row["solve_detail"] = dict(
        solves_active=int(a_np.sum()), lanes=int(a_np.size),
        blocks_active_median=float(np.median(blocks[a_np])) if a_np.any() else None,
        blocks_run_per_chunk=[runs for _, _, runs in sched],
        lanes_at_cap=int(np.sum(a_np & (blocks >= params.solver.outer_iterations))),
        useful_share=solve_useful / solve_exec if solve_exec else None,
    )  # fmt: skip
    return dict(
        velocity=S * body["velocity"],
        integration=S * body["integration"],
        integration_rest=S * (body["integration"] - body["velocity"]),
        geometric=kf * body["geometric"],
        solve_inputs=kf * body["solve_inputs"],
        solve=solve_exec,
    )


def run_size(model, params, edges, reps, budget, with_checks, cache) -> dict:
    """One E: the whole call and its stages, compiled, checked and timed side by side."""
    E, N, T = edges.q_A.shape[0], len(params.modes), params.steps
    units = E * N * T  # (mode, step) pairs
    row = dict(E=E, B=E * N, units=units)
    call, rec = real_call(model, params, edges, row)
    stages, calls, out = stage_programs(model, params, edges, rec, with_checks, row)
    # timed side by side, once everything is compiled
    tm = round_robin({"total": call, **calls}, reps, budget)
    row["total"] = tm.pop("total")
    for k, v in tm.items():
        stages[k].update(v)
    total = row["total"]["time"]
    stages["integration_rest"] = dict(
        time=stages["integration"]["time"] - stages["velocity"]["time"]
    )
    stages["bookkeeping"] = dict(time=total - sum(stages[k]["time"] for k in SUMMED))
    flops = stage_flops(model, params, rec, stages, out["solve"], row, cache)
    for k, v in stages.items():
        v["per_unit_s"] = v["time"] / units
        v["share"] = v["time"] / total
        f = flops.get(k)
        v["flops"] = f
        v["flops_per_unit"] = None if f is None else f / units
        v["gflops"] = None if f is None or v["time"] <= 0 else f / v["time"] / 1e9
    all_flops = sum(flops[k] for k in SUMMED)
    row["total"].update(
        per_unit_s=total / units, flops_per_unit=all_flops / units, gflops=all_flops / total / 1e9
    )
    row["stages"] = stages
    dom = max((k for k, _ in STAGES), key=lambda k: stages[k]["time"])
    row["dominant"] = dom
    print(
        f"E={E}: total {H.fmt_time(total / units)}/(mode, step) ({H.fmt_time(total)}/call), "
        f"{row['chunks_run']}/{row['chunks']} chunks; "
        + ", ".join(f"{k} {H.fmt_time(stages[k]['per_unit_s'])}" for k, _ in STAGES)
        + f"; capture differs {row['capture_differs']}; stage outputs differ "
        + f"{row['stage_outputs_differ']}; dominant: {dom}; compile "
        + ", ".join(f"{k} {v['compile_s']:.1f} s" for k, v in stages.items() if "compile_s" in v)
        + f", reachable {row['total_compile_s']:.1f} s, capture {row['capture_s']:.1f} s",
        flush=True,
    )
    return row


def main(argv=None):
    ap = H.arguments(__doc__, quick="E = 1, 16 (about 4 minutes on 2 cores)")
    ap.add_argument("--sizes", default=None, help="comma-separated E (default 1,16,64,256)")
    ap.add_argument("--angle", type=float, default=45.0, help="subgoal rotations within +-deg")
    ap.add_argument(
        "--checks", action="store_true", help="the check_instant reference with --quick"
    )
    args = H.parse(ap, argv, render)
    mode = "quick" if args.quick else "full"
    if args.sizes:
        sizes = tuple(int(s) for s in args.sizes.split(","))
    else:
        sizes = (1, 16) if args.quick else (1, 16, 64, 256)
    reps = 9
    budget = 45.0 if args.quick else 150.0  # seconds of timed rounds per E
    base = H.paper_config()
    cfg = H.with_subgoal_angle(base, args.angle)
    model = load_model(cfg)
    params = params_from_config(cfg, model)
    info = H.machine("float64")
    print(H.machine_line(info, mode), flush=True)
    t_start = time.perf_counter()

    edges_all = H.bench_edges(cfg, model, max(sizes))
    rows, cache = [], {}
    for E in sizes:
        edges = H.edges_slice(edges_all, 0, E)
        rows.append(
            run_size(model, params, edges, reps, budget, args.checks or not args.quick, cache)
        )
    H.finish(info)
    out = dict(
        mode=mode, machine=info, angle_deg=args.angle, N=len(params.modes), T=params.steps,
        chunk=params.chunk, solver=dict(outer=params.solver.outer_iterations,
        inner=params.solver.inner_iterations, early_exit=params.solver.early_exit),
        sizes=rows, wall_s=time.perf_counter() - t_start,
        maxrss_mib=H.maxrss_mib(),
    )  # fmt: skip
    H.publish("bench_stages", out, render, write_md=not args.no_md)
    return out


# ------------------------------------------------------------------ RESULTS.md


def _gf(v):
    return "-" if v is None else f"{v:.2f}"


def _kf(v):
    return "-" if v is None else f"{v / 1e3:.1f} k"


def render(o) -> str:
    rows = o["sizes"]
    Es = [r["E"] for r in rows]
    head = ["stage"]
    for E in Es:
        head += [f"E={E}: per (mode, step)", "share", "flops", "GFLOP/s"]
    body = []

    def line(name, get):
        cells = [name]
        for r in rows:
            v = get(r)
            cells += [
                H.fmt_time(v["per_unit_s"]),
                f"{100 * v['share']:.0f} %" if "share" in v else "100 %",
                _kf(v.get("flops_per_unit")),
                _gf(v.get("gflops")),
            ]
        body.append(cells)

    for key, label in STAGES:
        line(label, lambda r, key=key: r["stages"][key])
    line("**whole `reachable()` call**", lambda r: r["total"])
    line("ref.: integration incl. velocity field", lambda r: r["stages"]["integration"])
    if all("checks" in r["stages"] for r in rows):
        line("ref.: `check_instant` as called (all checks)", lambda r: r["stages"]["checks"])
    r0 = rows[0]
    st0 = r0["stages"]
    n_s = r0["chunks_run"] * r0["chunk"] * r0["B"]  # samples x instances of the first E
    lp = sorted({k for r in rows for k in r["extra_loops"]})
    dom = "; ".join(
        f"E = {r['E']}: {dict(STAGES)[r['dominant']]} "
        f"({100 * r['stages'][r['dominant']]['share']:.0f} % of the call)"
        for r in rows
    )
    ratio = _ratio_text(rows)
    lines = [
        "### REACHABLE by stage (`bench/bench_stages.py`, issue 15)",
        "",
        H.machine_line(o["machine"], o["mode"]),
        f"One `reachable()` call, N = {o['N']} modes x T = {o['T']} samples per edge, chunks of "
        f"{o['chunk']}, solver {o['solver']['outer']} x {o['solver']['inner']} ADMM steps with "
        f"early exit; edges as in bench_reachable (+-{o['angle_deg']:g} deg). Each stage timed as "
        "its own jitted, vmapped program on the inputs the real call sees (timed in rounds, "
        "each program once per round after a warm-up, the least of the rounds: the machine is "
        "shared), per (mode, step) = time / (E N T). "
        "Flops: XLA `cost_analysis()` of each stage program's loop body (one sample or one "
        "chunk; XLA counts a loop body once) times its trip count; the force solve: setup + "
        "the blocks `solve_forces_batch` runs (its visits of gathered pending lanes "
        "; every lane of a group computes every block of its visit), per lane from the "
        "solver vmapped with its loops unrolled. GFLOP/s = flops / time.",
        "",
        H.md_table(head, body),
        "",
        f"**Dominant stage**: {dom}.{ratio} Bookkeeping is a difference of separately timed "
        "programs: a few us per (mode, step) either way is noise.",
        "",
        f"Per instance at E = {r0['E']} (XLA flops): velocity field "
        f"{_kf(st0['velocity']['flops'] / (2 * n_s))} per evaluation, geometric checks "
        f"{_kf(st0['geometric']['flops'] / n_s)} per sample, solve inputs "
        f"{_kf(st0['solve_inputs']['flops'] / n_s)}, force solve setup "
        f"{_kf(r0['solver_flops']['setup'])} + {_kf(r0['solver_flops']['block'])} per block"
        + (f" (loops left inside: {', '.join(lp)}: lower bounds)" if lp else "")
        + ".",
        "",
        "Force solve: " + "; ".join(_solve_text(o, r) for r in rows) + ".",
        "",
        "Runs: " + "; ".join(_run_text(r) for r in rows) + f". Wall time of the bench "
        f"{o['wall_s']:.0f} s.",
    ]
    return "\n".join(lines)


def _ratio_text(rows) -> str:
    if len(rows) < 2:
        return ""
    a, b = rows[0], rows[-1]
    return (
        f" Per (mode, step), E = {b['E']} against E = {a['E']}: whole call "
        f"{b['total']['per_unit_s'] / a['total']['per_unit_s']:.2f}x, "
        + ", ".join(
            f"{dict(STAGES)[k]} {b['stages'][k]['per_unit_s'] / a['stages'][k]['per_unit_s']:.2f}x"
            for k, _ in STAGES
            if k != "bookkeeping" and a["stages"][k]["per_unit_s"] > 0
        )
        + "."
    )


def _solve_text(o, r) -> str:
    d = r["solve_detail"]
    share = "-" if d["useful_share"] is None else f"{100 * d['useful_share']:.0f} %"
    return (
        f"E = {r['E']}: {d['solves_active']} active solves of {d['lanes']} lanes, median "
        f"{d['blocks_active_median']} blocks of {o['solver']['inner']} steps, blocks run per "
        f"chunk (each visit) {d['blocks_run_per_chunk']} ({d['lanes_at_cap']} "
        f"active solves ran all {o['solver']['outer']} blocks), active lanes' share of the "
        f"solve's flops {share}"
    )


def _run_text(r) -> str:
    differ = [k for k, v in r.get("stage_outputs_differ", {}).items() if v]
    return (
        f"E = {r['E']}: {r['reachable']}/{r['E']} reachable, {r['chunks_run']}/{r['chunks']} "
        f"chunks run, call {H.fmt_time(r['total']['min'])} least, "
        f"{H.fmt_time(r['total']['median'])} median of {r['total']['reps']} rounds (compile "
        f"{r['total_compile_s']:.1f} s), inputs differ from the call's verdicts in "
        f"{sum(r['capture_differs'].values())} (edge, mode) fields, stage outputs from the "
        f"loop's own in {', '.join(differ) or 'none'} (solve inputs at most "
        f"{r.get('solve_inputs_max_rel', float('nan')):.1e} relative)"
        + (
            f", the force solves' costs from `check_instant`'s in {r['solve_cost_differs']}"
            f" (at most {r.get('solve_cost_max_rel', float('nan')):.1e} relative; finite"
            f" against not in {r.get('solve_cost_finite_differs', '-')})"
            if "solve_cost_differs" in r
            else ""
        )
    )


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
