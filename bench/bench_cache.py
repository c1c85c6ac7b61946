"""The persistent compilation cache, cold against warm: what a user waits for (issue 36).

    python bench/bench_cache.py              # jaxmanip plan on the default config, 2 rounds
    python bench/bench_cache.py --seed 3 --rounds 1 --results /tmp/r

``jaxmanip plan --seed S`` on the paper's task (the default config) in a child process, three
times a round, one after the other: with the cache off (``JAXMANIP_CACHE_DIR=off``), cold (the
cache in a fresh empty folder) and warm (the same folder, filled by the cold run). Each run's
wall time from its start to its exit, the planner's compile time as it reports it (``compiled in
X s`` on stderr; warm: loaded from the cache) and its planning time (the plan file's ``time_s``),
with the cores other work kept busy just before it. The ratios are of the rounds' medians. The
plans must be the same (their plan files' arrays equal, timings aside): the cache changes when
a program is compiled, never what it computes.
"""

from __future__ import annotations

import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _harness as H

jax = H.setup_jax()  # no JAX_COMPILATION_CACHE_DIR here or in the children

import numpy as np  # noqa: E402

NAME = "bench_cache"
COMPILED = re.compile(r"compiled in ([0-9.]+) s")
TIMINGS = ("time_s", "compile_s")  # the plan file's meta keys that differ from run to run
KINDS = ("off", "cold", "warm")


def run_plan(seed: int, cache: str, out: Path) -> dict:
    """Wall time [s], reported compile time [s] and planning time [s] of one ``jaxmanip plan``
    in a child process with ``JAXMANIP_CACHE_DIR=cache``; its plan written to ``out``."""
    busy = H.busy_cores()
    cmd = [sys.executable, "-m", "jaxmanip", "plan", "--seed", str(seed), "--out", str(out)]
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(JAXMANIP_CACHE_DIR=cache, PYTHONPATH=str(H.ROOT))
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=H.ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    m = COMPILED.search(r.stderr)
    if r.returncode not in (0, 1) or m is None:
        sys.exit(f"jaxmanip plan exited {r.returncode}:\n{r.stderr[-3000:]}")
    plan_s = json.loads(str(np.load(out)["meta"]))["time_s"] if out.exists() else None
    return dict(
        wall_s=wall, compile_s=float(m.group(1)), plan_s=plan_s, planned=r.returncode == 0,
        busy_before=busy,
    )  # fmt: skip


def _plan_content(path: Path) -> dict:
    """A plan file's arrays, its meta without the timings (:data:`TIMINGS`)."""
    with np.load(path) as f:
        out = {k: f[k] for k in f.files}
    meta = json.loads(str(out.pop("meta")))
    out["meta"] = json.dumps({k: v for k, v in meta.items() if k not in TIMINGS})
    return out


def same_plans(paths: list[Path]) -> bool:
    """Whether the plan files hold the same plan, timings aside (all planned, or none)."""
    if not all(p.exists() for p in paths):
        return not any(p.exists() for p in paths)
    first, *rest = (_plan_content(p) for p in paths)
    return all(
        sorted(f) == sorted(first) and all(np.array_equal(f[k], first[k]) for k in first)
        for f in rest
    )


def folder_size(folder: Path) -> tuple[int, int]:
    """(files, bytes) in ``folder``."""
    files = [p for p in folder.rglob("*") if p.is_file()]
    return len(files), sum(p.stat().st_size for p in files)


def one_round(seed: int, tmp: Path, i: int) -> tuple[dict, list[Path]]:
    """Round ``i``: off, cold and warm (module docstring) in a fresh cache folder under
    ``tmp``; {kind: run} and the plan files."""
    cache = tmp / f"cache{i}"
    runs, plans = {}, []
    for kind, setting in zip(KINDS, ("off", str(cache), str(cache)), strict=True):
        plans.append(tmp / f"{kind}{i}.npz")
        runs[kind] = run_plan(seed, setting, plans[-1])
        print(f"round {i} {kind}: {runs[kind]}", flush=True)
        if kind == "cold":
            runs[kind]["entries"], runs[kind]["bytes"] = folder_size(cache)
    return runs, plans


def main(argv=None):
    ap = H.arguments(__doc__, quick=None)
    ap.add_argument("--seed", type=int, default=0, help="the plan's seed (default 0)")
    ap.add_argument("--rounds", type=int, default=2, help="rounds of off, cold, warm (2)")
    args = H.parse(ap, argv, render)
    info = H.machine("float64")
    print(H.machine_line(info, "full"), flush=True)
    rounds, plans = [], []
    with tempfile.TemporaryDirectory(prefix="jaxmanip-bench-cache-") as tmp:
        for i in range(args.rounds):
            runs, files = one_round(args.seed, Path(tmp), i)
            rounds.append(runs)
            plans += files
        same = same_plans(plans)
    H.finish(info)
    out = dict(mode="full", machine=info, seed=args.seed, rounds=rounds, same_plans=same)
    H.publish(NAME, out, render, write_md=not args.no_md)
    return out


def _median(rounds: list[dict], kind: str, key: str) -> float:
    return statistics.median(r[kind][key] for r in rounds)


def render(o) -> str:
    rounds = o["rounds"]
    rows = [
        [i, kind, H.fmt_time(r["wall_s"]), H.fmt_time(r["compile_s"]), H.fmt_time(r["plan_s"]),
         "yes" if r["planned"] else "no", r["busy_before"]]
        for i, runs in enumerate(rounds) for kind, r in runs.items()
    ]  # fmt: skip
    wall = {k: _median(rounds, k, "wall_s") for k in KINDS}
    comp = {k: _median(rounds, k, "compile_s") for k in KINDS}
    entries = sorted({r["cold"]["entries"] for r in rounds})
    mib = max(r["cold"]["bytes"] for r in rounds) / 2**20
    return "\n".join([
        "### Persistent compilation cache (`bench/bench_cache.py`, issue 36)", "",
        H.machine_line(o["machine"], o["mode"]),
        f"`jaxmanip plan --seed {o['seed']}` on the default config (the paper's task) in a child "
        "process, three runs a round one after the other: the cache off (`JAXMANIP_CACHE_DIR="
        "off`), cold (a fresh empty cache folder) and warm (the folder the cold run filled). "
        "Wall time from start to exit; compile as the planner reports it (`compiled in X s`; "
        "warm: loaded from the cache); planning: the plan's `time_s`; busy: cores other work "
        "kept busy just before the run.", "",
        H.md_table(["round", "run", "wall", "compile", "planning", "planned", "busy"], rows), "",
        f"Medians over the rounds, warm / cold: wall {H.ratio(wall['warm'], wall['cold'])}, "
        f"compile {H.ratio(comp['warm'], comp['cold'])}; warm / off: wall "
        f"{H.ratio(wall['warm'], wall['off'])}; cold / off: wall "
        f"{H.ratio(wall['cold'], wall['off'])}, compile {H.ratio(comp['cold'], comp['off'])} "
        f"(what writing the cache costs). A cold run wrote {', '.join(map(str, entries))} "
        f"entries, {mib:.1f} MiB. The plans "
        + ("are the same (plan files equal, timings aside)." if o["same_plans"] else "**differ**."),
    ])  # fmt: skip


if __name__ == "__main__":
    main()
