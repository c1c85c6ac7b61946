"""One REACHABLE call by stage (issue 15): where the time of a (mode, step) goes, and how many
flops it does there.

    python bench/bench_stages.py --quick                # E = 1, 16
    python bench/bench_stages.py --sizes 1,16,64,256    # the full run (also the default)

Edges: ``bench_reachable.make_edges`` (X_init -> X_goal, then X_init -> subgoals within
``--angle`` deg). For every E the whole ``reachable()`` call is compiled and timed, then each
stage as its own jitted program on the inputs the real call sees:

- inputs: a copy of ``integrate_and_check``'s chunk loop (a scan over the K chunks, with the
  real loop's state updates, so that instances that failed keep re-computing their frozen state
  as they do in the real call) records every chunk's inputs; its verdicts, first failing steps,
  reasons and costs are checked against ``reachable()``'s, and only the chunks the real while
  loop runs (while any instance is alive) are used;
- velocity field: ``velocity_field`` vmapped over the B = E N (edge, mode) instances, in a
  ``lax.scan`` over the samples, twice per sample (at q and at the midpoint), as
  ``integrate_and_check``'s ``integrate`` calls it;
- integration: the midpoint scan itself (the velocity field included), chunk by chunk from each
  chunk's starting q; "integration less velocity field" is the difference;
- geometric checks: ``geometric_checks`` vmapped over the B C samples of a chunk, chunk by chunk;
- solve inputs: the object wrench (eq. 10), the free-hand inverse dynamics (eq. 11) and the
  relative contact velocities that ``check_instant`` computes before its solve;
- force solve: ``friction.solve_forces`` vmapped over the B C samples of a chunk with the real
  call's ``active`` mask and ``params.solver``;
- bookkeeping: the whole call less integration, geometric checks, solve inputs and force solve
  (the chunk loop's buffers, accelerations, verdicts, the cost, OPTIMAL_CM's pick);
- reference (not with ``--quick`` unless ``--checks``): ``check_instant`` over the chunk as the real call calls it
  (all of the checks; its force solves' costs are compared with the stage's).

Times: once every program of an E is compiled and has run once (the warm-up), they are timed
in rounds, each once per round (``_common.timeit``), so that all see the same load; the least
of the rounds (other sessions share the cores; medians and all times are in the JSON), given
per (mode, step): divided by E N T (T samples per edge), whatever the real call computes
besides (padded samples, dead instances). Flops:
XLA's ``cost_analysis()['flops']``, which counts the body of a loop once whatever its trip
count: each stage program's loop body (one sample or one chunk of the batch) times its trip
count, and for the force solve ``solve_forces`` vmapped over 8 lanes and traced with its loops
unrolled (``early_exit`` off, 1 and 2 blocks): per lane setup + blocks x (one block), with the
blocks the batched while loop runs (the most any active lane of the chunk needs: under vmap
every lane computes every block); the share of those flops that active lanes need is shown too.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
import types

import _common as C

jax = C.setup_jax()

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from bench_reachable import make_edges  # noqa: E402

from jaxmanip import dynamics, friction, geometry  # noqa: E402
from jaxmanip.config import load_config, load_model  # noqa: E402
from jaxmanip.contact import SLIDING  # noqa: E402
from jaxmanip.local_planner import (  # noqa: E402
    LAG,
    _chunks,
    _instances,
    check_instant,
    geometric_checks,
    reachable,
    sample_accelerations,
    velocity_field,
)
from jaxmanip.params import params_from_config  # noqa: E402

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
    """``integrate_and_check``'s chunk loop (local_planner.py) as a scan over all K chunks,
    recording each chunk's inputs (leading axis K). Its state updates are the real loop's, so
    the chunks it runs while some instance is alive see exactly the real call's values."""
    edge, mode = _instances(model, params, edges)
    T = params.steps
    C_, K, Tp = _chunks(params)
    B, J_n = edge.q_A.shape
    dt = edge.q_A.dtype
    denom = jnp.asarray(T - 1, dt)
    h = edge.dT * (1 / denom)
    vel = jax.vmap(lambda e, m, q, t: velocity_field(model, params, e, m, q, t))
    geo_flat = jax.vmap(lambda m, q, inst: geometric_checks(model, params, m, q, inst))
    check_flat = jax.vmap(
        lambda m, q, qd, qdd, inst, act, geo: check_instant(
            model, params, m, q, qd, qdd, inst, act, geo
        )
    )

    def time_of(i):
        return edge.dT * (i.astype(dt) / denom)

    def integrate(q, i):
        t = time_of(i)
        k1, inst = vel(edge, mode, q, t)
        k2, _ = vel(edge, mode, q + 0.5 * h[:, None] * k1, t + 0.5 * h)
        return q + h[:, None] * k2, (q, k1, inst)

    inst_shape = jax.eval_shape(
        lambda e, m, q, t: velocity_field(model, params, e, m, q, t),
        jax.tree.map(lambda a: a[0], edge),
        mode[0],
        edge.q_A[0],
        edge.dT[0],
    )[1]
    zeros = lambda *s: jnp.zeros((B, *s), dt)  # noqa: E731
    flat = lambda x: jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:]), x)  # noqa: E731
    state = dict(
        alive=jnp.ones(B, bool),
        first_fail=jnp.full(B, T, jnp.int32),
        reason=jnp.zeros(B, jnp.int32),
        q=edge.q_A,
        q_prev=jnp.repeat(edge.q_A[:, None], LAG, axis=1),
        qd_prev=zeros(LAG + 4, J_n),
        inst_prev=jax.tree.map(lambda a: jnp.zeros((B, LAG, *a.shape), a.dtype), inst_shape),
        L=zeros(Tp),
    )

    def body(s, k):
        i0 = k * C_
        q_end, (qs, qds, insts) = lax.scan(integrate, s["q"], i0 + jnp.arange(C_, dtype=jnp.int32))
        rec = dict(any_alive=jnp.any(s["alive"]), q0=s["q"], qs=qs, qds=qds)  # qs: (C, B, J)
        qs, qds = jnp.swapaxes(qs, 0, 1), jnp.swapaxes(qds, 0, 1)
        insts = jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), insts)
        cat = lambda a, b: jnp.concatenate([a, b[:, : C_ - LAG]], axis=1)  # noqa: E731
        q_c = cat(s["q_prev"], qs)
        inst_c = jax.tree.map(cat, s["inst_prev"], insts)
        qd_w = jnp.concatenate([s["qd_prev"], qds, jnp.zeros_like(qds[:, :2])], axis=1)
        idx = i0 - LAG + jnp.arange(C_, dtype=jnp.int32)
        qdd_c = jax.vmap(sample_accelerations, in_axes=(0, 0, None, None))(qd_w, h, idx, T)
        qd_c = qd_w[:, 4 : C_ + 4]
        valid = (idx >= 0) & (idx < T)
        m_c = jnp.repeat(mode, C_, axis=0)
        q_f, qd_f, qdd_f, inst_f = flat((q_c, qd_c, qdd_c, inst_c))
        geo = geo_flat(m_c, q_f, inst_f)
        geo_ok = jnp.all(jnp.stack(geo), axis=0).reshape(B, C_) | ~valid[None]
        needed = s["alive"][:, None] & (jnp.cumsum(~geo_ok, axis=1) == 0)
        reason, L = check_flat(m_c, q_f, qd_f, qdd_f, inst_f, needed.reshape(-1), geo)[:2]
        reason = jnp.where(valid[None], reason.reshape(B, C_), 0)
        bad = reason != 0
        fails = jnp.any(bad, axis=1)
        j = jnp.argmax(bad, axis=1).astype(jnp.int32)
        live = s["alive"]
        keep = lambda a, b: jnp.where(live.reshape(-1, *([1] * (a.ndim - 1))), a, b)  # noqa: E731
        upd = lax.dynamic_update_slice_in_dim(s["L"], L.reshape(B, C_), i0, axis=1)
        new = dict(
            alive=live & ~fails,
            first_fail=jnp.where(live & fails, idx[j], s["first_fail"]),
            reason=jnp.where(
                live & fails, jnp.take_along_axis(reason, j[:, None], 1)[:, 0], s["reason"]
            ),
            q=keep(q_end, s["q"]),
            q_prev=keep(qs[:, -LAG:], s["q_prev"]),
            qd_prev=keep(
                jnp.concatenate([s["qd_prev"], qds], axis=1)[:, -(LAG + 4) :], s["qd_prev"]
            ),
            inst_prev=jax.tree.map(lambda a, b: keep(a[:, -LAG:], b), insts, s["inst_prev"]),
            L=keep(upd, s["L"]),
        )
        rec.update(q_f=q_f, qd_f=qd_f, qdd_f=qdd_f, inst_f=inst_f, needed=needed.reshape(-1))
        return new, rec

    s, rec = lax.scan(body, state, jnp.arange(K, dtype=jnp.int32))
    t = jax.vmap(lambda dT: geometry.edge_times(T, dT, dtype=dt))(edge.dT)
    L = s["L"][:, LAG : T + LAG]
    cost = jnp.sum(0.5 * (L[:, 1:] + L[:, :-1]) * (t[:, 1:] - t[:, :-1]), axis=1)
    feasible = s["alive"] & jnp.isfinite(cost)
    verdict = dict(
        feasible=feasible,
        first_fail=s["first_fail"],
        reason=s["reason"],
        cost=jnp.where(feasible, cost, jnp.inf),
    )
    return verdict, rec


