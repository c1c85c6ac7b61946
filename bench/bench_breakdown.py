"""Where REACHABLE's time goes: the integration (``lax.scan`` over steps, vmapped over edges
and modes: only E x N wide) against the per-step work (``(qd, qdd)`` and ``_check_instant``,
vmapped over edges, modes and steps: E x N x T wide), against the force solve alone at the
same width.

    python bench/bench_breakdown.py --quick   # E = 4
    python bench/bench_breakdown.py           # E = 16

The two parts are written here from the same kernels as ``reachable._edge_mode`` (the scan of
explicit midpoint steps; then the forward-mode derivatives and the checks per step), compiled
separately and timed apart from their compile.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import _common as C

jax = C.setup_jax()

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from bench_reachable import _derivs_check, make_edges  # noqa: E402

from jaxmanip import geometry  # noqa: E402
from jaxmanip.config import load_config, load_model  # noqa: E402
from jaxmanip.reachable import joint_velocity, params_from_config, reachable  # noqa: E402


def _integrate(model, params, edge, mode):
    """The joint trajectory (T, J) of one edge and mode, as ``_edge_mode`` integrates it."""
    T = params.steps
    t = geometry.edge_times(T, edge.dT, dtype=edge.q_A.dtype)
    h = t[1] - t[0]

    def vel(q, tt):
        return joint_velocity(model, params, edge, mode, q, tt)

    def step(q, tt):
        k1 = vel(q, tt)
        return q + h * vel(q + 0.5 * h * k1, tt + 0.5 * h), q

    q_last, qs = jax.lax.scan(step, edge.q_A, t[:-1])
    return jnp.concatenate([qs, q_last[None]], axis=0)


@jax.jit
def integrate(model, params, edges, modes):
    per_mode = jax.vmap(lambda e, m: _integrate(model, params, e, m), in_axes=(None, 0))
    return jax.vmap(lambda e: per_mode(e, modes))(edges)  # (E, N, T, J)


@jax.jit
def checks(model, params, edges, modes, qs):
    def one_edge(e, qs_e):
        t = geometry.edge_times(params.steps, e.dT, dtype=e.q_A.dtype)

        def one_mode(m, qs_m):
            return jax.vmap(lambda q, tt: _derivs_check(model, params, e, m, q, tt))(qs_m, t)

        return jax.vmap(one_mode)(modes, qs_e)

    return jax.vmap(one_edge)(edges, qs)  # (reason, L), each (E, N, T)


def timed(fn, *args, reps):
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))
    tm = C.timeit(lambda: jax.block_until_ready(compiled(*args)), reps, 0, 60)
    return out, compile_s, tm


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="under 3 minutes on 2 cores")
    ap.add_argument("--angle", type=float, default=45.0, help="subgoal rotations within +-deg")
    ap.add_argument("--no-md", action="store_true", help="do not update RESULTS.md")
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    E = 4 if args.quick else 16
    reps = 3 if args.quick else 5
    base = load_config()
    cfg = dataclasses.replace(
        base, planner=dataclasses.replace(base.planner, angle_range_deg=args.angle)
    )
    model = load_model(cfg)
    params = params_from_config(cfg, model)
    N, T = len(params.modes), params.steps
    info = C.machine("float64")
    print(C.machine_line(info, mode), flush=True)
    edges = make_edges(cfg, model, E)
    modes = jnp.asarray(np.array(params.modes, np.int32))

    qs, c_int, t_int = timed(integrate, model, params, edges, modes, reps=reps)
    print(f"integration: {C.fmt_time(t_int['median'] / E)}/edge, compile {c_int:.1f} s", flush=True)
    (reason, _), c_chk, t_chk = timed(checks, model, params, edges, modes, qs, reps=reps)
    print(f"checks: {C.fmt_time(t_chk['median'] / E)}/edge, compile {c_chk:.1f} s", flush=True)
    res, c_all, t_all = timed(reachable, model, params, edges, reps=reps)
    print(f"reachable: {C.fmt_time(t_all['median'] / E)}/edge, compile {c_all:.1f} s", flush=True)
    ok = np.asarray(reason) == 0
    feas = ok.all(axis=-1)
    same = bool(np.array_equal(feas, np.asarray(res.feasible)))
    info["load_after"] = [round(x, 2) for x in C.load_average()]
    out = dict(
        mode=mode, machine=info, E=E, N=N, T=T, angle_deg=args.angle,
        integration=dict(compile_s=c_int, per_edge_s=t_int["median"] / E,
                         per_edge_min_s=t_int["min"] / E, width=E * N, sequential_steps=T - 1),
        checks=dict(compile_s=c_chk, per_edge_s=t_chk["median"] / E,
                    per_edge_min_s=t_chk["min"] / E, width=E * N * T),
        reachable=dict(compile_s=c_all, per_edge_s=t_all["median"] / E,
                       per_edge_min_s=t_all["min"] / E),
        verdicts_equal=same,
    )  # fmt: skip
    path = C.write_json("bench_breakdown", out)
    md = render(out)
    print(md)
    if not args.no_md:
        C.update_section("bench_breakdown", md)
    print(f"wrote {path}")
    return out


def render(o) -> str:
    i, c, r = o["integration"], o["checks"], o["reachable"]
    rows = [
        [f"integration: scan of {i['sequential_steps']} midpoint steps, {i['width']} wide",
         C.fmt_time(i["per_edge_s"]), C.fmt_time(i["per_edge_min_s"]), f"{i['compile_s']:.1f} s"],
        [f"per-step (qd, qdd) + checks, {c['width']} wide", C.fmt_time(c["per_edge_s"]),
         C.fmt_time(c["per_edge_min_s"]), f"{c['compile_s']:.1f} s"],
        ["`reachable` (both, and OPTIMAL_CM)", C.fmt_time(r["per_edge_s"]),
         C.fmt_time(r["per_edge_min_s"]), f"{r['compile_s']:.1f} s"],
    ]  # fmt: skip
    return "\n".join(
        [
            "## REACHABLE breakdown (`bench/bench_breakdown.py`)",
            "",
            C.machine_line(o["machine"], o["mode"]),
            f"E = {o['E']} edges, N = {o['N']} modes, T = {o['T']} steps; subgoals within "
            f"+-{o['angle_deg']:g} deg. Verdicts of the split equal `reachable`'s: "
            f"{o['verdicts_equal']}.",
            "",
            C.md_table(["part", "per edge", "per edge (min)", "compile"], rows),
        ]
    )


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
