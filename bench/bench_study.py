"""A study through ``jaxmanip sweep``: the local process pool against the Ray engine, side by
side in one run, on the same grid.

    python bench/bench_study.py --quick      # 4 points x 4 seeds = 16 tasks
    python bench/bench_study.py              # 16 points x 16 seeds = 256 tasks

The task is the paper's with rotations sampled within +-45 deg and 150 candidates at most (the
tests' quick task, seconds per plan), on a grid of friction x goal angle. Each engine runs the
whole grid as a fresh ``jaxmanip sweep`` process with 2 workers and its own fresh persistent
compilation cache (so each compiles once, then its second worker loads the executable); wall
time from start to exit. The records must be identical (wall times aside); the Ray engine
reports the compilations per worker.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _harness as H

GRID = {
    "full": ["contact.friction=0.45,0.5,0.55,0.6", "task.goal_angle_deg=20,25,30,35"],
    "quick": ["contact.friction=0.5,0.6", "task.goal_angle_deg=25,30"],
}


def _config(folder: Path) -> Path:
    sys.path.insert(0, str(H.ROOT / "tests"))
    from _planner_cases import write_config

    return write_config(folder)


def _sweep(cfg: Path, seeds: str, grid: list[str], engine: str, folder: Path) -> dict:
    out = folder / f"{engine}.jsonl"
    cmd = [sys.executable, "-m", "jaxmanip", "sweep", "--config", str(cfg), "--seeds", seeds]
    cmd += ["--out", str(out), "--workers", "2", "--cache", str(folder / f"cache-{engine}")]
    cmd += ["--engine", engine] + [a for g in grid for a in ("--set", g)]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{engine} sweep failed:\n{r.stderr[-3000:]}")
    recs = [json.loads(x) for x in out.read_text().splitlines() if x.strip()]
    compiles = [ln for ln in r.stderr.splitlines() if "compil" in ln]
    return {"wall_s": wall, "records": recs, "stderr_compiles": compiles}


def _timeless(r: dict) -> dict:
    return {k: v for k, v in r.items() if k not in ("time_s", "compile_s")}


def main() -> int:
    a = H.parse(H.arguments(__doc__.split("\n")[0], quick="4 points x 4 seeds"), render=render)
    mode = "quick" if a.quick else "full"
    seeds = "0:4" if a.quick else "0:16"
    mach = H.machine("float64")
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        cfg = _config(folder)
        runs = {e: _sweep(cfg, seeds, GRID[mode], e, folder) for e in ("local", "ray")}
    key = lambda r: (json.dumps(r["overrides"], sort_keys=True), r["seed"])  # noqa: E731
    loc = {key(r): _timeless(r) for r in runs["local"]["records"]}
    ray = {key(r): _timeless(r) for r in runs["ray"]["records"]}
    out = {
        "mode": mode,
        "machine": mach,
        "tasks": len(loc),
        "grid": GRID[mode],
        "seeds": seeds,
        "local_wall_s": runs["local"]["wall_s"],
        "ray_wall_s": runs["ray"]["wall_s"],
        "ratio": runs["ray"]["wall_s"] / runs["local"]["wall_s"],
        "identical": loc == ray,
        "successes": sum(r["success"] for r in loc.values()),
        "compiles_local": runs["local"]["stderr_compiles"],
        "compiles_ray": runs["ray"]["stderr_compiles"],
    }
    H.finish(mach)
    H.publish("bench_study", out, render, write_md=not a.no_md)
    return 0


def render(out: dict) -> str:
    return "\n".join(
        [
            "### Studies: the local pool against Ray (bench_study.py)",
            "",
            H.machine_line(out["machine"], out["mode"]),
            "",
            f"{out['tasks']} tasks (grid {' x '.join(out['grid'])}, seeds {out['seeds']}; the "
            "+-45 deg quick task), `jaxmanip sweep --workers 2 --cache DIR` per engine, each from "
            "a fresh process and an empty cache, one after the other.",
            "",
            H.md_table(
                ["engine", "wall", "records", "compilations"],
                [
                    [
                        "local pool",
                        f"{out['local_wall_s']:.1f} s",
                        f"{out['successes']}/{out['tasks']} planned",
                        "; ".join(out["compiles_local"]),
                    ],
                    [
                        "ray",
                        f"{out['ray_wall_s']:.1f} s ({out['ratio']:.2f}x)",
                        "identical" if out["identical"] else "**DIFFER**",
                        "; ".join(out["compiles_ray"]),
                    ],
                ],
            ),
        ]
    )


if __name__ == "__main__":
    raise SystemExit(main())