capture_jit = jax.jit(capture)


# ------------------------------------------------------------------ the stages


def st_velocity(model, params, edge, mode, q_s, qm_s, t_s, tm_s):
    """The velocity field at every sample (S, B, ...) and its midpoint, in a scan."""
    vel = jax.vmap(lambda e, m, q, t: velocity_field(model, params, e, m, q, t))

    def step(_, x):
        q, qm, t, tm = x
        k1, inst = vel(edge, mode, q, t)
        k2, _ = vel(edge, mode, qm, tm)
        return None, (k1, k2, inst)

    return lax.scan(step, None, (q_s, qm_s, t_s, tm_s))[1]


def st_integration(model, params, edge, mode, q0_k, i0_k):
    """The midpoint scan of every chunk (K', B, J) from its first q (``integrate``)."""
    T = params.steps
    C_ = params.chunk
    dt = edge.q_A.dtype
    denom = jnp.asarray(T - 1, dt)
    h = edge.dT * (1 / denom)
    vel = jax.vmap(lambda e, m, q, t: velocity_field(model, params, e, m, q, t))

    def integrate(q, i):
        t = edge.dT * (i.astype(dt) / denom)
        k1, inst = vel(edge, mode, q, t)
        k2, _ = vel(edge, mode, q + 0.5 * h[:, None] * k1, t + 0.5 * h)
        return q + h[:, None] * k2, (q, k1, inst)

    def chunk(_, x):
        q0, i0 = x
        return None, lax.scan(integrate, q0, i0 + jnp.arange(C_, dtype=jnp.int32))

    return lax.scan(chunk, None, (q0_k, i0_k))[1]


