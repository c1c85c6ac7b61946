"""Batch-major against batch-minor (issue 24): the ADMM step, the whole force solve and the
velocity field alone, per lane, as the batch grows; side by side in one run.

    python bench/bench_layout.py --quick   # B = 36, 576
    python bench/bench_layout.py           # B = 36, 576, 2304, 9216

B lanes are what REACHABLE hands one kernel per chunk: E edges x N = 4 modes x C = 9 samples
(B = 36 is one edge, 576 sixteen, 2304 sixty-four, 9216 two hundred fifty-six).

- ADMM step: 100 steps in a ``fori_loop`` at a fixed penalty, per lane and step, of the one
  step there is (``friction_admm.admm_step``, written for lanes last). Batch-minor: on all B
  lanes, (n, B) iterates, (n, n, B) maps, products as reductions over the small axis.
  Batch-major: on lanes of one, vmapped over a leading lane axis (JAX's batching: (B, n, 1)
  iterates, (B, n, n, 1) maps). Records before the friction modules' split (2026-12-25) timed
  a single-instance step of its own, vmapped, for the batch-major column.
- Force solve: ``vmap(solve_forces)`` (a batch of one per lane, vmapped: every lane in lockstep
  until the slowest is decided) against ``solve_forces_batch`` (setup vmapped, the ADMM loop
  batch-minor, lanes solved in visits of gathered pending lanes), per lane, with their verdicts
  and step counts compared. Instances: bench_solver's (``_harness.force_instances``).
- Velocity field: ``local_planner.velocity_field`` vmapped over lanes with the batch first (as
  REACHABLE calls it) and with the batch last (``in_axes=-1``: JAX's own batching of the same
  kernel on batch-minor arrays; a hand-written batch-minor velocity field does not exist yet).

Every variant compiled apart from the timing; the least of a few calls, interleaved.
"""

from __future__ import annotations

import sys

import _harness as H

jax = H.setup_jax()

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax import lax  # noqa: E402

from jaxmanip import (  # noqa: E402
    SolverSettings,
    load_model,
    params_from_config,
    solve_forces,
    solve_forces_batch,
    velocity_field,
)
from jaxmanip.kernels.friction_admm import admm_step, project, to_minor, x_step_map  # noqa: E402
from jaxmanip.kernels.friction_problem import setup  # noqa: E402
from jaxmanip.testing import force_arguments  # noqa: E402

STEPS = 100


def side_by_side(fns: dict, reps: int) -> dict:
    """{name: least of ``reps`` interleaved calls [s]} (``_harness.interleaved``)."""
    return {k: v["min"] for k, v in H.interleaved(fns, reps).items()}


def admm_step_rows(args, B: int, reps: int) -> dict:
    s = SolverSettings()
    p = jax.jit(lambda *a: to_minor(jax.vmap(setup, in_axes=(0,) * 7 + (None,))(*a, s)))(*args)
    n = p.x_p.shape[0]
    M, c = jax.jit(x_step_map)(p, p.rho0)
    z0 = jax.jit(project)(p, jnp.zeros((n, B)))
    u0 = jnp.zeros((n, B))

    def minor(p, M, c, z, u):
        body = lambda _, zu: admm_step(p, M, c, *zu)[:2]  # noqa: E731
        return lax.fori_loop(0, STEPS, body, (z, u))

    def major(p, M, c, z, u):  # lanes of one (..., 1), vmapped over a leading lane axis
        one = lambda q, M, c, z, u: admm_step(q, M, c, z, u)[:2]  # noqa: E731
        body = lambda _, zu: jax.vmap(one)(p, M, c, *zu)  # noqa: E731
        return lax.fori_loop(0, STEPS, body, (z, u))

    lanes = lambda t: jax.tree.map(lambda a: jnp.moveaxis(a, -1, 0)[..., None], t)  # noqa: E731
    pm, Mm, cm, zm, um = lanes((p, M, c, z0, u0))
    fmin, fmaj = jax.jit(minor), jax.jit(major)
    t = side_by_side(
        {"min": lambda: fmin(p, M, c, z0, u0), "maj": lambda: fmaj(pm, Mm, cm, zm, um)}, reps
    )
    t_min, t_maj = t["min"], t["maj"]
    zmin, zmaj = fmin(p, M, c, z0, u0)[0], fmaj(pm, Mm, cm, zm, um)[0]
    return dict(
        major_ns=t_maj / (STEPS * B) * 1e9,
        minor_ns=t_min / (STEPS * B) * 1e9,
        max_diff=float(jnp.max(jnp.abs(zmin.T - zmaj[..., 0]))),
    )


def solve_rows(args, B: int, reps: int) -> dict:
    s = SolverSettings()
    active = jnp.ones(B, bool)
    vm = jax.jit(jax.vmap(solve_forces, in_axes=(0,) * 7 + (None, 0)))
    t = side_by_side(
        {
            "maj": lambda: vm(*args, s, active),
            "min": lambda: solve_forces_batch(*args, s, active),
        },
        reps,
    )
    t_min, t_maj = t["min"], t["maj"]
    a, b = vm(*args, s, active), solve_forces_batch(*args, s, active)
    return dict(
        major_us=t_maj / B * 1e6, minor_us=t_min / B * 1e6,
        feasible_differ=int(jnp.sum(a.feasible != b.feasible)),
        iterations_differ=int(jnp.sum(a.iterations != b.iterations)),
        f_max_diff=float(jnp.max(jnp.abs(a.f - b.f))),
        steps_median=float(np.median(np.asarray(a.iterations))),
        steps_max=int(np.max(np.asarray(a.iterations))),
    )  # fmt: skip


