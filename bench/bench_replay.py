"""Plans executed in MuJoCo: tracking on the nominal model and under model error, per friction
margin, and the wall time of a replay beside that of planning.

    python bench/bench_replay.py --quick      # 4 seeds, 2 variants, 2 robustness draws
    python bench/bench_replay.py              # 16 seeds, every variant, 8 draws each

The paper task (paper sampling), planner seed = 0..N-1, once per variant: a friction margin
(``contact.friction_margin``) and a squeeze (``contact.f_min``, the least normal force), one
compiled planner moved between variants by ``Planner.set_task`` (both are traced numbers). Each plan is checked (``check_plan``) and replayed (``jaxmanip.sim``, the config's
``[replay]``): on the nominal model; under the issue's fixed model error (friction -20 %, object
mass +10 %, torque noise 5 %); and under ``--draws`` perturbations drawn from the ``[replay]``
robustness ranges. Records go to ``bench/results/replay.jsonl`` as each plan finishes
(``--resume`` skips those there); the summary goes to RESULTS.md.
"""

from __future__ import annotations

import statistics
import time

import _harness as H

OUT = "replay.jsonl"  # in the records' folder (``_harness.results_dir``)
FIXED = "friction=0.8,mass=1.1,torque_noise=0.05"
KEYS = (
    "within",
    "failures",
    "pos_err_final",
    "rot_err_final_deg",
    "force_err_median",
    "dropped",
    "wall_s",
)


def _row(rep: dict) -> dict:
    return {k: rep[k] for k in KEYS} | {"within_robust": rep["within_robust"]}


# (friction_margin, f_min, effort_margin): the paper's (0, 0.1 N, 0) first
VARIANTS = (
    (0.0, 0.1, 0.0),
    (0.1, 0.1, 0.0),
    (0.2, 0.1, 0.0),
    (0.0, 1.0, 0.0),
    (0.2, 1.0, 0.0),
    (0.0, 0.1, 0.2),
    (0.2, 0.1, 0.2),
)
QUICK_VARIANTS = ((0.0, 0.1, 0.0), (0.2, 0.1, 0.2))


def _key(r) -> tuple:
    return (r["margin"], r.get("f_min", 0.1), r.get("effort_margin", 0.0), r["seed"])


def run(seeds, variants, draws, resume: bool) -> list[dict]:
    H.setup_jax()
    from jaxmanip import Plan, Planner, check_plan, load_model, plan_arrays
    from jaxmanip import sim as rp
    from jaxmanip.study.tasks import with_overrides

    out = H.results_dir() / OUT
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.exists() and not resume:
        out.unlink()
    done = {_key(r): r for r in H.read_jsonl(out)}
    base = H.paper_config()
    model = load_model(base)
    planner = None
    fixed = rp.parse_perturbation(FIXED)
    for margin, f_min, effort in variants:
        cfg = with_overrides(
            base,
            {
                "contact.friction_margin": margin,
                "contact.f_min": f_min,
                "hand.effort_margin": effort,
            },
        )
        todo = [s for s in seeds if (margin, f_min, effort, s) not in done]
        if not todo:
            continue
        if planner is None:
            planner = Planner(cfg, model)
            print(f"compiled in {planner.compile_s:.1f} s", flush=True)
        planner.set_task(cfg)
        for seed in todo:
            (res,) = planner.run([seed])
            rec = {"margin": margin, "f_min": f_min, "effort_margin": effort, "seed": seed}
            rec |= {"success": res.success, "plan_s": res.time_s}
            if res.success:
                arrays = plan_arrays(res, cfg, model)
                plan = Plan.from_arrays(arrays)
                rec["check"] = all(c.ok for c in check_plan(plan))
                rec["edges"] = len(res.path)
                rec["duration_s"] = float(plan.samples.t[-1])
                rec["nominal"] = _row(rp.replay(plan, cfg.replay)[0])
                rec["fixed"] = _row(rp.replay(plan, cfg.replay, fixed, seed=seed)[0])
                rob = rp.robustness(plan, cfg.replay, draws, seed=seed)
                rec["robust"] = [
                    {"within_robust": r["within_robust"], **{k: r[k] for k in KEYS[2:]}}
                    | {"perturbation": r["perturbation"]}
                    for r in rob["runs"]
                ]
            done[_key(rec)] = rec
            H.append_jsonl(out, rec)
            n = rec.get("nominal", {})
            print(
                f"margin {margin:g} f_min {f_min:g} effort margin {effort:g} seed {seed}: "
                + (
                    f"planned in {res.time_s:.1f} s, replay {n['pos_err_final'] * 1e3:.3f} mm / "
                    f"{n['rot_err_final_deg']:.3f} deg ({n['wall_s']:.2f} s wall); fixed error "
                    f"{rec['fixed']['pos_err_final'] * 1e3:.2f} mm / "
                    f"{rec['fixed']['rot_err_final_deg']:.2f} deg"
                    if res.success
                    else f"no plan ({res.time_s:.1f} s)"
                ),
                flush=True,
            )
    return [done[(*v, s)] for v in variants for s in seeds if (*v, s) in done]