def st_geometric(model, params, m_c, q_k, inst_k):
    geo = jax.vmap(lambda m, q, inst: geometric_checks(model, params, m, q, inst))
    return lax.map(lambda x: geo(m_c, *x), (q_k, inst_k))


def _solve_inputs(model, params, mode, q, qd, qdd, inst):
    """What ``check_instant`` computes for ``solve_forces`` (one sample)."""
    cs, G, J, X = inst.cs, inst.G, inst.J, inst.X
    F = cs.point.shape[0]
    V = jnp.concatenate([X.vel, X.omega])
    v_rel = (G.T @ V - J @ qd).reshape(F, 3)
    w = dynamics.object_wrench(
        params.mass, params.inertia, X.rot, X.acc, X.omega, X.alpha, params.gravity
    )
    tau0 = dynamics.inverse_dynamics(model, q, qd, qdd, params.gravity)
    return w, tau0, v_rel[:, :2], jnp.asarray(mode) == SLIDING


def st_solve_inputs(model, params, m_c, q_k, qd_k, qdd_k, inst_k):
    f = jax.vmap(lambda m, q, qd, qdd, inst: _solve_inputs(model, params, m, q, qd, qdd, inst))
    return lax.map(lambda x: f(m_c, *x), (q_k, qd_k, qdd_k, inst_k))


