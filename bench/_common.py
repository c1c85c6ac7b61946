"""Shared helpers of the bench scripts: machine facts, timing, JSON output, RESULTS.md tables.

Import this module before anything that imports jax: it turns on float64 (the planner's
dtype) and, when asked for, several host devices (``XLA_FLAGS`` must be set before jax loads).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import resource
import statistics
import sys
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
RESULTS_DIR = BENCH / "results"
RESULTS_MD = BENCH / "RESULTS.md"

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def host_devices(n: int) -> None:
    """Ask XLA for ``n`` CPU devices; only has an effect before jax is first imported."""
    if "jax" in sys.modules:
        raise RuntimeError("host_devices() must run before jax is imported")
    flag = f"--xla_force_host_platform_device_count={int(n)}"
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + flag).strip()


def setup_jax():
    """Import jax on the CPU with float64 on; no persistent compilation cache (compile times
    measured here are cold ones)."""
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    import jax

    jax.config.update("jax_enable_x64", True)
    return jax


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def load_average() -> tuple[float, float, float]:
    try:
        return os.getloadavg()
    except OSError:
        return (float("nan"),) * 3


def machine(dtype: str) -> dict:
    """The facts every table carries."""
    import jax

    return dict(
        cpu=cpu_model(),
        cores=os.cpu_count(),
        jax=jax.__version__,
        devices=len(jax.devices()),
        backend=jax.default_backend(),
        dtype=dtype,
        python=platform.python_version(),
        date=_dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
        load_before=[round(x, 2) for x in load_average()],
        commit=git_commit(),
    )


def git_commit() -> str:
    """HEAD's short hash, with ``+dirty`` when jaxmanip/ or configs/ differ from it (read only)."""
    import subprocess

    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "--no-optional-locks", "status", "--porcelain", "--", "jaxmanip", "configs"],
            cwd=ROOT,
            capture_output=True,
            text=True,
        ).stdout.strip()
    except OSError:
        return "unknown"
    return (head or "unknown") + ("+dirty" if dirty else "")


def maxrss_mib() -> float:
    """Peak resident set size of this process so far [MiB] (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def timeit(fn, reps: int, warmup: int = 1, budget_s: float | None = None) -> dict:
    """Call ``fn()`` ``warmup`` times, then up to ``reps`` times (stopping early after
    ``budget_s`` seconds, at least once); wall-clock seconds per call: median, min, all."""
    for _ in range(warmup):
        fn()
    times = []
    start = time.perf_counter()
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if budget_s is not None and time.perf_counter() - start > budget_s:
            break
    return dict(median=statistics.median(times), min=min(times), reps=len(times), all=times)


def percentile(xs, q: float) -> float:
    xs = sorted(xs)
    if not xs:
        return float("nan")
    k = min(len(xs) - 1, max(0, round(q / 100 * (len(xs) - 1))))
    return float(xs[k])


def fmt_time(s: float | None) -> str:
    """Seconds in a readable unit."""
    if s is None or s != s:
        return "-"
    if s >= 1:
        return f"{s:.2f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.2f} ms"
    return f"{s * 1e6:.1f} us"


def write_json(name: str, data: dict) -> Path:
    """``results/<name>.json`` (the latest run, whichever mode) and a copy
    ``results/<name>.<mode>.json``, so a quick run does not hide the last full one."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    text = json.dumps(data, indent=1, default=_json_default) + "\n"
    path = RESULTS_DIR / f"{name}.json"
    path.write_text(text)
    if "mode" in data:
        (RESULTS_DIR / f"{name}.{data['mode']}.json").write_text(text)
    return path


def _json_default(x):
    try:
        import numpy as np

        if isinstance(x, np.generic):
            return x.item()
        if isinstance(x, np.ndarray):
            return x.tolist()
    except ImportError:
        pass
    return str(x)


def machine_line(m: dict, mode: str) -> str:
    load = m.get("load_before")
    after = m.get("load_after")
    loaded = (load and load[0] > 0.5 * (m.get("cores") or 1)) or (
        after and after[0] > 0.5 * (m.get("cores") or 1)
    )
    note = (
        " **Taken under load** (other sessions were running tests on the same cores)."
        if loaded
        else ""
    )
    return (
        f"Mode `{mode}`; {m['cpu']}, {m['cores']} cores, {m['devices']} jax device(s) "
        f"({m['backend']}), jax {m['jax']}, {m['dtype']}, {m['date']}, commit "
        f"{m.get('commit', '?')}; load average "
        f"{load} before, {after} after.{note}"
    )


def publish(name: str, out: dict, render, write_md: bool = True) -> Path:
    """Write ``out`` as ``results/<name>.json``, print its markdown (``render(out)``) and, if
    ``write_md``, put it in RESULTS.md's section ``name``."""
    path = write_json(name, out)
    md = render(out)
    print(md)
    if write_md:
        update_section(name, md)
    print(f"wrote {path}")
    return path


def update_section(name: str, body: str) -> None:
    """Replace the text between ``<!-- name -->`` and ``<!-- /name -->`` in RESULTS.md (append
    the section if it is missing), keeping every other section as it is."""
    start, end = f"<!-- {name} -->", f"<!-- /{name} -->"
    text = RESULTS_MD.read_text() if RESULTS_MD.exists() else "# Bench results\n"
    block = f"{start}\n{body.rstrip()}\n{end}"
    if start in text and end in text:
        head, rest = text.split(start, 1)
        _, tail = rest.split(end, 1)
        text = head + block + tail
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    RESULTS_MD.write_text(text)


def md_table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)
