"""Table II of the paper, and ours beside it (host-side text)."""

from __future__ import annotations

import math
import statistics

# Yashima (2004), Table II: examples A-D and their average.
PAPER_TABLE_II = {
    "A": dict(time_min=201, candidates=208, subgoals=33, ratio=6.3, switches=3),
    "B": dict(time_min=250, candidates=303, subgoals=31, ratio=9.8, switches=4),
    "C": dict(time_min=81, candidates=113, subgoals=18, ratio=6.3, switches=2),
    "D": dict(time_min=85, candidates=90, subgoals=16, ratio=5.6, switches=3),
    "Ave.": dict(time_min=154, candidates=179, subgoals=25, ratio=7.3, switches=3),
}

NOTE = (
    "switches = mode changes between consecutive edges; the paper's 'Switching' appears to count every "
    "edge boundary of the path (its example B, RRR->RRR->RSR->RRR->RRS, is called four switchings), "
    "which compares with our edges - 1."
)


def _fmt(v, spec):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


def _replay_cell(c: dict) -> str:
    r = c.get("replay")
    if not r:
        return f"{'-':>16}"
    if r["dropped"]:
        return f"{'drop':>16}"
    cell = f"{'ok' if r['within'] else 'out'} {r['pos_err_final'] * 1e3:.2f}mm/{r['rot_err_final_deg']:.2f}d"
    return f"{cell:>16}"


def row(c: dict, replay: bool = False) -> str:
    ratio = c.get("ratio")
    return (
        f"{str(c['seed']):>6} {('yes' if c['success'] else 'no'):>7} {_fmt(c['time_s'], '9.2f')} "
        f"{c['candidates']:>7} {c['subgoals']:>5} {_fmt(ratio, '7.2f')} {c['switches']:>8} {c['edges']:>5}  "
        + (_replay_cell(c) + "  " if replay else "")
        + f"{' -> '.join(c['mode_sequence']) or '-'}"
    )


HEADER = f"{'seed':>6} {'success':>7} {'time [s]':>9} {'X_rand':>7} {'X_i':>5} {'ratio':>7} {'switches':>8} {'edges':>5}  modes"


def table(counts: list[dict], paper: bool = True) -> str:
    """The sweep's table; a replay column (``jaxmanip sweep --replay``: within tolerance or not,
    final position / orientation error) when any record carries a replay."""
    replay = any("replay" in c for c in counts)
    head = HEADER.replace("  modes", f"  {'replay':>16}  modes") if replay else HEADER
    lines = [head] + [row(c, replay) for c in counts]
    ok = [c for c in counts if c["success"]]
    if counts:
        mean = lambda k: sum(c[k] for c in ok) / len(ok) if ok else float("nan")  # noqa: E731
        ratios = [c["ratio"] for c in ok if c.get("ratio") is not None]
        lines.append(
            f"{'ave.':>6} {len(ok):>3}/{len(counts):<3} {_fmt(mean('time_s'), '9.2f')} {_fmt(mean('candidates'), '7.1f')} "
            f"{_fmt(mean('subgoals'), '5.1f')} {_fmt(sum(ratios) / len(ratios) if ratios else None, '7.2f')} "
            f"{_fmt(mean('switches'), '8.1f')} {_fmt(mean('edges'), '5.1f')}  (averages over successful seeds)"
        )
    if replay:
        reps = [c["replay"] for c in counts if c.get("replay")]
        if reps:
            errs = sorted(r["pos_err_final"] for r in reps if not r["dropped"])
            rots = sorted(r["rot_err_final_deg"] for r in reps if not r["dropped"])
            lines.append(
                f"replay: {sum(r['within'] for r in reps)}/{len(reps)} plans within tolerance"
                + (
                    f", median final error {statistics.median(errs) * 1e3:.3f} mm / {statistics.median(rots):.3f} deg"
                    if errs
                    else ""
                )
                + f", {sum(r['dropped'] for r in reps)} dropped"
            )
    if paper:
        lines.append("")
        lines.append("paper, Table II (MATLAB, Pentium IV 1.4 GHz):")
        lines.append(
            f"{'ex.':>6} {'time [min]':>10} {'X_rand':>7} {'X_i':>5} {'ratio':>7} {'Switching':>9}"
        )
        for k, v in PAPER_TABLE_II.items():
            lines.append(
                f"{k:>6} {v['time_min']:>10} {v['candidates']:>7} {v['subgoals']:>5} {v['ratio']:>7.1f} {v['switches']:>9}"
            )
        lines.append(NOTE)
    return "\n".join(lines)


