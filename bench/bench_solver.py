"""Force solver, side by side: one vmapped jitted call over (edges x modes x steps) instances,
the same jitted single solve called in a Python loop, and Clarabel per instance (through
cvxpy with the problem built once per mode pattern from cp.Parameters, and through Clarabel's
own API). Per-solve time, ADMM iterations, and agreement of verdicts and objectives with
Clarabel.

    python bench/bench_solver.py --quick      # E = 1, 16 batched; 204 instances compared
    python bench/bench_solver.py              # E = 1, 16, 64 batched; 16 x 204 compared
    python bench/bench_solver.py --devices 2  # also the batched call sharded over 2 CPU devices

Instances: random grasps of three contacts on the paper's ellipsoid (``jaxmanip.testing``, the
tests' generator, through ``_harness.force_instances``), one per (edge, mode, step); each mode slot gets that mode's
sliding pattern (the 4 admissible modes of the paper's hand), so a batch has the mix of rolling
and sliding problems REACHABLE solves. A quarter are made infeasible by the recipes of the
test (too much load for f_max, a pulling wrench, a tangential load, a sliding friction pointing
the wrong way). Settings: the config's solver section (configs/yashima2004.toml).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import warnings

import _harness as H

_pre = argparse.ArgumentParser(add_help=False)
_pre.add_argument("--devices", type=int, default=1)
if _pre.parse_known_args()[0].devices > 1:
    H.host_devices(_pre.parse_known_args()[0].devices)
jax = H.setup_jax()

import clarabel  # noqa: E402
import cvxpy as cp  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

from jaxmanip import (  # noqa: E402
    load_model,
    params_from_config,
    solve_forces,
    solver_settings,
)
from jaxmanip.testing import force_arguments  # noqa: E402

CFG = H.paper_config()
MODEL = load_model(CFG)
MODES = np.array(params_from_config(CFG, MODEL).modes, dtype=bool)  # (N, F), True = sliding
STEPS = CFG.trajectory.steps
SET64 = solver_settings(CFG, jnp.float64)
SET32 = solver_settings(CFG, jnp.float32)
MU, F_MIN, F_MAX = float(CFG.contact.friction), float(CFG.contact.f_min), float(CFG.contact.f_max)
EPS, SLIP_TOL = float(CFG.solver.eps), float(CFG.contact.slip_tol)


def make_instances(E: int) -> list[dict]:
    """E x N x T instances in (edge, mode, step) order (``_harness.force_instances``)."""
    return H.force_instances(CFG, MODEL, E)


def stack(insts, dtype):
    return force_arguments(insts, dtype)


# ------------------------------------------------------------------ Clarabel references


def _slipping(inst):
    return inst["sliding"] & (np.linalg.norm(inst["slip"], axis=1) >= SLIP_TOL)


class CvxpyParam:
    """cvxpy + Clarabel, one Problem per slipping pattern, data through cp.Parameters (DPP)."""

    def __init__(self, n=9, nq=9):
        self.n, self.nq = n, nq
        self.cache = {}

    def _problem(self, pattern):
        n, nq, F = self.n, self.nq, self.n // 3
        f = cp.Variable(n)
        A = cp.Parameter((nq, n))  # diag(sqrt W) Jc^T
        b = cp.Parameter(nq)  # sqrt(W) tau0
        G = cp.Parameter((6, n))
        w = cp.Parameter(6)
        d = {i: cp.Parameter(2) for i in range(F) if pattern[i]}
        cons = [G @ f == w]
        for i in range(F):
            fi = f[3 * i : 3 * i + 3]
            cons += [cp.norm(fi[:2]) <= MU * fi[2], fi[2] >= F_MIN, fi[2] <= F_MAX]
            if pattern[i]:
                cons.append(fi[:2] == -MU * cp.multiply(d[i], fi[2]))
        obj = 0.5 * cp.sum_squares(A @ f + b) + 0.5 * EPS * cp.sum_squares(f)
        prob = cp.Problem(cp.Minimize(obj), cons)
        assert prob.is_dpp()
        return prob, f, A, b, G, w, d

    def solve(self, inst):
        pattern = tuple(bool(x) for x in _slipping(inst))
        if pattern not in self.cache:
            self.cache[pattern] = self._problem(pattern)
            self._solve(inst, pattern)  # the first solve canonicalises; not timed below
        return self._solve(inst, pattern)

    def _solve(self, inst, pattern):
        prob, f, A, b, G, w, d = self.cache[pattern]
        sw = np.sqrt(inst["W"])
        A.value = sw[:, None] * inst["Jc"].T
        b.value = sw * inst["tau0"]
        G.value, w.value = inst["G"], inst["w"]
        for i, p in d.items():
            p.value = inst["slip"][i] / np.linalg.norm(inst["slip"][i])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                prob.solve(solver=cp.CLARABEL)
            except cp.error.SolverError:
                return False, np.nan, -1
        ok = prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
        iters = prob.solver_stats.num_iters if prob.solver_stats else -1
        return ok, (prob.value if ok else np.nan), iters


_CL_SETTINGS = clarabel.DefaultSettings()
_CL_SETTINGS.verbose = False


def clarabel_direct(inst):
    """Clarabel's own API: 0.5 f'Pf + q'f s.t. A f + s = b, s in (zero, nonneg, SOC^F)."""
    G, w, Jc, tau0, W = inst["G"], inst["w"], inst["Jc"], inst["tau0"], inst["W"]
    n = G.shape[1]
    F = n // 3
    P = Jc @ (W[:, None] * Jc.T) + EPS * np.eye(n)
    q = Jc @ (W * tau0)
    const = 0.5 * tau0 @ (W * tau0)
    slipping = _slipping(inst)
    rows_eq, b_eq = [G], [w]
    for i in np.nonzero(slipping)[0]:
        d = inst["slip"][i] / np.linalg.norm(inst["slip"][i])
        r = np.zeros((2, n))
        r[0, 3 * i], r[1, 3 * i + 1] = 1.0, 1.0
        r[:, 3 * i + 2] = MU * d
        rows_eq.append(r)
        b_eq.append(np.zeros(2))
    rows_nn, b_nn, rows_soc = [], [], []
    for i in range(F):
        ez = np.zeros(n)
        ez[3 * i + 2] = 1.0
        rows_nn += [-ez, ez]
        b_nn += [-F_MIN, F_MAX]
        r = np.zeros((3, n))
        r[0, 3 * i + 2], r[1, 3 * i], r[2, 3 * i + 1] = -MU, -1.0, -1.0
        rows_soc.append(r)
    A = np.vstack(rows_eq + [np.array(rows_nn)] + rows_soc)
    b = np.concatenate(b_eq + [np.array(b_nn), np.zeros(3 * F)])
    n_eq = sum(r.shape[0] for r in rows_eq)
    cones = [clarabel.ZeroConeT(n_eq), clarabel.NonnegativeConeT(2 * F)]
    cones += [clarabel.SecondOrderConeT(3)] * F
    solver = clarabel.DefaultSolver(
        sp.triu(sp.csc_matrix(P)).tocsc(), q, sp.csc_matrix(A), b, cones, _CL_SETTINGS
    )
    sol = solver.solve()
    ok = sol.status in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved)
    return ok, (sol.obj_val + const if ok else np.nan), sol.iterations


