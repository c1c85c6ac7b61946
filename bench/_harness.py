"""The benches' shared harness: what every bench script uses, so that no bench imports another.

- records: ``results_dir()`` (``bench/results/``, or ``$BENCH_RESULTS_DIR`` / ``--results DIR``
  for a smoke run that must not overwrite them), JSON and JSONL records, RESULTS.md sections;
- the machine: ``machine()`` (CPU, cores, devices, jax, commit, load) and ``machine_line()``;
- setup: ``setup_jax()`` (float64, the command line's XLA flags), ``host_devices()``;
- configs and inputs: ``paper_task()``, ``with_subgoal_angle()``, ``bench_edges()`` (REACHABLE's
  bench edges), ``force_instances()`` (the force solver's random instances);
- timing: ``compile_timed()`` (lowering and compile timed apart from the run), ``timeit()``,
  ``interleaved()`` (variants called in turns, so that load hits them alike), ``ratio()``;
- other revisions: ``revision_package()`` (jaxmanip as of a git revision, under another name);
- pools: ``run_pool()`` / ``serve()`` (records planned by worker processes, resumable).

Import it before anything that imports jax: ``host_devices`` must run before jax loads.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib
import json
import os
import platform
import re
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
RESULTS_MD = BENCH / "RESULTS.md"
RESULTS_ENV = "BENCH_RESULTS_DIR"  # where records go instead of bench/results/

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


# ------------------------------------------------------------------ command line and records


def arguments(doc: str | None, quick: str | None = "under 3 minutes on 2 cores"):
    """An argument parser with the options every bench has: ``--quick`` (unless ``quick`` is
    None), ``--no-md``, ``--results DIR`` (records there, RESULTS.md untouched) and ``--render
    RECORD`` (print a record's RESULTS.md section, run nothing)."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawTextHelpFormatter)
    if quick is not None:
        ap.add_argument("--quick", action="store_true", help=quick)
    ap.add_argument("--no-md", action="store_true", help="do not update RESULTS.md")
    help = f"records to DIR, not bench/results/ (implies --no-md; or ${RESULTS_ENV})"
    ap.add_argument("--results", default=None, metavar="DIR", help=help)
    ap.add_argument("--render", default=None, metavar="RECORD", help="print RECORD's section")
    return ap


def parse(ap: argparse.ArgumentParser, argv=None, render=None) -> argparse.Namespace:
    """Parse; ``--results DIR`` (or ``$BENCH_RESULTS_DIR``) redirects the records and turns the
    RESULTS.md update off, for this process and the child processes it starts; ``--render
    RECORD`` prints ``render(record)`` and exits."""
    args = ap.parse_args(argv)
    if getattr(args, "render", None):
        if render is None:
            raise SystemExit(f"{ap.prog}: --render is not supported here")
        print(render(json.loads(Path(args.render).read_text())))
        raise SystemExit(0)
    if getattr(args, "results", None):
        os.environ[RESULTS_ENV] = str(Path(args.results).resolve())
    if os.environ.get(RESULTS_ENV):
        args.no_md = True
    return args


def results_dir() -> Path:
    """Where records go: ``$BENCH_RESULTS_DIR`` if set, else ``bench/results/``."""
    return Path(os.environ.get(RESULTS_ENV) or BENCH / "results")


def write_json(name: str, data: dict) -> Path:
    """``<results>/<name>.json`` (the latest run, whichever mode) and a copy
    ``<results>/<name>.<mode>.json``, so a quick run does not hide the last full one."""
    folder = results_dir()
    folder.mkdir(parents=True, exist_ok=True)
    text = json.dumps(data, indent=1, default=json_default) + "\n"
    path = folder / f"{name}.json"
    path.write_text(text)
    if "mode" in data:
        (folder / f"{name}.{data['mode']}.json").write_text(text)
    return path


def read_json(name: str, modes=("full", "quick"), folder: Path | None = None) -> dict | None:
    """The record ``<name>.<mode>.json`` of the first of ``modes`` there is, else None."""
    folder = folder or results_dir()
    for mode in modes:
        p = folder / f"{name}.{mode}.json"
        if p.exists():
            return json.loads(p.read_text())
    return None


def json_default(x):
    """numpy scalars and arrays as Python values; anything else as its ``str``."""
    if hasattr(x, "tolist") and hasattr(x, "dtype"):  # a numpy array or scalar
        return x.tolist()
    return str(x)


def read_jsonl(path: Path) -> list[dict]:
    """The records of a JSON-lines file (none if it does not exist)."""
    if not path.exists():
        return []
    return [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()]


def append_jsonl(path: Path, record: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(record, default=json_default) + "\n")


# ------------------------------------------------------------------ the machine


def host_devices(n: int) -> None:
    """Ask XLA for ``n`` CPU devices; only has an effect before jax is first imported."""
    if "jax" in sys.modules:
        raise RuntimeError("host_devices() must run before jax is imported")
    flag = f"--xla_force_host_platform_device_count={int(n)}"
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + flag).strip()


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


