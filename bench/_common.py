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


def with_subgoal_angle(cfg, deg: float):
    """``cfg`` with the planner's subgoal rotations sampled within +-``deg`` (the benches'
    ``--angle``); any config dataclass with a ``planner`` field, a baseline revision's too."""
    import dataclasses

    return dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, angle_range_deg=deg))


def setup_jax():
    """Import jax (on the default backend: a GPU where there is one) with float64 on; no
    persistent compilation cache (compile times measured here are cold ones)."""
    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    from jaxmanip.xla_flags import apply_cpu_defaults, enable_float64

    apply_cpu_defaults()  # the XLA flags the command line runs with
    enable_float64()
    import jax

    return jax


def cpu_model() -> str:
    """The CPU's model name, with its clock from ``cpu MHz`` where the name gives none."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor() or "unknown"
    name = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")), "")
    mhz = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("cpu MHz")), "")
    if mhz and "Hz" not in name:
        name = f"{name} ({float(mhz) / 1000:.2f} GHz)"
    return name or platform.processor() or "unknown"


def load_average() -> tuple[float, float, float]:
    try:
        return os.getloadavg()
    except OSError:
        return (float("nan"),) * 3


def busy_cores(seconds: float = 1.0) -> float | None:
    """Cores kept busy by other work: the non-idle share of all CPUs over a ``seconds`` sample
    (``/proc/stat``) taken while this process sleeps, times the core count. Unlike the load
    average it does not remember the benchmark that ran just before."""

    def sample():
        with open("/proc/stat") as f:
            vals = [int(v) for v in f.readline().split()[1:]]
        return sum(vals), vals[3] + (vals[4] if len(vals) > 4 else 0)  # total, idle + iowait

    try:
        t0, i0 = sample()
        time.sleep(seconds)
        t1, i1 = sample()
    except (OSError, ValueError, IndexError):
        return None
    if t1 <= t0:
        return None
    return round((1 - (i1 - i0) / (t1 - t0)) * (os.cpu_count() or 1), 2)


def machine(dtype: str) -> dict:
    """The facts every table carries."""
    import jax

    return dict(
        cpu=cpu_model(),
        cores=os.cpu_count(),
        jax=jax.__version__,
        devices=len(jax.devices()),
        backend=jax.default_backend(),
        device_kind=jax.devices()[0].device_kind,  # "cpu", or the accelerator's name
        dtype=dtype,
        python=platform.python_version(),
        date=_dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
        load_before=[round(x, 2) for x in load_average()],
        busy_before=busy_cores(),
        xla_flags=os.environ.get("XLA_FLAGS", ""),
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
    # Other work: cores busy in a sample just before the run (older results: the 1-minute
    # load average before, which also remembers a benchmark that ran just before this one).
    busy = m.get("busy_before")
    half = 0.5 * (m.get("cores") or 1)
    loaded = busy > half if busy is not None else bool(load and load[0] > half)
    note = (
        " **Taken under load** (other work was running on the same cores when it started)."
        if loaded
        else ""
    )
    busy_text = f"{busy} cores busy with other work just before; " if busy is not None else ""
    kind = m.get("device_kind")
    backend = m["backend"] if kind in (None, "cpu") else f"{m['backend']}: {kind}"
    return (
        f"Mode `{mode}`; {m['cpu']}, {m['cores']} cores, {m['devices']} jax device(s) "
        f"({backend}), jax {m['jax']}, {m['dtype']}, {m['date']}, commit "
        f"{m.get('commit', '?')}; {busy_text}load average "
        f"{load} before, {after} after (this run's own included)"
        + (f"; XLA_FLAGS `{m['xla_flags']}`" if m.get("xla_flags") else "")
        + f".{note}"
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
