"""REACHABLE per edge on a hand of round fingertips (the Allegro) against the four-finger plate
hand, side by side in one run at the same batch sizes E (issue 38's target: within 2x), and the
Allegro on the rounded cube (a superellipsoid: the nearest point by 32 Newton steps against the
ellipsoid's 16 closed-form ones) against the Allegro on its ellipsoid.

    python bench/bench_hands.py --quick   # E = 1, 16
    python bench/bench_hands.py           # E = 1, 16, 64

Each hand's edges: E edges from its X_init (with its initial grasp) to subgoals drawn as the
planner draws them (``_harness.bench_edges``), rotations within ``--angle`` deg (default 20, so
that most edges run far before they fail or succeed: early exit makes failing edges cheap). Both
hands admit 15 modes (eq. 19 on four fingers). Per E: each hand's program compiled once (timed
apart), then the two compiled calls timed interleaved (``_harness.interleaved``), median of the
rounds. Reported: time per edge, per (mode, step) instant, the ratio Allegro / plate hand, and
how many (edge, mode) pairs were feasible and how many steps the calls ran before they stopped
(``first_fail``: the work differs when one hand's edges fail sooner).
"""

from __future__ import annotations

import time

import _harness as H

jax = H.setup_jax()

import numpy as np  # noqa: E402

from jaxmanip import load_config, load_model, params_from_config, reachable  # noqa: E402
from jaxmanip.config import CONFIGS_DIR  # noqa: E402
from jaxmanip.planning.grasp import resolve_task  # noqa: E402

HANDS = {"plate4f": "yashima4f.toml", "allegro": "allegro.toml", "cube": "allegro_cube.toml"}


def _setup(name: str, angle: float, E_max: int):
    cfg = H.with_subgoal_angle(load_config(CONFIGS_DIR / HANDS[name]), angle)
    model = load_model(cfg)
    cfg = resolve_task(
        cfg, model
    )  # the Allegro's config leaves the object's centre to the grasp solve
    params = params_from_config(cfg, model)
    return dict(cfg=cfg, model=model, params=params, edges=H.bench_edges(cfg, model, E_max))


def _steps_run(res, T: int) -> float:
    """Mean over (edge, mode) of the steps checked: the first failing step (T when none)."""
    ff = np.asarray(res.first_fail)
    return float(np.mean(np.minimum(ff, T)))


def main(argv=None):
    ap = H.arguments(__doc__)
    ap.add_argument("--angle", type=float, default=20.0, help="subgoal rotations within +-deg")
    args = H.parse(ap, argv, render)
    mode = "quick" if args.quick else "full"
    sizes = (1, 16) if args.quick else (1, 16, 64)
    info = H.machine("float64")
    print(H.machine_line(info, mode), flush=True)
    hands = {n: _setup(n, args.angle, max(sizes)) for n in HANDS}
    rows = []
    for E in sizes:
        calls, row = {}, dict(E=E)
        for n, h in hands.items():
            edges = H.edges_slice(h["edges"], 0, E)
            c = H.compile_timed(reachable, h["model"], h["params"], edges)
            res = jax.block_until_ready(c.executable(h["model"], h["params"], edges))
            N, T = len(h["params"].modes), h["params"].steps
            row[n] = dict(
                compile_s=c.compile_s, modes=N, steps=T,
                feasible=int(np.sum(np.asarray(res.feasible))),
                reachable=int(np.sum(np.asarray(res.reachable))),
                steps_run=_steps_run(res, T), joints=h["model"].n_joints,
            )  # fmt: skip
            calls[n] = lambda c=c, h=h, e=edges: c.executable(h["model"], h["params"], e)
        t0 = time.perf_counter()
        tm = H.interleaved(calls, reps=3 if args.quick else 5, warmup=1, budget_s=120)
        for n in hands:
            r = row[n]
            r["call_s"] = tm[n]["median"]
            r["per_edge_s"] = tm[n]["median"] / E
            r["per_instant_s"] = tm[n]["median"] / (E * r["modes"] * r["steps"])
            r["per_step_run_s"] = tm[n]["median"] / (E * r["modes"] * max(r["steps_run"], 1.0))
        row["ratio_edge"] = row["allegro"]["per_edge_s"] / row["plate4f"]["per_edge_s"]
        row["ratio_step_run"] = row["allegro"]["per_step_run_s"] / row["plate4f"]["per_step_run_s"]
        row["ratio_cube"] = row["cube"]["per_edge_s"] / row["allegro"]["per_edge_s"]
        row["ratio_cube_step_run"] = (
            row["cube"]["per_step_run_s"] / row["allegro"]["per_step_run_s"]
        )
        row["timed_s"] = time.perf_counter() - t0
        rows.append(row)
        print(
            f"E={E}: plate4f {H.fmt_time(row['plate4f']['per_edge_s'])}/edge, allegro "
            f"{H.fmt_time(row['allegro']['per_edge_s'])}/edge: {row['ratio_edge']:.2f}x "
            f"({row['ratio_step_run']:.2f}x per step run); cube "
            f"{H.fmt_time(row['cube']['per_edge_s'])}/edge: {row['ratio_cube']:.2f}x the "
            f"Allegro's ({row['ratio_cube_step_run']:.2f}x per step run)",
            flush=True,
        )
    out = dict(mode=mode, machine=H.finish(info), angle_deg=args.angle, rows=rows)
    H.publish("bench_hands", out, render, write_md=not args.no_md)
    return 0


def _cube_cells(r: dict) -> list[str]:
    """The cube's columns (records written before the cube was added have none)."""
    if "cube" not in r:
        return ["-", "-", "-"]
    c = r["cube"]
    return [
        H.fmt_time(c["per_edge_s"]),
        f"{r['ratio_cube']:.2f}x",
        f"{r['ratio_cube_step_run']:.2f}x",
    ]


def render(out: dict) -> str:
    head = [
        "E", "plate 4f / edge", "Allegro / edge", "Allegro / plate 4f", "per step run",
        "steps run (plate, Allegro)", "feasible (edge, mode) (plate, Allegro)",
        "cube / edge", "cube / Allegro", "per step run",
    ]  # fmt: skip
    body = []
    for r in out["rows"]:
        p, a = r["plate4f"], r["allegro"]
        body.append([
            r["E"], H.fmt_time(p["per_edge_s"]), H.fmt_time(a["per_edge_s"]),
            f"{r['ratio_edge']:.2f}x", f"{r['ratio_step_run']:.2f}x",
            f"{p['steps_run']:.1f}, {a['steps_run']:.1f} of {p['steps']}",
            f"{p['feasible']}, {a['feasible']} of {r['E'] * p['modes']}",
            *_cube_cells(r),
        ])  # fmt: skip
    return (
        "### REACHABLE on round fingertips (issue 38)\n\n"
        + H.machine_line(out["machine"], out["mode"])
        + "\n\n"
        + f"`python bench/bench_hands.py`: edges from each hand's X_init to subgoals within "
        f"+-{out['angle_deg']:g} deg, the three compiled calls timed interleaved. The plate hand is "
        "configs/yashima4f.toml (12 joints), the Allegro configs/allegro.toml (16 joints, round "
        "tips); both 15 modes; the cube configs/allegro_cube.toml (the Allegro on a "
        "superellipsoid of exponent 4). 'per step run': the time over the (edge, mode) steps each call "
        "checked before it stopped, so a hand whose edges fail sooner is not counted faster.\n\n"
        + H.md_table(head, body)
    )


if __name__ == "__main__":
    raise SystemExit(main())