def load_average() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return [float("nan")] * 3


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
    return None if t1 <= t0 else round((1 - (i1 - i0) / (t1 - t0)) * (os.cpu_count() or 1), 2)


def machine(dtype: str = "float64") -> dict:
    """The facts every record carries (``finish`` adds the load average after the run)."""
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
        load_before=load_average(),
        busy_before=busy_cores(),
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        commit=git_commit(),
    )


def finish(info: dict) -> dict:
    info["load_after"] = load_average()  # after the run, its own load included
    return info


def git_commit() -> str:
    """HEAD's short hash, with ``+dirty`` when jaxmanip/ or configs/ differ from it (read only)."""
    try:
        head = git("rev-parse", "--short", "HEAD")
        dirty = git("--no-optional-locks", "status", "--porcelain", "--", "jaxmanip", "configs")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return (head or "unknown") + ("+dirty" if dirty else "")


def git(*args: str, strip: bool = True) -> str:
    """A read-only git command in the repository; its stdout (stripped unless ``strip`` is
    False)."""
    out = subprocess.run(
        ["git", "-C", str(ROOT), *args], check=True, capture_output=True, text=True
    ).stdout
    return out.strip() if strip else out


def maxrss_mib() -> float:
    """Peak resident set size of this process so far [MiB] (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def machine_line(m: dict, mode: str) -> str:
    """One line naming the run's mode, machine, date, commit and load."""
    load, after = m.get("load_before"), m.get("load_after")
    # Other work: cores busy in a sample just before the run (older results: the 1-minute
    # load average before, which also remembers a benchmark that ran just before this one).
    busy = m.get("busy_before")
    half = 0.5 * (m.get("cores") or 1)
    loaded = busy > half if busy is not None else bool(load and load[0] > half)
    note = " **Taken under load** (other work was running on the same cores when it started)."
    note = note if loaded else ""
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
    """Write ``out`` as the record ``<name>.json``, print its markdown (``render(out)``) and, if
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


def fmt_time(s: float | None) -> str:
    """Seconds in a readable unit."""
    if s is None or s != s:
        return "-"
    if s >= 1:
        return f"{s:.2f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.2f} ms"
    return f"{s * 1e6:.1f} us"


def ratio(a: float, b: float, spec: str = ".2f") -> str:
    """``a / b`` as ``"1.23x"`` (``"-"`` where b is 0 or either is missing)."""
    if a is None or b is None or not b:
        return "-"
    return f"{a / b:{spec}}x"


# ------------------------------------------------------------------ timing


class Compiled(NamedTuple):
    """A program lowered and compiled ahead of time, with the two times apart [s]."""

    executable: Any
    lowered: Any
    lower_s: float
    compile_s: float

    @property
    def total_s(self) -> float:
        return self.lower_s + self.compile_s


def compile_timed(fn, *args) -> Compiled:
    """``fn.lower(*args).compile()`` (``fn`` jitted), lowering and compile timed apart."""
    t0 = time.perf_counter()
    lowered = fn.lower(*args)
    t1 = time.perf_counter()
    executable = lowered.compile()
    return Compiled(executable, lowered, t1 - t0, time.perf_counter() - t1)


def _block(x):
    jax = sys.modules.get("jax")
    return jax.block_until_ready(x) if jax is not None else x


def timeit(fn, reps: int, warmup: int = 1, budget_s: float | None = None) -> dict:
    """Call ``fn()`` ``warmup`` times, then up to ``reps`` times (stopping early after
    ``budget_s`` seconds, at least once); wall-clock seconds per call: median, min, all."""
    for _ in range(warmup):
        _block(fn())
    times = []
    start = time.perf_counter()
    for _ in range(reps):
        t0 = time.perf_counter()
        _block(fn())
        times.append(time.perf_counter() - t0)
        if budget_s is not None and time.perf_counter() - start > budget_s:
            break
    return dict(median=statistics.median(times), min=min(times), reps=len(times), all=times)


def interleaved(calls: dict, reps: int, warmup: int = 1, budget_s: float | None = None) -> dict:
    """Every call of ``calls`` ({name: fn}) ``warmup`` times, then once per round for ``reps``
    rounds (or until ``budget_s`` seconds, one round at least), so that load from elsewhere and
    the CPU's clock hit them alike. Per name: least, median, rounds, all times [s]."""
    for _ in range(warmup):
        for fn in calls.values():
            _block(fn())
    times: dict = {k: [] for k in calls}
    start = time.perf_counter()
    for _ in range(reps):
        for k, fn in calls.items():
            t0 = time.perf_counter()
            _block(fn())
            times[k].append(time.perf_counter() - t0)
        if budget_s is not None and time.perf_counter() - start > budget_s:
            break
    return {
        k: dict(min=min(v), median=statistics.median(v), reps=len(v), all=v)
        for k, v in times.items()
    }


