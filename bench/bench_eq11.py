"""Eq. (11) held by the planner's torques, checked independently (issue 20).

    python bench/bench_eq11.py --quick   # +-45 deg task: 4 seeds, their refinements, dT 0.5 / 2 s
    python bench/bench_eq11.py           # the default config: 16 seeds and their refinements,
                                         # 8 seeds at dT = 0.5 s and at 2 s, 4 of the 4-finger hand

For every sample of every edge of each plan: the hand's torques against Pinocchio's recursive
Newton-Euler (an independent rigid-body library, the ``test`` extra) of the plan's own q and qd
with joint accelerations from five-sample differences of its qd inside the edge (the polynomial
through the five samples nearest inside the edge), plus ``J_i^T f_i`` with Pinocchio's frame
Jacobians at the contact points: ``|tau - tau_id| / |tau_id|`` per sample, its maximum per plan.
Seven-sample differences are reported beside it: where the two disagree, the plan's 51 samples
resolve the motion only to that level (fast sliding re-centring at a short edge's end).

Target (issue 20): the five-sample residual <= 1e-4 at every sample, on 16 seeds' plans and their
refinements, and on plans with dT at both ends of trajectory.dT_range.
"""

from __future__ import annotations

import dataclasses
import sys

import _harness as H

jax = H.setup_jax()

import numpy as np  # noqa: E402

sys.path.insert(0, str(H.ROOT / "tests"))
from _oracles import PinOracle  # noqa: E402

from jaxmanip import (  # noqa: E402
    Plan,
    Planner,
    Refiner,
    RefineSettings,
    load_config,
    load_model,
    plan_arrays,
    plan_model,
)
from jaxmanip.check import sample_derivative  # noqa: E402

NAME = "bench_eq11"
TARGET = 1e-4


def residuals(plan: Plan, points=(5, 7)) -> list[tuple[float, int, int]]:
    """For each stencil size in ``points``: (max relative eq. 11 residual, its edge, its sample
    within the edge) of a plan, with qdd by that many samples' differences and Pinocchio's
    dynamics (the tests' oracle, tests/_oracles.py)."""
    cfg, model = plan_model(plan)
    o = PinOracle(model, gravity=cfg.world.gravity)
    s = plan.samples
    t, edge, q, qd, tau = s.t, s.edge, s.q, s.qd, s.tau
    c, f = s.contact_point, s.contact_force
    qdds = [sample_derivative(qd, t, edge, n) for n in points]
    rel = np.zeros((len(points), len(t)))
    for k in range(len(t)):
        contact = o.contact_torque(q[k], c[k], f[k])  # sum_i J_i(c_i)^T f_i
        for i, qdd in enumerate(qdds):
            tid = o.rnea(q[k], qd[k], qdd[k]) + contact
            rel[i, k] = np.linalg.norm(tau[k] - tid) / max(np.linalg.norm(tid), 1e-12)
    out = []
    for r in rel:
        k = int(np.argmax(r))
        first = int(np.nonzero(edge == edge[k])[0][0])
        out.append((float(r[k]), int(edge[k]), k - first))
    return out


def row_of(kind: str, seed: int, plan: Plan) -> dict:
    (r5, e5, s5), (r7, _, _) = residuals(plan)
    t, edge = plan.samples.t, plan.samples.edge
    dT = [float(np.ptp(t[edge == e])) for e in np.unique(edge)]
    row = dict(kind=kind, seed=seed, modes=plan.meta.mode_sequence, dT=dT,
               rel5=r5, edge=e5, sample=s5, rel7=r7)  # fmt: skip
    print(f"{kind} seed {seed}: {'-'.join(row['modes'])}, dT {min(dT):.2f}-{max(dT):.2f} s: "
          f"max rel residual {r5:.1e} (edge {e5}, sample {s5}); 7-sample {r7:.1e}", flush=True)  # fmt: skip
    return row