def summarise(records, variants) -> list[dict]:
    rows = []
    for m, f_min, effort in variants:
        rs = [r for r in records if _key(r)[:3] == (m, f_min, effort)]
        ok = [r for r in rs if r["success"]]
        med = lambda v: statistics.median(v) if v else float("nan")  # noqa: E731
        nom = [r["nominal"] for r in ok]
        fix = [r["fixed"] for r in ok]
        rob = [x for r in ok for x in r["robust"]]
        rows.append(
            {
                "margin": m,
                "f_min": f_min,
                "effort_margin": effort,
                "planned": len(ok),
                "seeds": len(rs),
                "checked": sum(r["check"] for r in ok),
                "plan_s_median": med([r["plan_s"] for r in rs]),
                "nominal_within": sum(x["within"] for x in nom),
                "nominal_pos_median": med([x["pos_err_final"] for x in nom]),
                "nominal_pos_max": max((x["pos_err_final"] for x in nom), default=float("nan")),
                "nominal_rot_max": max((x["rot_err_final_deg"] for x in nom), default=float("nan")),
                "nominal_force_median": med([x["force_err_median"] for x in nom]),
                "fixed_within": sum(x["within_robust"] for x in fix),
                "fixed_pos_median": med([x["pos_err_final"] for x in fix]),
                "fixed_pos_max": max((x["pos_err_final"] for x in fix), default=float("nan")),
                "fixed_rot_max": max((x["rot_err_final_deg"] for x in fix), default=float("nan")),
                "robust_within": sum(x["within_robust"] for x in rob),
                "robust_n": len(rob),
                "replay_wall_median": med([x["wall_s"] for x in nom]),
                "duration_median": med([r["duration_s"] for r in ok]),
                "wall_per_plan_s": med(
                    [x["wall_s"] / r["plan_s"] for r, x in zip(ok, nom, strict=True)]
                ),
            }
        )
    return rows


def render(out: dict) -> str:
    t = out["tolerance"]
    lines = [
        "### Replay in MuJoCo (bench_replay.py)",
        "",
        H.machine_line(out["machine"], out["mode"]),
        "",
        f"The paper task, seeds 0-{out['seeds'] - 1}, paper sampling, per friction margin "
        "(`contact.friction_margin`: rolling contacts planned inside mu (1 - m)) and squeeze "
        "(`contact.f_min`, the least normal force) and torque headroom (`hand.effort_margin`: "
        "torques planned within (1 - m) of the efforts). "
        f"Nominal: the plan's own model; tolerance {t['pos'] * 1e3:g} mm / {t['rot']:g} deg at the goal, "
        f"normal forces {100 * t['force']:g} % (worst finger's median). Fixed error: `{FIXED}` "
        f"(the issue's target case); robust: draws from the `[replay]` ranges {out['ranges']}; "
        f"both judged at {t['robust_pos'] * 1e3:g} mm / {t['robust_rot']:g} deg. kp = {out['kp']:g} N m/rad.",
        "",
    ]
    rows = []
    for r in out["rows"]:
        f = lambda x, s=1e3, p=3: "-" if x != x else f"{x * s:.{p}f}"  # noqa: E731
        rows.append(
            [
                f"{r['margin']:g}",
                f"{r['f_min']:g} N",
                f"{r['effort_margin']:g}",
                f"{r['planned']}/{r['seeds']} ({r['checked']} check)",
                f"{r['plan_s_median']:.2f} s",
                f"{r['nominal_within']}/{r['planned']}",
                f"{f(r['nominal_pos_median'])} / {f(r['nominal_pos_max'])} mm, {f(r['nominal_rot_max'], 1, 3)} deg",
                f"{f(r['nominal_force_median'], 100, 2)} %",
                f"{r['fixed_within']}/{r['planned']}",
                f"{f(r['fixed_pos_median'], 1e3, 2)} / {f(r['fixed_pos_max'], 1e3, 2)} mm, {f(r['fixed_rot_max'], 1, 2)} deg",
                f"{r['robust_within']}/{r['robust_n']}",
                f"{r['replay_wall_median']:.2f} s for {r['duration_median']:.1f} s ({f(r['wall_per_plan_s'], 1, 2)}x planning)",
            ]
        )
    lines.append(
        H.md_table(
            [
                "margin",
                "f_min",
                "effort margin",
                "planned",
                "plan time (median)",
                "nominal within",
                "nominal goal error (median / max)",
                "force error (median)",
                "fixed error within",
                "fixed error goal (median / max)",
                "robust within",
                "replay wall (median)",
            ],
            rows,
        )
    )
    return "\n".join(lines)


def main() -> int:
    ap = H.arguments(__doc__.split("\n")[0], quick="4 seeds, 2 variants, 2 draws")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--draws", type=int, default=None)
    ap.add_argument("--resume", action="store_true")
    a = H.parse(ap, render=render)
    n = a.seeds or (4 if a.quick else 16)
    draws = a.draws or (2 if a.quick else 8)
    variants = QUICK_VARIANTS if a.quick else VARIANTS
    H.setup_jax()  # before the machine's description initialises jax's backend
    mach = H.machine("float64")
    t0 = time.perf_counter()
    records = run(list(range(n)), variants, draws, a.resume)

    s = H.paper_config().replay
    tol = {
        "pos": s.pos_tol,
        "rot": s.rot_tol_deg,
        "force": s.force_tol,
        "robust_pos": s.robust_pos_tol,
        "robust_rot": s.robust_rot_tol_deg,
    }
    out = {
        "mode": "quick" if a.quick else "full",
        "machine": mach,
        "seeds": n,
        "draws": draws,
        "kp": s.kp,
        "tolerance": tol,
        "ranges": {
            "friction": s.robust_friction,
            "mass": s.robust_mass,
            "radii": s.robust_radii,
            "torque_noise": s.robust_torque_noise,
            "pose": s.robust_pose,
        },
        "rows": summarise(records, variants),
        "total_s": time.perf_counter() - t0,
    }
    H.finish(mach)
    H.publish("bench_replay", out, render, write_md=not a.no_md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