def _solve_one(params, G, w, Jc, tau0, sliding, slip, active, settings=None):
    return friction.solve_forces(
        G, w, Jc, tau0, params.W, sliding, slip, settings or params.solver, active=active
    )


def st_solve(params, G_k, w_k, J_k, tau0_k, sliding_k, slip_k, active_k):
    f = jax.vmap(lambda *a: _solve_one(params, *a))
    return lax.map(lambda x: f(*x), (G_k, w_k, J_k, tau0_k, sliding_k, slip_k, active_k))


def st_checks(model, params, m_c, q_k, qd_k, qdd_k, inst_k, needed_k, geo_k):
    f = jax.vmap(
        lambda m, q, qd, qdd, inst, act, geo: check_instant(
            model, params, m, q, qd, qdd, inst, act, geo
        )
    )
    return lax.map(lambda x: f(m_c, *x), (q_k, qd_k, qdd_k, inst_k, needed_k, geo_k))


# ------------------------------------------------------------------ flops


def cost(compiled) -> tuple[float, int]:
    """XLA's flop count of a compiled program and the number of loops in its optimised HLO
    (XLA counts a loop's body once, whatever its trip count)."""
    ca = compiled.cost_analysis()
    if isinstance(ca, list | tuple):  # a list of per-module dicts in some jax versions
        ca = ca[0] if ca else {}
    return float((ca or {}).get("flops", float("nan"))), compiled.as_text().count(" while(")


class _UnrolledLax(types.SimpleNamespace):
    """``jax.lax`` with ``fori_loop`` unrolled in Python (static bounds), for flop counting."""

    def __getattr__(self, name):
        return getattr(jax.lax, name)

    @staticmethod
    def fori_loop(lo, hi, body, init, **_):
        x = init
        for i in range(int(lo), int(hi)):
            x = body(i, x)
        return x


def solver_flops(params, args, lanes: int = 8) -> dict:
    """Flops per lane of ``solve_forces`` vmapped over ``lanes`` lanes of ``args`` (G, w, Jc,
    tau0, sliding, slip with a leading lane axis): setup, and one block of ``inner`` ADMM
    steps, from the solver traced with its loops unrolled, 1 and 2 blocks (``early_exit``
    off: the blocks the batched while loop runs are counted from its iteration counts)."""
    args = jax.tree.map(lambda a: a[:lanes], args)
    on = jnp.ones((lanes,), bool)
    out = {}
    saved = friction.lax
    friction.lax = _UnrolledLax()
    try:
        for blocks in (1, 2):
            s = dataclasses.replace(params.solver, outer_iterations=blocks, early_exit=False)
            f = jax.vmap(lambda *a, s=s: _solve_one(params, *a, settings=s))
            out[blocks] = cost(jax.jit(f).lower(*args, on).compile())
    finally:
        friction.lax = saved
    block = (out[2][0] - out[1][0]) / lanes
    return dict(
        setup=out[1][0] / lanes - block, block=block, loops=max(out[1][1], out[2][1]), lanes=lanes
    )


# ------------------------------------------------------------------ one batch size