# ------------------------------------------------------------------ the bench


def percentile(xs, q: float) -> float:
    xs = sorted(xs)
    if not xs:
        return float("nan")
    k = min(len(xs) - 1, max(0, round(q / 100 * (len(xs) - 1))))
    return float(xs[k])


def objective(sol, eps=EPS):
    f = np.asarray(sol.f, np.float64)
    return 0.5 * np.asarray(sol.cost, np.float64) + 0.5 * eps * np.sum(f**2, axis=-1)


def compare(name, feas, obj, ref_feas, ref_obj):
    feas, ref_feas = np.asarray(feas, bool), np.asarray(ref_feas, bool)
    both = feas & ref_feas
    gap = np.abs(obj[both] - ref_obj[both]) / np.maximum(np.abs(ref_obj[both]), 1e-12)
    return dict(
        against=name,
        disagree=int(np.sum(feas != ref_feas)),
        false_infeasible=int(np.sum(~feas & ref_feas)),
        false_feasible=int(np.sum(feas & ~ref_feas)),
        rel_gap_median=float(np.median(gap)) if gap.size else None,
        rel_gap_max=float(np.max(gap)) if gap.size else None,
    )


def main(argv=None):
    ap = H.arguments(__doc__)
    ap.add_argument("--devices", type=int, default=1, help="host CPU devices (shards the batch)")
    args = H.parse(ap, argv, render)
    mode = "quick" if args.quick else "full"
    sizes = (1, 16) if args.quick else (1, 16, 64)
    E_cmp = 1 if args.quick else 16
    reps = 5 if args.quick else 10
    info = H.machine("float64 (and float32 for the batched call)")
    N, T = len(MODES), STEPS
    print(H.machine_line(info, mode), flush=True)

    single = jax.jit(solve_forces)
    batched = jax.jit(jax.vmap(solve_forces, in_axes=(0,) * 7 + (None,)))

    # ---- batched, per batch size (compile apart)
    batch_rows = []
    for E in sizes:
        insts = make_instances(E)
        B = len(insts)
        for dtype, settings in (
            ("float64", SET64),
            ("float64, all steps", dataclasses.replace(SET64, early_exit=False)),
            ("float32", SET32),
        ):
            args_ = stack(insts, np.float64 if dtype.startswith("float64") else np.float32)
            c = H.compile_timed(batched, *args_, settings)
            comp, compile_s = c.executable, c.total_s
            run = lambda: jax.block_until_ready(comp(*args_, settings))  # noqa: B023, E731
            tm = H.timeit(run, reps=reps, budget_s=20)
            row = dict(
                E=E, B=B, dtype=dtype, devices=1, compile_s=compile_s,
                call_s=tm["median"], per_solve_s=tm["median"] / B, reps=tm["reps"],
                per_solve_min_s=tm["min"] / B,
            )  # fmt: skip
            batch_rows.append(row)
            print(f"batched {dtype} E={E} B={B}: {H.fmt_time(row['per_solve_s'])}/solve, "
                  f"call {H.fmt_time(row['call_s'])}, compile {compile_s:.2f} s", flush=True)  # fmt: skip
        if args.devices > 1 and B % args.devices == 0:
            from jax.sharding import AxisType, NamedSharding
            from jax.sharding import PartitionSpec as P

            mesh = jax.make_mesh((args.devices,), ("b",), axis_types=(AxisType.Auto,))
            shard = NamedSharding(mesh, P("b"))
            args_ = [jax.device_put(a, shard) for a in stack(insts, np.float64)]
            c = H.compile_timed(batched, *args_, SET64)
            comp, compile_s = c.executable, c.total_s
            run = lambda: jax.block_until_ready(comp(*args_, SET64))  # noqa: B023, E731
            tm = H.timeit(run, reps=reps, budget_s=20)
            row = dict(
                E=E, B=B, dtype="float64", devices=args.devices, compile_s=compile_s,
                call_s=tm["median"], per_solve_s=tm["median"] / B, reps=tm["reps"],
                per_solve_min_s=tm["min"] / B,
            )  # fmt: skip
            batch_rows.append(row)
            print(f"batched f64 sharded x{args.devices} E={E}: "
                  f"{H.fmt_time(row['per_solve_s'])}/solve", flush=True)  # fmt: skip

    # ---- the comparison set: verdicts, objectives, iterations, and the per-instance timings
    insts = make_instances(E_cmp)
    B = len(insts)
    a64, a32 = stack(insts, np.float64), stack(insts, np.float32)
    sol64 = batched(*a64, SET64)
    sol32 = batched(*a32, SET32)
    feas64, feas32 = np.asarray(sol64.feasible), np.asarray(sol32.feasible)
    obj64, obj32 = objective(sol64), objective(sol32)

    # Python loop of the jitted single solve (one block_until_ready per solve, as a caller that
    # reads each verdict would)
    ones = [[a[k] for a in a64] for k in range(B)]
    jax.block_until_ready(single(*ones[0], SET64))
    loop_feas = np.zeros(B, bool)
    t0 = time.perf_counter()
    for k in range(B):
        s = single(*ones[k], SET64)
        loop_feas[k] = bool(s.feasible)
    loop_s = (time.perf_counter() - t0) / B
    print(f"python loop of jitted single solves: {H.fmt_time(loop_s)}/solve", flush=True)

    # Clarabel through cvxpy (parameters) and directly
    cvx = CvxpyParam()
    for inst in insts[: 2 * N * T : T]:  # canonicalise every pattern before timing
        cvx.solve(inst)
    cvx_res, t_cvx = [], 0.0
    for inst in insts:
        t0 = time.perf_counter()
        cvx_res.append(cvx.solve(inst))
        t_cvx += time.perf_counter() - t0
    cvx_s = t_cvx / B
    print(f"cvxpy + Clarabel (Parameters): {H.fmt_time(cvx_s)}/solve", flush=True)
    cl_res, t_cl = [], 0.0
    for inst in insts:
        t0 = time.perf_counter()
        cl_res.append(clarabel_direct(inst))
        t_cl += time.perf_counter() - t0
    cl_s = t_cl / B
    print(f"Clarabel API (matrices built per instance): {H.fmt_time(cl_s)}/solve", flush=True)

    ref_feas = np.array([r[0] for r in cl_res])
    ref_obj = np.array([r[1] for r in cl_res], np.float64)
    cvx_feas = np.array([r[0] for r in cvx_res])
    cvx_obj = np.array([r[1] for r in cvx_res], np.float64)
    agreement = [
        compare("Clarabel API", feas64, obj64, ref_feas, ref_obj) | dict(solver="jax float64"),
        compare("Clarabel API", feas32, obj32, ref_feas, ref_obj) | dict(solver="jax float32"),
        compare("Clarabel API", cvx_feas, cvx_obj, ref_feas, ref_obj) | dict(solver="cvxpy+Clarabel"),
        compare("jax float64", feas32, obj32, feas64, obj64) | dict(solver="jax float32"),
    ]  # fmt: skip
    agreement[0]["loop_equals_batched"] = bool(np.array_equal(loop_feas, feas64))
    it64 = np.asarray(sol64.iterations)
    it32 = np.asarray(sol32.iterations)
    total = SET64.outer_iterations * SET64.inner_iterations
    iters = dict(
        total_steps=total,
        feasible_f64=dict(
            median=float(np.median(it64[feas64])), p90=percentile(it64[feas64], 90),
            p99=percentile(it64[feas64], 99), max=int(it64[feas64].max()),
        ),
        feasible_f32=dict(
            median=float(np.median(it32[feas32])), p90=percentile(it32[feas32], 90),
            max=int(it32[feas32].max()),
        ),
        infeasible_f64=dict(
            median=float(np.median(it64[~feas64])) if (~feas64).any() else None,
            max=int(it64[~feas64].max()) if (~feas64).any() else None,
            certified=int(np.sum(np.asarray(sol64.certified_infeasible))),
            count=int(np.sum(~feas64)),
        ),
        clarabel_median=float(np.median([r[2] for r in cl_res])),
        clarabel_max=int(max(r[2] for r in cl_res)),
        instances=B, clarabel_feasible=int(ref_feas.sum()),
    )  # fmt: skip

    b_cmp = [r for r in batch_rows if r["dtype"] == "float64" and r["devices"] == 1]
    best = min(b_cmp, key=lambda r: r["per_solve_s"])
    at_cmp = next(r for r in b_cmp if r["E"] == E_cmp)
    H.finish(info)
    out = dict(
        mode=mode, machine=info, shape=dict(N=N, T=T, F=3, n=9, nq=9),
        settings=dict(outer=SET64.outer_iterations, inner=SET64.inner_iterations, eps=EPS,
                      mu=MU, f_min=F_MIN, f_max=F_MAX),
        batched=batch_rows,
        per_instance=dict(E=E_cmp, B=B, python_loop_jit_s=loop_s, cvxpy_param_s=cvx_s,
                          clarabel_api_s=cl_s),
        ratios=dict(
            loop_over_batched=loop_s / at_cmp["per_solve_s"],
            cvxpy_over_batched=cvx_s / at_cmp["per_solve_s"],
            clarabel_api_over_batched=cl_s / at_cmp["per_solve_s"],
            clarabel_api_over_best_batched=cl_s / best["per_solve_s"],
            cvxpy_over_best_batched=cvx_s / best["per_solve_s"],
            best_batched=dict(E=best["E"], B=best["B"]),
        ),
        iterations=iters,
        agreement=agreement,
    )  # fmt: skip
    name = "bench_solver" + (f"_devices{args.devices}" if args.devices > 1 else "")
    H.publish(name, out, render, write_md=not args.no_md)
    return out