def memory(compiled) -> dict:
    """A compiled program's ``memory_analysis()`` in bytes (``error`` where not reported)."""
    try:
        ma = compiled.memory_analysis()
    except Exception as e:  # noqa: BLE001 - not every backend reports it
        return dict(error=repr(e))
    if ma is None:
        return dict(error="None")
    keys = ("argument", "output", "temp", "alias", "generated_code")
    return {f"{k}_size_in_bytes": int(getattr(ma, f"{k}_size_in_bytes", -1)) for k in keys}


# ------------------------------------------------------------------ configs and inputs


def with_subgoal_angle(cfg, deg: float):
    """``cfg`` with the planner's subgoal rotations sampled within +-``deg`` (the benches'
    ``--angle``); any config dataclass with a ``planner`` field, a baseline revision's too."""
    import dataclasses

    return dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, angle_range_deg=deg))


def paper_config():
    """The paper's config with the paper's search (``--search paper``): what the benches
    measured before the shipped configs left the search out (every record of RESULTS.md made
    before issue 36 was made with it)."""
    from jaxmanip import load_config
    from jaxmanip.config import with_search

    return with_search(load_config(), "paper")


def paper_task(quick: bool):
    """(config, label) of the planner benches: the paper's config, or with ``quick`` the tests'
    quick task (tests/_planner_cases.py: rotations within +-45 deg, 150 candidates at most)."""
    import dataclasses

    base = paper_config()
    if quick:
        cfg = dataclasses.replace(
            base,
            planner=dataclasses.replace(base.planner, angle_range_deg=45.0, max_iterations=150),
        )
        return cfg, "paper task, rotations sampled within +-45 deg, max 150 candidates"
    return base, "paper task, configs/yashima2004.toml (+-180 deg sampling)"


def bench_edges(cfg, model, E: int, seed: int = 0):
    """REACHABLE's bench edges, E of them from X_init (with the initial grasp): the first to
    X_goal, the others to subgoals drawn as the planner draws them (``geometry.sample_subgoal``
    within ``cfg.planner.angle_range_deg``). An ``Edge`` with leading axis E."""
    import math

    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxmanip import Edge, goal_pose, initial_grasp, initial_pose
    from jaxmanip.kernels import geometry

    grasp = initial_grasp(cfg, model)
    x0, R0 = (np.asarray(a) for a in initial_pose(cfg))
    xg, Rg = (np.asarray(a) for a in goal_pose(cfg))
    mid, radius = 0.5 * (x0 + xg), cfg.planner.w_r * float(np.linalg.norm(x0 - xg))
    angle = math.radians(cfg.planner.angle_range_deg)
    pB, RB = [xg], [Rg]
    for i in range(1, E):
        key = jax.random.fold_in(jax.random.PRNGKey(seed), i)
        p, R = geometry.sample_subgoal(key, jnp.asarray(mid), radius, jnp.asarray(R0), angle)
        pB.append(np.asarray(p))
        RB.append(np.asarray(R))
    rep = lambda a: jnp.asarray(np.broadcast_to(a, (E, *np.shape(a))).copy())  # noqa: E731
    return Edge(
        p_A=rep(x0),
        R_A=rep(R0),
        p_B=jnp.asarray(np.stack(pB)),
        R_B=jnp.asarray(np.stack(RB)),
        q_A=rep(np.asarray(grasp.q)),
        dT=rep(np.float64(cfg.trajectory.dT)),
    )


def edges_slice(edges, start: int, stop: int | None = None):
    """Edges ``start:stop`` of a batch (``edges_slice(e, i)`` alone: edge i, no leading axis)."""
    import jax

    if stop is None:
        return jax.tree.map(lambda a: a[start], edges)
    return jax.tree.map(lambda a: a[start:stop], edges)


