"""Where one REACHABLE call spends its time, kernel by kernel (issue 24).

    python bench/bench_profile.py --quick   # E = 1
    python bench/bench_profile.py           # E = 1, 64

One compiled ``reachable()`` call (``_harness.bench_edges``, bench_reachable's edges, subgoals within
``--angle`` deg as bench_reachable's, default 45), warmed up, timed,
then run once under ``jax.profiler.trace(..., create_perfetto_trace=True)``. From the trace's
events, each kernel's own time (its duration less that of the events inside it, per thread),
summed by kernel (an instruction of the optimized HLO) and mapped to its ``op_name`` (the jax
call path that made it). By part: the first of these names in the op_name decides (in this
order): ``solve_forces_batch)/vmap`` the force solve's setup and answer (vmapped, batch-major),
``solve_forces_batch`` its ADMM loop, ``inverse_dynamics`` / ``object_wrench`` the solve's
inputs, ``hand_jacobian`` / ``forward_kinematics`` / ``contact_state`` / ``grasp_map`` /
``plate_coordinate_rates`` / ``edge_trajectory`` the kinematics (velocity field and checks),
then the chunk's stage the kernel is in (the named scopes ``integrate``, ``geometric_checks``,
``force_problems``, ``verdicts``, ``window``, ``advance``, ``gather`` of
:func:`jaxmanip.planning.local_planner.chunk_verdicts`), the rest "other", with kernels that carry no
op_name (copies, the runtime's own events) apart.

The profiler adds a cost per kernel (at E = 1 it triples the call); compare the parts' shares,
not their sum with the call's time.
"""

from __future__ import annotations

import collections
import gzip
import json
import re
import tempfile
import time
from pathlib import Path

import _harness as H

jax = H.setup_jax()

from jaxmanip import load_model, params_from_config, reachable  # noqa: E402

PARTS = (
    ("solve_forces_batch)/vmap", "force solve: setup and answer (vmapped)"),
    ("solve_forces_batch", "force solve: ADMM loop (batch-minor)"),
    ("inverse_dynamics", "solve inputs: inverse dynamics"),
    ("object_wrench", "solve inputs: object wrench"),
    ("hand_jacobian", "kinematics: hand Jacobian"),
    ("forward_kinematics", "kinematics: forward kinematics"),
    ("contact_state", "kinematics: contacts"),
    ("grasp_map", "kinematics: grasp map"),
    ("plate_coordinate_rates", "kinematics: plate-coordinate rates"),
    ("edge_trajectory", "kinematics: object trajectory"),
    # the chunk's stages (jax.named_scope in local_planner.chunk_verdicts / grouped_chunk), what
    # the kinematics and the solve above leave of each
    ("/integrate/", "velocity field: batch-minor algebra, midpoint steps"),
    ("/geometric_checks/", "geometric checks: batch-minor algebra, plate distances"),
    ("/force_problems/", "force problems: the rest (vmapped)"),
    ("/verdicts/", "step verdicts (vmapped)"),
    ("/window/", "window: qdd, the steps' batch"),
    ("/advance/", "advance: state, buffers, scatter"),
    ("/gather/", "gather: a group's instances"),
)
_RUNTIME = ("ThunkExecutor", "block_until_ready", "stop_trace", "start_trace", "$")
_INSTR = re.compile(r"^\s*(?:ROOT )?%?([\w.\-]+) = [^\n]*?op_name=\"([^\"]*)\"", re.M)


def op_names(hlo: str) -> dict[str, str]:
    """Instruction name -> op_name, from an optimized HLO module's text."""
    return {m.group(1): m.group(2) for m in _INSTR.finditer(hlo)}


def self_times(events: list[dict]) -> tuple[collections.Counter, collections.Counter]:
    """Per event name: its own time in us (duration less the events nested in it on the same
    thread) and its count, from a trace's complete ("X") events."""
    by_thread = collections.defaultdict(list)
    for e in events:
        if e.get("ph") == "X":
            by_thread[(e["pid"], e["tid"])].append(e)
    own: collections.Counter = collections.Counter()
    count: collections.Counter = collections.Counter()
    for evs in by_thread.values():
        evs.sort(key=lambda e: (e["ts"], -e["dur"]))
        stack: list[dict] = []
        for e in evs:
            while stack and stack[-1]["ts"] + stack[-1]["dur"] <= e["ts"]:
                stack.pop()
            if stack:
                own[stack[-1]["name"]] -= e["dur"]
            own[e["name"]] += e["dur"]
            count[e["name"]] += 1
            stack.append(e)
    return own, count


