"""The command-line sweep end to end, as a user runs it: wall time of ``jaxmanip sweep``.

    python bench/bench_sweep.py --quick              # seeds 0:64, 2 processes
    python bench/bench_sweep.py                      # seeds 0:1000, 2 processes
    python bench/bench_sweep.py --workers 1 --batch 1 --compare OLD.jsonl --keep NEW.jsonl

``jaxmanip sweep --seeds 0:N --workers W [--batch b]`` in a child process on the paper's task
(the default config), timed from its start to its exit: compile, planning, the pool's start and
end, writing the records, all included (issue 24's target: 1000 seeds in at most 10 minutes on
the 2-core CPU). ``bench_planner`` times ``Planner.run`` inside one process and extrapolates;
this is the measured figure. With ``--compare``, every seed's plan is compared with a records
file of an earlier run (success, stop, candidates, subgoals, iterations, edges, mode sequence):
a change that only makes the planner faster plans the same.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _harness as H

PLAN_KEYS = ("success", "stop", "candidates", "subgoals", "iterations", "edges", "mode_sequence")


def records(path: Path) -> dict[int, dict]:
    """{seed: record} of a sweep's .jsonl."""
    out = {}
    for line in path.read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            out[int(r["seed"])] = r
    return out


def compare(new: dict[int, dict], old: dict[int, dict]) -> dict:
    """Seeds in both whose plans differ in any of ``PLAN_KEYS`` (and which keys)."""
    both = sorted(set(new) & set(old))
    differ = {
        s: [k for k in PLAN_KEYS if new[s].get(k) != old[s].get(k)]
        for s in both
        if any(new[s].get(k) != old[s].get(k) for k in PLAN_KEYS)
    }
    return dict(seeds_compared=len(both), differ={str(s): v for s, v in differ.items()})


def run_sweep(seeds: int, workers: int, batch: int | None, out: Path, log: Path) -> float:
    """Wall time [s] of ``jaxmanip sweep`` in a child process (its output to ``log``)."""
    cmd = [sys.executable, "-m", "jaxmanip", "sweep", "--seeds", f"0:{seeds}"]
    cmd += ["--workers", str(workers), "--search", "paper", "--out", str(out)]
    if batch is not None:
        cmd += ["--batch", str(batch)]
    # compiled afresh: the user's persistent compilation cache off
    env = dict(os.environ, PYTHONPATH=str(H.ROOT), JAXMANIP_CACHE_DIR="off")
    t0 = time.perf_counter()
    with log.open("w") as fh:
        rc = subprocess.run(
            cmd, cwd=H.ROOT, env=env, stdout=fh, stderr=subprocess.STDOUT
        ).returncode
    wall = time.perf_counter() - t0
    if rc != 0:
        sys.exit(f"jaxmanip sweep exited {rc}; its output: {log}")
    return wall


def main(argv=None):
    ap = H.arguments(__doc__, quick="seeds 0:64 (about 1.5 min)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds 0:N (default 1000; quick 64)")
    ap.add_argument("--workers", type=int, default=2, help="--workers of the sweep (default 2)")
    ap.add_argument("--batch", type=int, default=None, help="--batch (default: the CLI's)")
    ap.add_argument("--compare", type=Path, default=None, help="records of an earlier sweep")
    ap.add_argument("--keep", type=Path, default=None, help="copy the records here")
    args = H.parse(ap, argv, render)
    mode = "quick" if args.quick else "full"
    seeds = args.seeds or (64 if args.quick else 1000)
    info = H.machine("float64")
    print(H.machine_line(info, mode), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        out, log = Path(tmp) / "sweep.jsonl", Path(tmp) / "sweep.log"
        wall = run_sweep(seeds, args.workers, args.batch, out, log)
        recs = records(out)
        if args.keep:
            shutil.copyfile(out, args.keep)
    H.finish(info)
    res = dict(
        mode=mode,
        machine=info,
        seeds=seeds,
        workers=args.workers,
        batch=args.batch,
        wall_s=wall,
        per_plan_s=wall / seeds,
        records=len(recs),
        successes=sum(bool(r.get("success")) for r in recs.values()),
        compile_s=sorted({round(float(r["compile_s"]), 1) for r in recs.values()}),
        median_time_s=statistics.median(float(r["time_s"]) for r in recs.values()),
    )
    if args.compare:
        res["compare"] = dict(file=str(args.compare), **compare(recs, records(args.compare)))
    H.publish("bench_sweep", res, render, write_md=not args.no_md)
    return res


def render(o) -> str:
    lines = [
        "### The command-line sweep (`bench/bench_sweep.py`, issue 24)",
        "",
        H.machine_line(o["machine"], o["mode"]),
        "Task: the paper's (configs/yashima2004.toml, +-180 deg sampling); `jaxmanip sweep "
        f"--seeds 0:{o['seeds']} --workers {o['workers']}"
        + (f" --batch {o['batch']}" if o["batch"] else "")
        + "` in a child process, wall time from its start to its exit (compile included).",
        "",
    ]
    mins, secs = divmod(o["wall_s"], 60)
    row = [
        o["seeds"],
        o["workers"],
        o["batch"] or "CLI default",
        f"{int(mins)}:{secs:04.1f}",
        f"{o['per_plan_s']:.2f} s",
        f"{o['successes']} / {o['records']}",
        ", ".join(f"{c:.0f} s" for c in o["compile_s"]),
        f"{o['median_time_s']:.2f} s",
    ]
    head = ["seeds", "workers", "batch", "wall (m:s)", "per plan", "success", "compile"]
    lines.append(H.md_table(head + ["median time_s"], [row]))
    cmp_ = o.get("compare")
    if cmp_:
        n = len(cmp_["differ"])
        lines += [
            "",
            f"Plans against `{Path(cmp_['file']).name}`: {n} of {cmp_['seeds_compared']} seeds "
            f"differ in {', '.join(PLAN_KEYS)}"
            + (f" (seeds {', '.join(list(cmp_['differ'])[:10])})" if n else "")
            + ".",
        ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