def velocity_rows(cfg, model, params, B: int, reps: int) -> dict:
    N = len(params.modes)
    E = max(1, B // (N * 9))
    edges = H.bench_edges(cfg, model, E)
    per = B // E
    eb = jax.tree.map(lambda a: jnp.repeat(a, per, axis=0), edges)
    modes = jnp.tile(jnp.asarray(np.array(params.modes, np.int32)), (B // N, 1))
    t = jnp.linspace(0.05, 0.95, B) * eb.dT
    f = lambda e, m, q, t: velocity_field(model, params, e, m, q, t)[0]  # noqa: E731
    maj = jax.jit(jax.vmap(f))
    mnr = jax.jit(jax.vmap(f, in_axes=-1, out_axes=-1))
    a_maj = (eb, modes, eb.q_A, t)
    a_min = jax.tree.map(lambda a: jnp.moveaxis(a, 0, -1), a_maj)
    t = side_by_side({"maj": lambda: maj(*a_maj), "min": lambda: mnr(*a_min)}, reps)
    t_min, t_maj = t["min"], t["maj"]
    diff = float(jnp.max(jnp.abs(maj(*a_maj) - jnp.moveaxis(mnr(*a_min), -1, 0))))
    return dict(major_us=t_maj / B * 1e6, minor_us=t_min / B * 1e6, max_diff=diff)


def main(argv=None):
    args = H.parse(H.arguments(__doc__), argv, render)
    mode = "quick" if args.quick else "full"
    sizes = (36, 576) if args.quick else (36, 576, 2304, 9216)
    reps = 5 if args.quick else 10
    info = H.machine("float64")
    print(H.machine_line(info, mode), flush=True)
    cfg = H.paper_config()
    model = load_model(cfg)
    params = params_from_config(cfg, model)
    rows = []
    for B in sizes:
        insts = H.force_instances(cfg, model, -(-B // 204))[:B]  # 204 instances per edge
        fa = force_arguments(insts, np.float64)
        row = dict(
            B=B,
            admm=admm_step_rows(fa, B, reps),
            solve=solve_rows(fa, B, reps),
            velocity=velocity_rows(cfg, model, params, B, reps),
        )
        rows.append(row)
        a, s, v = row["admm"], row["solve"], row["velocity"]
        print(f"B={B}: ADMM step {a['major_ns']:.0f} -> {a['minor_ns']:.0f} ns/lane; solve "
              f"{s['major_us']:.1f} -> {s['minor_us']:.1f} us/lane (verdicts differ "
              f"{s['feasible_differ']}); velocity field {v['major_us']:.1f} -> "
              f"{v['minor_us']:.1f} us/lane", flush=True)  # fmt: skip
    H.finish(info)
    out = dict(mode=mode, machine=info, rows=rows, steps=STEPS)
    H.publish("bench_layout", out, render, write_md=not args.no_md)
    return out


def render(o) -> str:
    r = o["rows"]
    ratio = H.ratio
    return "\n".join(
        [
            "### Batch-major against batch-minor (`bench/bench_layout.py`, issue 24)",
            "",
            H.machine_line(o["machine"], o["mode"]),
            "B lanes = E edges x 4 modes x 9 samples (one chunk of REACHABLE); per lane, the "
            "least of a few calls; ratio = batch-major / batch-minor (above 1: batch-minor is "
            "faster).",
            "",
            H.md_table(
                [
                    "B",
                    "ADMM step, major",
                    "minor",
                    "ratio",
                    "force solve, vmap",
                    "batch-minor",
                    "ratio",
                    "verdicts / steps differ",
                    "velocity field, major",
                    "minor (vmap axis -1)",
                    "ratio",
                ],
                [
                    [
                        x["B"],
                        f"{x['admm']['major_ns']:.0f} ns",
                        f"{x['admm']['minor_ns']:.0f} ns",
                        ratio(x["admm"]["major_ns"], x["admm"]["minor_ns"]),
                        f"{x['solve']['major_us']:.1f} us",
                        f"{x['solve']['minor_us']:.1f} us",
                        ratio(x["solve"]["major_us"], x["solve"]["minor_us"]),
                        f"{x['solve']['feasible_differ']} / {x['solve']['iterations_differ']}",
                        f"{x['velocity']['major_us']:.1f} us",
                        f"{x['velocity']['minor_us']:.1f} us",
                        ratio(x["velocity"]["major_us"], x["velocity"]["minor_us"]),
                    ]
                    for x in r
                ],
            ),  # fmt: skip
            "",
            f"ADMM step: {o['steps']} steps at a fixed penalty (iterates of the two layouts "
            f"agree to {max(x['admm']['max_diff'] for x in r):.1e} N). Force solve: "
            f"bench_solver's instances, median {r[-1]['solve']['steps_median']:.0f} ADMM steps, "
            f"max {r[-1]['solve']['steps_max']} (largest B); forces agree to "
            f"{max(x['solve']['f_max_diff'] for x in r):.1e} N. Velocity field: qd of both "
            f"layouts agree to {max(x['velocity']['max_diff'] for x in r):.1e}.",
        ]
    )


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