def compiled_stage(fn, args):
    """Compile ``jit(fn)`` for ``args``, call it once (the warm-up); (its output, facts, a
    timed call)."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    flops, loops = cost(compiled)
    out = jax.block_until_ready(compiled(*args))
    info = dict(compile_s=compile_s, flops_body=flops, loops=loops)
    return out, info, lambda: jax.block_until_ready(compiled(*args))


def round_robin(calls: dict, reps: int, budget: float) -> dict:
    """Every program once per round (``_common.timeit``, one run), ``reps`` rounds or until
    ``budget`` seconds: all see the same load. Per program: least, median and all times."""
    times = {k: [] for k in calls}
    start = time.perf_counter()
    for _ in range(reps):
        for k, f in calls.items():
            times[k].append(C.timeit(f, 1, 0)["min"])
        if time.perf_counter() - start > budget:
            break
    return {
        k: dict(time=min(v), min=min(v), median=statistics.median(v), reps=len(v), all=v)
        for k, v in times.items()
    }


def run_size(model, params, edges, reps, budget, with_checks, cache) -> dict:
    E = edges.q_A.shape[0]
    N, T = len(params.modes), params.steps
    C_, K, _ = _chunks(params)
    B = E * N
    units = E * N * T  # (mode, step) pairs
    row = dict(E=E, B=B, units=units)

    # the whole call
    t0 = time.perf_counter()
    comp = reachable.lower(model, params, edges).compile()
    row["total_compile_s"] = time.perf_counter() - t0
    res = jax.block_until_ready(comp(model, params, edges))
    calls = {"total": lambda: jax.block_until_ready(comp(model, params, edges))}
    row["reachable"] = int(np.sum(np.asarray(res.reachable)))

    # its inputs, stage by stage (verdicts checked against the real call)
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
    alive = np.asarray(rec["any_alive"])
    kf = int(np.argmin(alive)) if not alive.all() else K  # chunks the real while loop runs
    row["chunks_run"], row["chunks"], row["chunk"] = kf, K, C_
    rec = jax.tree.map(lambda a: a[:kf], rec)

    edge_b, mode_b = _instances(model, params, edges)
    dt = edge_b.q_A.dtype
    h = edge_b.dT * (1 / jnp.asarray(T - 1, dt))  # as integrate_and_check's
    S = kf * C_  # samples integrated
    i_s = jnp.arange(S, dtype=dt)
    t_s = edge_b.dT[None, :] * (i_s[:, None] / (T - 1))  # (S, B)
    q_s = rec["qs"].reshape(S, B, -1)
    qm_s = q_s + 0.5 * h[None, :, None] * rec["qds"].reshape(S, B, -1)
    tm_s = t_s + 0.5 * h[None, :]
    m_c = jnp.repeat(mode_b, C_, axis=0)
    stages = {}
    _, stages["velocity"], calls["velocity"] = compiled_stage(
        st_velocity, (model, params, edge_b, mode_b, q_s, qm_s, t_s, tm_s)
    )
    i0_k = jnp.arange(kf, dtype=jnp.int32) * C_
    _, stages["integration"], calls["integration"] = compiled_stage(
        st_integration, (model, params, edge_b, mode_b, rec["q0"], i0_k)
    )
    geo, stages["geometric"], calls["geometric"] = compiled_stage(
        st_geometric, (model, params, m_c, rec["q_f"], rec["inst_f"])
    )
    ins = (model, params, m_c, rec["q_f"], rec["qd_f"], rec["qdd_f"], rec["inst_f"])
    (w, tau0, slip, sliding), stages["solve_inputs"], calls["solve_inputs"] = compiled_stage(
        st_solve_inputs, ins
    )
    inst = rec["inst_f"]
    # check_instant solves where the chunk needs it and the sample's geometric checks pass
    active = rec["needed"] & jnp.all(jnp.stack(geo), axis=0)
    sol, stages["solve"], calls["solve"] = compiled_stage(
        st_solve, (params, inst.G, w, inst.J, tau0, sliding, slip, active)
    )
    if with_checks:  # the reference: all of check_instant as the real call calls it
        chk, stages["checks"], calls["checks"] = compiled_stage(
            st_checks,
            (model, params, m_c, rec["q_f"], rec["qd_f"], rec["qdd_f"], inst, rec["needed"], geo),
        )
    a_np = np.asarray(active)
    if with_checks:  # the force solves against check_instant's own (its L)
        row["solve_cost_differs"] = int(
            np.sum(np.asarray(chk[1])[a_np] != np.asarray(sol.cost)[a_np])
        )
    # timed side by side, once everything is compiled
    tm = round_robin(calls, reps, budget)
    row["total"] = tm.pop("total")
    for k, v in tm.items():
        stages[k].update(v)
    total = row["total"]["time"]
    stages["integration_rest"] = dict(
        time=stages["integration"]["time"] - stages["velocity"]["time"]
    )
    stages["bookkeeping"] = dict(time=total - sum(stages[k]["time"] for k in SUMMED))

    # flops executed (every lane of every batched op): the stage programs' loop bodies (one
    # sample, or one chunk) times their trip counts; the force solve from its unrolled lanes
    # and the blocks the batched while loop ran, with the share the active lanes need
    inner = params.solver.inner_iterations
    blocks = np.asarray(sol.iterations) // inner  # (kf, B C) blocks each lane ran
    max_blocks = blocks.max(axis=1)  # the batched while loop's trip count, per chunk
    if "solver" not in cache:  # per lane: the same for every E
        lane_args = jax.tree.map(lambda a: a[0], (inst.G, w, inst.J, tau0, sliding, slip))
        cache["solver"] = solver_flops(params, lane_args)
    sf = cache["solver"]
    lanes = B * C_
    solve_exec = float(np.sum(lanes * sf["setup"] + lanes * max_blocks * sf["block"]))
    solve_useful = float(np.sum(a_np * (sf["setup"] + blocks * sf["block"])))
    body = {
        k: stages[k]["flops_body"] for k in ("velocity", "integration", "geometric", "solve_inputs")
    }
    flops = dict(
        velocity=S * body["velocity"],
        integration=S * body["integration"],
        integration_rest=S * (body["integration"] - body["velocity"]),
        geometric=kf * body["geometric"],
        solve_inputs=kf * body["solve_inputs"],
        solve=solve_exec,
    )
    expected_loops = dict(velocity=1, integration=2, geometric=1, solve_inputs=1)
    row["extra_loops"] = {
        k: stages[k]["loops"] - n for k, n in expected_loops.items() if stages[k]["loops"] != n
    }
    row["solver_flops"] = sf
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
    row["solve_detail"] = dict(
        solves_active=int(a_np.sum()), lanes=int(a_np.size),
        blocks_active_median=float(np.median(blocks[a_np])) if a_np.any() else None,
        blocks_run_per_chunk=max_blocks.tolist(),
        lanes_at_cap=int(np.sum(a_np & (blocks >= params.solver.outer_iterations))),
        useful_share=solve_useful / solve_exec,
    )  # fmt: skip
    dom = max((k for k, _ in STAGES), key=lambda k: stages[k]["time"])
    row["dominant"] = dom
    print(
        f"E={E}: total {C.fmt_time(total / units)}/(mode, step) ({C.fmt_time(total)}/call), "
        f"{kf}/{K} chunks; "
        + ", ".join(f"{k} {C.fmt_time(stages[k]['per_unit_s'])}" for k, _ in STAGES)
        + f"; capture differs {diff}; dominant: {dom}; compile "
        + ", ".join(f"{k} {v['compile_s']:.1f} s" for k, v in stages.items() if "compile_s" in v)
        + f", reachable {row['total_compile_s']:.1f} s, capture {row['capture_s']:.1f} s",
        flush=True,
    )
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="E = 1, 16 (about 4 minutes on 2 cores)")
    ap.add_argument("--sizes", default=None, help="comma-separated E (default 1,16,64,256)")
    ap.add_argument("--angle", type=float, default=45.0, help="subgoal rotations within +-deg")
    ap.add_argument(
        "--checks", action="store_true", help="the check_instant reference with --quick"
    )
    ap.add_argument("--no-md", action="store_true", help="do not update RESULTS.md")
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    if args.sizes:
        sizes = tuple(int(s) for s in args.sizes.split(","))
    else:
        sizes = (1, 16) if args.quick else (1, 16, 64, 256)
    reps = 9
    budget = 45.0 if args.quick else 150.0  # seconds of timed rounds per E
    base = load_config()
    cfg = dataclasses.replace(
        base, planner=dataclasses.replace(base.planner, angle_range_deg=args.angle)
    )
    model = load_model(cfg)
    params = params_from_config(cfg, model)
    info = C.machine("float64")
    print(C.machine_line(info, mode), flush=True)
    t_start = time.perf_counter()

    edges_all = make_edges(cfg, model, max(sizes))
    rows, cache = [], {}
    for E in sizes:
        edges = jax.tree.map(lambda a: a[:E], edges_all)  # noqa: B023
        rows.append(
            run_size(model, params, edges, reps, budget, args.checks or not args.quick, cache)
        )
    info["load_after"] = [round(x, 2) for x in C.load_average()]
    out = dict(
        mode=mode, machine=info, angle_deg=args.angle, N=len(params.modes), T=params.steps,
        chunk=params.chunk, solver=dict(outer=params.solver.outer_iterations,
        inner=params.solver.inner_iterations, early_exit=params.solver.early_exit),
        sizes=rows, wall_s=time.perf_counter() - t_start,
        maxrss_mib=C.maxrss_mib(),
    )  # fmt: skip
    C.publish("bench_stages", out, render, write_md=not args.no_md)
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
                C.fmt_time(v["per_unit_s"]),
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
    ratio = ""
    if len(rows) > 1:
        a, b = rows[0], rows[-1]
        ratio = (
            f" Per (mode, step), E = {b['E']} against E = {a['E']}: whole call "
            f"{b['total']['per_unit_s'] / a['total']['per_unit_s']:.2f}x, "
            + ", ".join(
                f"{dict(STAGES)[k]} {b['stages'][k]['per_unit_s'] / a['stages'][k]['per_unit_s']:.2f}x"
                for k, _ in STAGES
                if k != "bookkeeping" and a["stages"][k]["per_unit_s"] > 0
            )
            + "."
        )
    sd = [
        f"E = {r['E']}: {r['solve_detail']['solves_active']} active solves of "
        f"{r['solve_detail']['lanes']} lanes, median {r['solve_detail']['blocks_active_median']} "
        f"blocks of {o['solver']['inner']} steps, blocks run per chunk "
        f"{r['solve_detail']['blocks_run_per_chunk']} ({r['solve_detail']['lanes_at_cap']} "
        f"active solves ran all {o['solver']['outer']} blocks), active lanes' share of the solve's flops "
        f"{100 * r['solve_detail']['useful_share']:.0f} %"
        for r in rows
    ]
    chk = [
        f"E = {r['E']}: {r['reachable']}/{r['E']} reachable, {r['chunks_run']}/{r['chunks']} "
        f"chunks run, call {C.fmt_time(r['total']['min'])} least, "
        f"{C.fmt_time(r['total']['median'])} median of {r['total']['reps']} rounds (compile "
        f"{r['total_compile_s']:.1f} s), inputs differ from the call's verdicts in "
        f"{sum(r['capture_differs'].values())} (edge, mode) fields"
        + (
            f", the force solves' costs from `check_instant`'s in {r['solve_cost_differs']}"
            if "solve_cost_differs" in r
            else ""
        )
        for r in rows
    ]
    lines = [
        "## REACHABLE by stage (`bench/bench_stages.py`, issue 15)",
        "",
        C.machine_line(o["machine"], o["mode"]),
        f"One `reachable()` call, N = {o['N']} modes x T = {o['T']} samples per edge, chunks of "
        f"{o['chunk']}, solver {o['solver']['outer']} x {o['solver']['inner']} ADMM steps with "
        f"early exit; edges as in bench_reachable (+-{o['angle_deg']:g} deg). Each stage timed as "
        "its own jitted, vmapped program on the inputs the real call sees (timed in rounds, "
        "each program once per round after a warm-up, the least of the rounds: the machine is "
        "shared), per (mode, step) = time / (E N T). "
        "Flops: XLA `cost_analysis()` of each stage program's loop body (one sample or one "
        "chunk; XLA counts a loop body once) times its trip count; the force solve: setup + "
        "the blocks the batched while loop runs (every lane computes every block), per lane "
        "from the solver vmapped with its loops unrolled. GFLOP/s = flops / time.",
        "",
        C.md_table(head, body),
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
        "Force solve: " + "; ".join(sd) + ".",
        "",
        "Runs: " + "; ".join(chk) + f". Wall time of the bench {o['wall_s']:.0f} s.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
