"""What each speed lever of REACHABLE buys, side by side in one run on the same edges.

    python bench/bench_ablation.py --quick   # E = 1, 12 edges
    python bench/bench_ablation.py           # E = 1 and 16, 48 edges

Variants of the current kernel (same config otherwise), each compiled once per E and timed on
the same edges (X_init to X_goal and to subgoals drawn as the planner draws them, the paper's
+-180 deg by default):

- ``default``: chunked integrate-and-check with the early exit over steps, and the force
  solver's early exit (``solver.early_exit``);
- ``no solver exit``: every force solve runs all its steps;
- ``no step exit``: one chunk covering the whole edge (all steps always integrated and checked);
- ``neither``;
- ``YNNPACK fusions on``: ``default`` in a child process without the XLA flag that
  jaxmanip/xla_flags.py adds (XLA's own default, YNNPACK fusions on), when the flag applies;
- ``baseline <rev>``: the package and config of git revision ``--baseline`` (default
  6af4fc8, the last commit before these levers: forward-mode qdd, a per-step vmap that
  recomputes the kinematics, nested vmaps over edges and modes, 400 solver steps always),
  imported from a temporary copy under another package name (``_harness.revision_package``:
  the flat package of old revisions or the kernels/ and planning/ folders of new ones).

Each row reports compile (lower + compile), the median time per edge over two passes (after a
warm-up pass) and how its verdicts compare with ``default`` (feasible / first failing step /
reason differ, of E x N).
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _harness as H

jax = H.setup_jax()

import numpy as np  # noqa: E402

from jaxmanip import load_model, params_from_config, reachable  # noqa: E402
from jaxmanip.xla_flags import YNN_OFF  # noqa: E402


def run_variant(fn, model, params, batches, reps=2):
    """Compile on the first batch, warm up, then the median over ``reps`` passes of the total
    time of all batches, and the results of the last pass."""
    c = H.compile_timed(fn, model, params, batches[0])
    compiled, compile_s = c.executable, c.total_s
    outs = [jax.block_until_ready(compiled(model, params, b)) for b in batches]
    passes = []
    for _ in range(reps):
        t0 = time.perf_counter()
        outs = [jax.block_until_ready(compiled(model, params, b)) for b in batches]
        passes.append(time.perf_counter() - t0)
    cat = {
        k: np.concatenate([np.asarray(getattr(o, k)) for o in outs])
        for k in ("feasible", "first_fail", "reason", "cost")
    }
    return compile_s, float(np.median(passes)), cat


YNN_ROW = "YNNPACK fusions on"


def row_of(E, name, compile_s, total_s, cat, ref, n_edges) -> dict:
    return dict(
        E=E,
        variant=name,
        compile_s=compile_s,
        per_edge_s=total_s / n_edges,
        feasible_differ=int(np.sum(cat["feasible"] != ref["feasible"])),
        first_fail_differ=int(np.sum(cat["first_fail"] != ref["first_fail"])),
        reason_differ=int(np.sum(cat["reason"] != ref["reason"])),
        instances=int(cat["feasible"].size),
        feasible=int(np.sum(cat["feasible"])),
    )


def ynn_on_child(args) -> dict:
    """The default variant in a child process with XLA's own default for YNNPACK fusions (the
    flag of jaxmanip/xla_flags.py left out): {E: (compile_s, total_s, verdicts)}."""
    flags = " ".join(f for f in os.environ.get("XLA_FLAGS", "").split() if f != YNN_OFF)
    env = {**os.environ, "XLA_FLAGS": flags, "JAXMANIP_XLA_DEFAULTS": "0"}
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "ynn.pkl"
        cmd = [sys.executable, __file__, "--no-md", "--angle", str(args.angle)]
        cmd += ["--quick"] if args.quick else []
        subprocess.run([*cmd, "--default-only", str(out)], check=True, env=env)
        with open(out, "rb") as f:
            return pickle.load(f)


def main(argv=None):
    ap = H.arguments(__doc__)
    ap.add_argument("--angle", type=float, default=180.0, help="subgoal rotations within +-deg")
    ap.add_argument("--baseline", default="6af4fc8", help="git revision ('' for none)")
    ap.add_argument("--default-only", default=None, help=H.argparse.SUPPRESS)  # the child run
    args = H.parse(ap, argv, render)
    mode = "quick" if args.quick else "full"
    sizes = (1,) if args.quick else (1, 16)
    n_edges = 12 if args.quick else 48
    base = H.paper_config()
    cfg = H.with_subgoal_angle(base, args.angle)
    model = load_model(cfg)
    params = params_from_config(cfg, model)
    N = len(params.modes)
    info = H.machine("float64")
    print(H.machine_line(info, mode), flush=True)
    edges = H.bench_edges(cfg, model, n_edges)

    no_solver = dataclasses.replace(
        params, solver=dataclasses.replace(params.solver, early_exit=False)
    )
    variants = [
        ("default", reachable, model, params),
        ("no solver exit", reachable, model, no_solver),
        ("no step exit", reachable, model, params_from_config(cfg, model, chunks=1)),
        ("neither", reachable, model, params_from_config(cfg, model, chunks=1)),
    ]
    variants[3] = (
        "neither",
        reachable,
        model,
        dataclasses.replace(variants[2][3], solver=no_solver.solver),
    )
    if args.default_only:  # child: the default variant only, under this process's XLA flags
        variants, args.baseline = variants[:1], ""
    ynn = None
    if not args.default_only and YNN_OFF in os.environ.get("XLA_FLAGS", ""):
        ynn = ynn_on_child(args)
    tmp = None
    if args.baseline:
        tmp = Path(tempfile.mkdtemp(prefix="jaxmanip_base_"))
        rev = H.revision_package(args.baseline, tmp)
        bcfg = H.with_subgoal_angle(rev.cfg, args.angle)
        bmodel = rev.config.load_model(bcfg)
        variants.append(
            (
                f"baseline {args.baseline}",
                rev.local_planner.reachable,
                bmodel,
                rev.params.params_from_config(bcfg, bmodel),
            )
        )

    rows, raws = [], {}
    for E in sizes:
        batches = [H.edges_slice(edges, s, s + E) for s in range(0, n_edges, E)]
        ref = None
        for name, fn, m, p in variants:
            if name.startswith("baseline"):
                fields = [f.name for f in dataclasses.fields(batches[0])]
                bt = [rev.local_planner.Edge(**{k: getattr(b, k) for k in fields}) for b in batches]
            else:
                bt = batches
            compile_s, total_s, cat = run_variant(fn, m, p, bt)
            if ref is None:
                ref = cat
            if args.default_only:  # the child hands its measurement back as it is
                raws[E] = (compile_s, total_s, cat)
            row = row_of(E, name, compile_s, total_s, cat, ref, n_edges)
            rows.append(row)
            print(
                f"E={E} {name}: {H.fmt_time(row['per_edge_s'])}/edge, compile "
                f"{compile_s:.1f} s, verdicts differ {row['feasible_differ']}, first fail "
                f"{row['first_fail_differ']}",
                flush=True,
            )
        if ynn is not None:
            compile_s, total_s, cat = ynn[E]
            rows.append(row_of(E, YNN_ROW, compile_s, total_s, cat, ref, n_edges))
            print(f"E={E} {YNN_ROW}: {H.fmt_time(total_s / n_edges)}/edge", flush=True)
    if args.default_only:
        with open(args.default_only, "wb") as f:
            pickle.dump(raws, f)
        return rows
    for r in rows:
        d = next(x for x in rows if x["E"] == r["E"] and x["variant"] == "default")
        r["over_default"] = r["per_edge_s"] / d["per_edge_s"]
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)
    H.finish(info)
    out = dict(mode=mode, machine=info, angle_deg=args.angle, N=N, edges=n_edges, rows=rows)
    H.publish("bench_ablation", out, render, write_md=not args.no_md)
    return out


def render(o) -> str:
    return "\n".join(
        [
            "### REACHABLE, lever by lever (`bench/bench_ablation.py`)",
            "",
            H.machine_line(o["machine"], o["mode"]),
            f"{o['edges']} edges (X_init to X_goal and to subgoals within +-{o['angle_deg']:g} "
            f"deg), N = {o['N']} modes; each variant compiled once per E, time per edge the "
            "median of two passes after a warm-up; verdicts compared with `default` "
            "(of E x N instances).",
            "",
            H.md_table(
                [
                    "E",
                    "variant",
                    "per edge",
                    "/ default",
                    "compile",
                    "feasible",
                    "verdicts differ",
                    "first fail differ",
                    "reason differ",
                ],
                [
                    [
                        r["E"],
                        r["variant"],
                        H.fmt_time(r["per_edge_s"]),
                        f"{r['over_default']:.2f}x",
                        f"{r['compile_s']:.1f} s",
                        f"{r['feasible']}/{r['instances']}",
                        r["feasible_differ"],
                        r["first_fail_differ"],
                        r["reason_differ"],
                    ]
                    for r in o["rows"]
                ],
            ),
        ]
    )


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