def format_path_search(a: dict) -> str:
    """The object-path search's account (``PlanResult.path_search``) as text: the waypoints
    reached (of n, with the angle of each), how many no static grasp holds, the relocations
    tried and, on failure, the waypoint where the frontier died and the checks that stopped
    its edges, and what the tree after it did (``planner.path_fallback``)."""
    n = a["waypoints"]
    unheld = [k for k, h in enumerate(a["held"]) if not h]
    lines = [
        f"object path: {n} waypoints ("
        + ", ".join(f"{x:.0f}" for x in a["angle_deg"][1:])
        + f" deg); the frontier reached {a['reached']:.2f} of {n}; "
        f"{a['relocations_tried']} relocations tried"
    ]
    if unheld:
        lines.append(
            f"  no static grasp found at waypoints {unheld} (kept: the hand may pass them)"
        )
    if "died_before" in a:
        b = a["died_before"]
        why = ", ".join(f"{k} {v}" for k, v in sorted(b["reasons"].items(), key=lambda kv: -kv[1]))
        lines.append(
            f"  the frontier died before waypoint {b['waypoint']} ({b['angle_deg']:.1f} deg): "
            f"its edges from the furthest states ended at {why or 'no edge'}"
        )
    if "tree_after" in a:
        t = a["tree_after"]
        lines.append(
            f"  then the tree from its nodes: {t['candidates']} candidates, "
            + ("planned" if t["success"] else f"no plan ({t['stop']})")
        )
    return "\n".join(lines)


def format_diagnosis(d: dict, cfg) -> str:
    """Why a run found no plan (:meth:`jaxmanip.planning.tree.PlanResult.diagnosis`), as text."""
    from ..planning.goal import format_goal
    from ..planning.tree import STOP_REASONS

    p = cfg.planner
    stop = {
        "max_iterations": f"planner.max_iterations = {p.max_iterations} candidates were tried",
        "capacity": f"the tree is full: planner.capacity = {p.capacity} nodes",
        "stalled": f"the tree came no closer to the goal over planner.stall_candidates = "
        f"{p.stall_candidates} candidates",
    }.get(d["stop"], STOP_REASONS.get(d["stop"], d["stop"]))
    c = d["closest"]
    lines = [
        f"no plan found: {stop}",
        f"closest node to the goal: node {c['node']}, rho {c['rho']:.4f} "
        f"({1e3 * c['distance_m']:.1f} mm, {c['angle_deg']:.1f} deg)",
    ]
    regions = [k for k, v in d.get("within", {}).items() if v]
    if regions:
        lines.append("goal regions the tree reached: " + ", ".join(regions))
    if "path_search" in d:  # the object-path search: where its frontier died
        lines.append(format_path_search(d["path_search"]))
    if "regrasps" in d:  # planner.gaiting
        g = d["regrasps"]
        lines.append(
            f"finger gaiting: {g['made']} of {g['tried']} regrasps tried were made "
            f"({g.get('feasible', g['made'])} feasible; one that raises no margin is not kept)"
        )
    for stage, modes in d["rejections"].items():
        total = max((sum(h.values()) for h in modes.values()), default=0)
        if not total:  # a stage this search has not (options off, or the other search's)
            continue
        lines.append(f"edges {stage} ({total}), per mode, by first failing check:")
        for m, h in modes.items():
            parts = sorted(h.items(), key=lambda kv: -kv[1])
            lines.append(f"  {m}: " + (", ".join(f"{k} {v}" for k, v in parts) or "-"))
    if "goal_grasp" in d:
        lines.append(format_goal(d["goal_grasp"], cfg))
    return "\n".join(lines)