def force_instances(cfg, model, E: int, seed: int = 20261213, infeasible_every: int = 4):
    """E x N x T random force problems in (edge, mode, step) order (``jaxmanip.testing``, the
    tests' generator): three contacts on the config's ellipsoid, each mode slot with that mode's
    sliding pattern, every ``infeasible_every``-th made infeasible (the four recipes in turn)."""
    import numpy as np

    from jaxmanip import params_from_config
    from jaxmanip.testing import force_instance, make_infeasible

    modes = np.array(params_from_config(cfg, model).modes, dtype=bool)
    radii, mu = tuple(cfg.object.radii), float(cfg.contact.friction)
    rng = np.random.default_rng(seed)
    out = []
    for k in range(E * len(modes) * cfg.trajectory.steps):
        mode = modes[(k // cfg.trajectory.steps) % len(modes)]
        inst = force_instance(rng, radii, mu, mode, block=True)
        if k % infeasible_every == infeasible_every - 1:
            inst = make_infeasible(rng, inst, (k // infeasible_every) % 4)
        out.append(inst)
    return out


class Revision(NamedTuple):
    """jaxmanip as of a git revision, imported as the package ``jaxmanip_base``: its config
    module, its local planner module (``reachable``, ``Edge``, ``make_edges``), its
    ``params_from_config``'s module, and its paper config."""

    config: Any
    local_planner: Any
    params: Any
    cfg: Any


# the local planner's module and its config adapters, newest layout first
_PLANNER_MODULES = ("planning.local_planner", "local_planner", "reachable")
_PARAMS_MODULES = ("planning.params", "params")
_ABSOLUTE = re.compile(r"\b(from|import)\s+jaxmanip\b")


def revision_package(rev: str, where: Path) -> Revision:
    """Copy jaxmanip/ and configs/ of ``rev`` under ``where`` (``git show``, nothing checked
    out) as the package ``jaxmanip_base``, absolute ``jaxmanip`` imports renamed, and import
    it. Any layout: the flat package of old revisions or the kernels/ planning/ folders."""
    pkg = where / "jaxmanip_base"
    pkg.mkdir(parents=True)
    for f in git("ls-tree", "-r", "--name-only", rev, "jaxmanip", "configs").split():
        text = git("show", f"{rev}:{f}", strip=False)
        if f.startswith("jaxmanip/"):
            dest = pkg / Path(f).relative_to("jaxmanip")
            if f.endswith(".py"):  # "jaxmanip." too: import_module("jaxmanip.sim") and the like
                text = _ABSOLUTE.sub(
                    r"\1 jaxmanip_base", text.replace("jaxmanip.", "jaxmanip_base.")
                )
        else:
            dest = where / f
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(text)
    sys.path.insert(0, str(where))

    def module(names):
        found = [n for n in names if (pkg / (n.replace(".", "/") + ".py")).exists()]
        return importlib.import_module(f"jaxmanip_base.{found[0]}") if found else None

    config, planner = module(["config"]), module(_PLANNER_MODULES)
    params = module(_PARAMS_MODULES) or planner  # in the planner's module once
    cfg = config.load_config(str(where / "configs" / "yashima2004.toml"))
    return Revision(config, planner, params, cfg)


# ------------------------------------------------------------------ worker pools


def serve(tasks, results, handle) -> None:
    """A pool worker's loop: ``handle(item, say)`` for each item of ``tasks`` until None, its
    record sent as ("result", record); ``say(kind, value)`` sends anything else (a worker
    that compiled says ("compiled", seconds))."""
    say = lambda kind, value: results.put((kind, value))  # noqa: E731
    while (item := tasks.get()) is not None:
        results.put(("result", handle(item, say)))
    results.put(("finished", None))


def run_pool(worker, worker_args: tuple, todo: list, workers: int, out: Path, on_record) -> float:
    """``todo`` planned by ``workers`` spawned processes running ``worker(tasks, results,
    *worker_args)`` (a loop of :func:`serve`); each record appended to ``out`` as it comes and
    handed to ``on_record(n, record, elapsed_s)``. The workers are stopped on any exit (a
    SIGTERM handler that exits runs this too). Returns the wall time [s]."""
    import multiprocessing as mp

    t0 = time.perf_counter()
    if not todo:
        return 0.0
    workers = max(1, min(workers, len(todo)))
    ctx = mp.get_context("spawn")
    tasks, results = ctx.Queue(), ctx.Queue()
    for it in [*todo] + [None] * workers:
        tasks.put(it)
    procs = [
        ctx.Process(target=worker, args=(tasks, results, *worker_args), daemon=True)
        for _ in range(workers)
    ]
    for p in procs:
        p.start()
    finished, n = 0, 0
    try:
        while finished < workers:
            kind, val = results.get()
            if kind == "result":
                n += 1
                append_jsonl(out, val)
                on_record(n, val, time.perf_counter() - t0)
            elif kind == "finished":
                finished += 1
            elif kind == "compiled":
                print(f"a worker compiled a planner in {val:.1f} s", flush=True)
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join(timeout=10)
    return time.perf_counter() - t0


def planner_for(planners: dict, cfg, model, say):
    """The compiled planner of ``cfg``'s shape key from ``planners`` (one compiled and said on
    first use, batch 1), moved to ``cfg``'s task."""
    from jaxmanip import make_planner
    from jaxmanip.config import shape_key

    key = shape_key(cfg)
    if key not in planners:
        planners[key] = make_planner(cfg, model, batch=1)
        say("compiled", planners[key].compile_s)
    planners[key].set_task(cfg)
    return planners[key]