def with_dT(cfg, dT):
    return dataclasses.replace(cfg, trajectory=dataclasses.replace(cfg.trajectory, dT=dT))


def main(argv=None):
    ap = H.arguments(__doc__, quick="+-45 deg task, 4 seeds")
    ap.add_argument("--seeds", type=int, default=None, help="plans per kind at most")
    args = H.parse(ap, argv, render)
    mode = "quick" if args.quick else "full"
    n, n_dT, n_4f = (4, 2, 0) if args.quick else (16, 8, 4)
    if args.seeds is not None:
        n, n_dT, n_4f = (min(k, args.seeds) for k in (n, n_dT, n_4f))
    cfg, label = H.paper_task(args.quick)
    model = load_model(cfg)
    info = H.machine("float64")
    print(H.machine_line(info, mode), flush=True)
    planner = Planner(cfg, model, batch=1)
    refiner = Refiner(planner.cfg, model, batch=7)
    rows: list[dict] = []
    out = dict(mode=mode, machine=info, task=label, rows=rows)
    for seed in range(n):
        (res,) = planner.run([seed], explain=False)
        if not res.success:
            print(f"plan seed {seed}: no plan", flush=True)
            continue
        plan = Plan.from_arrays(plan_arrays(res, planner.cfg, model))
        rows.append(row_of("plan", seed, plan))
        r = refiner.refine(plan, RefineSettings(iterations=10, seed=seed), check=False)
        rows.append(row_of("refined", seed, Plan.from_arrays(r.arrays)))
    for dT in (0.5, 2.0):
        task_cfg = with_dT(cfg, dT)
        planner.set_task(task_cfg)
        for seed in range(n_dT):
            (res,) = planner.run([seed], explain=False)
            if res.success:
                plan = Plan.from_arrays(plan_arrays(res, task_cfg, model))
                rows.append(row_of(f"dT {dT:g}", seed, plan))
    if n_4f:
        cfg4 = load_config(H.ROOT / "configs" / "yashima4f.toml")
        model4 = load_model(cfg4)
        p4 = Planner(cfg4, model4, batch=1)
        for seed in range(n_4f):
            (res,) = p4.run([seed], explain=False)
            if res.success:
                plan = Plan.from_arrays(plan_arrays(res, p4.cfg, model4))
                rows.append(row_of("4 fingers", seed, plan))
    H.finish(info)
    H.publish(NAME, out, render, write_md=not args.no_md)
    return out


def render(o) -> str:
    rows = o["rows"]
    kinds = list(dict.fromkeys(r["kind"] for r in rows))
    table = []
    for kind in kinds:
        rs = [r for r in rows if r["kind"] == kind]
        worst = max(rs, key=lambda r: r["rel5"])
        table.append([
            kind, len(rs), f"{worst['rel5']:.1e} (seed {worst['seed']}, edge {worst['edge']}, "
            f"sample {worst['sample']})", f"{max(r['rel7'] for r in rs):.1e}",
            f"{min(min(r['dT']) for r in rs):.2f}-{max(max(r['dT']) for r in rs):.2f} s",
            "met" if worst["rel5"] <= TARGET else "**not met**",
        ])  # fmt: skip
    return "\n".join([
        "### Eq. (11) against Pinocchio (`bench/bench_eq11.py`, issue 20)", "",
        H.machine_line(o["machine"], o["mode"]),
        f"Task: {o['task']}. Per plan, the largest |tau - tau_id| / |tau_id| over its samples, "
        "tau_id = Pinocchio RNEA(q, qd, qdd) + J^T f with qdd from five-sample differences of the "
        "plan's qd inside each edge (seven-sample beside it); target <= 1e-4 at every sample.", "",
        H.md_table(["plans", "n", "worst, 5-sample qdd", "worst, 7-sample qdd", "edge dT",
                    "target"], table),
    ])  # fmt: skip


if __name__ == "__main__":
    main()