def part_of(name: str, op_name: str | None) -> str:
    """The part (PARTS' label, "other", "no op_name" or "runtime") of a kernel."""
    if op_name is None:
        return "runtime" if any(r in name for r in _RUNTIME) else "no op_name (copies, ends)"
    for key, label in PARTS:
        if key in op_name:
            return label
    return "other (outside the stages: the chunk loop, the answer)"


def profile(model, params, edges, top: int) -> dict:
    """One E: the call's time, the parts' own times and the top kernels."""
    comp = H.compile_timed(reachable, model, params, edges).executable
    names = op_names(comp.as_text())
    for _ in range(3):
        jax.block_until_ready(comp(model, params, edges))
    t0 = time.perf_counter()
    jax.block_until_ready(comp(model, params, edges))
    call_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d, create_perfetto_trace=True):
            jax.block_until_ready(comp(model, params, edges))
        trace = next(Path(d).rglob("*.trace.json.gz"))
        events = json.load(gzip.open(trace))["traceEvents"]
    own, count = self_times(events)
    parts: collections.Counter = collections.Counter()
    for n, t in own.items():
        parts[part_of(n, names.get(n))] += t
    parts.pop("runtime", None)
    total = sum(parts.values())
    kernels = [
        dict(name=n, us=t, count=count[n], op_name=names[n])
        for n, t in own.most_common()
        if n in names
    ][:top]
    return dict(
        E=int(edges.q_A.shape[0]), call_s=call_s, profiled_us=total,
        parts=[dict(part=k, us=v, share=v / total) for k, v in parts.most_common()],
        kernels=kernels,
    )  # fmt: skip


def main(argv=None):
    ap = H.arguments(__doc__, quick="E = 1 only")
    ap.add_argument("--sizes", default=None, help="comma-separated E (default 1,64)")
    ap.add_argument("--top", type=int, default=12, help="kernels listed per E")
    ap.add_argument(
        "--angle",
        type=float,
        default=45.0,
        help="subgoal rotations within +-deg (bench_reachable's)",
    )
    args = H.parse(ap, argv, render)
    mode = "quick" if args.quick else "full"
    sizes = (
        [int(e) for e in args.sizes.split(",")] if args.sizes else ([1] if args.quick else [1, 64])
    )
    info = H.machine("float64")
    print(H.machine_line(info, mode), flush=True)
    cfg = H.paper_config()
    cfg = H.with_subgoal_angle(cfg, args.angle)
    model = load_model(cfg)
    params = params_from_config(cfg, model)
    edges_all = H.bench_edges(cfg, model, max(sizes))
    rows = []
    for E in sizes:
        edges = H.edges_slice(edges_all, 0, E)
        row = profile(model, params, edges, args.top)
        rows.append(row)
        print(f"E={E}: call {row['call_s'] * 1e3:.1f} ms; " + ", ".join(
            f"{p['part']} {100 * p['share']:.0f} %" for p in row["parts"][:5]), flush=True)  # fmt: skip
    H.finish(info)
    out = dict(mode=mode, machine=info, angle_deg=args.angle, rows=rows)
    H.publish("bench_profile", out, render, write_md=not args.no_md)
    return out


def render(o) -> str:
    lines = [
        "### One REACHABLE call, kernel by kernel (`bench/bench_profile.py`, issue 24)",
        "",
        H.machine_line(o["machine"], o["mode"]),
        f"Edges as bench_reachable's (subgoals within +-{o.get('angle_deg', 180):g} deg). "
        "Kernels' own times in one profiled call (`jax.profiler`), by part (the op_name's first "
        "match, see the script); the profiler's cost per kernel inflates small calls.",
        "",
    ]
    for r in o["rows"]:
        lines += [
            f"E = {r['E']}: the call {r['call_s'] * 1e3:.1f} ms unprofiled, "
            f"{r['profiled_us'] / 1e3:.1f} ms of kernels profiled.",
            "",
        ]
        parts = [
            [p["part"], f"{p['us'] / 1e3:.2f} ms", f"{100 * p['share']:.1f} %"] for p in r["parts"]
        ]
        lines += [H.md_table(["part", "own time", "share"], parts), ""]
        top = [
            [k["name"], k["count"], f"{k['us'] / 1e3:.2f} ms", f"{k['us'] / k['count']:.1f} us",
             "/".join(k["op_name"].split("/")[-3:])]
            for k in r["kernels"]
        ]  # fmt: skip
        lines += [
            H.md_table(["kernel", "runs", "own time", "per run", "op_name (last 3)"], top),
            "",
        ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