def render(o) -> str:
    m, pi, r = o["machine"], o["per_instance"], o["ratios"]
    at = {(b["E"], b["dtype"], b["devices"]): b for b in o["batched"]}
    lines = [
        "### Force solver (`bench/bench_solver.py`"
        + (f" --devices {m['devices']}" if m["devices"] > 1 else "")
        + ")",
        "",
        H.machine_line(m, o["mode"]),
        f"Instances: N = {o['shape']['N']} modes x T = {o['shape']['T']} steps per edge, "
        f"3 contacts (n = 9), 9 joints; at most {o['settings']['outer']} x "
        f"{o['settings']['inner']} ADMM steps, early exit at the first block end where the "
        "verdict is decided ('all steps': without it); a quarter made infeasible.",
        "",
        "Batched: one jitted `vmap(solve_forces)` call over E x N x T instances "
        "(time per solve = call / B; compile apart).",
        "",
    ]
    rows = []
    for b in o["batched"]:
        tag = b["dtype"] + (f", sharded over {b['devices']} devices" if b["devices"] > 1 else "")
        rows.append([b["E"], b["B"], tag, H.fmt_time(b["per_solve_s"]),
                     H.fmt_time(b["per_solve_min_s"]), H.fmt_time(b["call_s"]),
                     f"{b['compile_s']:.2f} s"])  # fmt: skip
    lines.append(
        md_rows(["E", "B", "dtype", "per solve", "per solve (min)", "per call", "compile"], rows)
    )
    base = at[(pi["E"], "float64", 1)]["per_solve_s"]
    lines += [
        "",
        f"Per solve, side by side (the same {pi['B']} instances, E = {pi['E']}; ratio = time / "
        "batched float64 at this E):",
        "",
        md_rows(
            ["method", "per solve", "ratio"],
            [
                [f"batched jit+vmap, float64 (E = {pi['E']})", H.fmt_time(base), "1"],
                [
                    "Python loop of the jitted single solve",
                    H.fmt_time(pi["python_loop_jit_s"]),
                    f"{r['loop_over_batched']:.0f}x",
                ],
                [
                    "cvxpy + Clarabel, problem reused (Parameters)",
                    H.fmt_time(pi["cvxpy_param_s"]),
                    f"{r['cvxpy_over_batched']:.0f}x",
                ],
                [
                    "Clarabel's own API (matrices built per solve)",
                    H.fmt_time(pi["clarabel_api_s"]),
                    f"{r['clarabel_api_over_batched']:.0f}x",
                ],
            ],
        ),  # fmt: skip
        "",
        f"Against the best batched size (E = {r['best_batched']['E']}): Clarabel API "
        f"{r['clarabel_api_over_best_batched']:.0f}x, cvxpy {r['cvxpy_over_best_batched']:.0f}x.",
        "",
        "Agreement on the comparison set (verdict = feasible or not; relative objective gap on "
        "instances both call feasible):",
        "",
    ]
    rows = [
        [a["solver"], a["against"], a["disagree"], a["false_infeasible"], a["false_feasible"],
         _g(a["rel_gap_median"]), _g(a["rel_gap_max"])]
        for a in o["agreement"]
    ]  # fmt: skip
    lines.append(
        md_rows(
            [
                "solver",
                "against",
                "verdicts differ",
                "false infeasible",
                "false feasible",
                "gap median",
                "gap max",
            ],
            rows,
        )  # fmt: skip
    )
    it = o["iterations"]
    lines += [
        "",
        f"Iterations (`ForceSolution.iterations`, steps run, at most {it['total_steps']}), "
        f"feasible verdicts: float64 median {it['feasible_f64']['median']:.0f}, p90 {it['feasible_f64']['p90']:.0f}, "
        f"p99 {it['feasible_f64']['p99']:.0f}, max {it['feasible_f64']['max']}; float32 median "
        f"{it['feasible_f32']['median']:.0f}, max {it['feasible_f32']['max']}; infeasible "
        f"(float64): median {_g(it['infeasible_f64']['median'])}, max "
        f"{it['infeasible_f64']['max']}, {it['infeasible_f64']['certified']} of "
        f"{it['infeasible_f64']['count']} proved infeasible by the separating hyperplane. Clarabel "
        f"interior-point iterations: median {it['clarabel_median']:.0f}, max {it['clarabel_max']}. "
        f"{it['clarabel_feasible']} of {it['instances']} feasible by Clarabel. Python loop "
        f"verdicts equal the batched ones: {o['agreement'][0].get('loop_equals_batched')}.",
    ]
    return "\n".join(lines)


def _g(x):
    return "-" if x is None else f"{x:.1e}"


def md_rows(header, rows):
    return H.md_table(header, rows)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
