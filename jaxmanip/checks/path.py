"""The path's checks: counts against the meta, continuity at the subgoals, regrasp edges (one
finger lifted, docs/design.md "Lifted fingers"), start and goal. Host-side."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..kernels.contact import LIFTED, ROLLING, mode_name
from ..planning.path import switches
from ..planning.poses import goal_pose, initial_pose
from .common import TOL, Check, result
from .samples import PlanSamples


def check_counts(s: PlanSamples) -> Check:
    """The meta's edges, mode sequence and switches are the plan's."""
    meta = s.meta
    names = [mode_name(mm) for mm in s.mode]
    n_switches = switches(names)
    ok = meta.edges == len(names) and meta.mode_sequence == names and meta.switches == n_switches
    return result(
        "counts",
        ok,
        f"{len(names)} edges, modes {' -> '.join(names)}, {n_switches} switches "
        f"(meta: {meta.edges}, {meta.mode_sequence}, {meta.switches})",
    )


def check_continuity(s: PlanSamples) -> Check:
    """Continuity at the subgoals (the nodes, the pose, the joints and the contacts) and the hand
    at rest at both ends of every edge."""
    E, x, R, tol = s.n_edges, s.x, s.R, TOL["continuity"]
    nodes = s.plan.nodes
    bad = []
    for e in range(E):
        idx = _samples(s, e)
        if not np.allclose(x[idx[0]], nodes.pos[e], atol=tol) or not np.allclose(
            R[idx[0]], nodes.rot[e], atol=tol
        ):
            bad.append(f"edge {e} does not start at node {e}")
        if e == E - 1 and (
            not np.allclose(x[idx[-1]], nodes.pos[E], atol=tol)
            or not np.allclose(R[idx[-1]], nodes.rot[E], atol=tol)
        ):
            bad.append("the last edge does not end at the goal")
        if e > 0:
            prev = _samples(s, e - 1)[-1]
            for k_, arr in (("q", s.q), ("object_pos", x), ("object_rot", R)):
                if not np.allclose(arr[prev], arr[idx[0]], atol=tol):
                    bad.append(f"{k_} jumps between edges {e - 1} and {e}")
            bad += _contact_jumps(s, prev, idx[0], f"edges {e - 1} and {e}")
        if np.max(np.abs(s.qd[idx[[0, -1]]])) > TOL["rest"]:
            bad.append(f"hand not at rest at the ends of edge {e}")
    return result(
        "continuity",
        not bad,
        "; ".join(bad)
        or f"{E} edges join at their subgoals (pose, joints, contacts), hand at rest there",
    )


def _samples(s: PlanSamples, e: int) -> np.ndarray:
    """The sample indices of edge e, in order."""
    rows = s.plan.edges.samples(e)
    return np.arange(rows.start, rows.stop)


def _contact_jumps(s: PlanSamples, k0: int, k1: int, where: str) -> list[str]:
    """The contacts (the plan's points and normals, a touchdown included) that differ between
    samples k0 and k1 by more than ``TOL["continuity"]``, NaN counting as a jump."""
    bad = []
    for key in ("contact_point", "contact_normal"):
        a, b = getattr(s.plan.samples, key)[k0], getattr(s.plan.samples, key)[k1]
        jumps = np.nonzero(~np.all(np.isclose(a, b, rtol=0.0, atol=TOL["continuity"]), -1))[0]
        if len(jumps):
            bad.append(f"{key} of finger(s) {jumps.tolist()} jumps between {where}")
    return bad


def check_regrasp_edges(s: PlanSamples) -> Check:
    """Every edge that lifts a finger lifts exactly one, the others rolling, with the object at
    rest; the lifted finger at rest at both ends, in contact there and at no sample between
    (NaN contact point and normal)."""
    edges = [e for e in range(s.n_edges) if np.any(s.mode[e] == LIFTED)]
    if not edges:
        return result("regrasp edges", True, "no regrasp edges")
    bad = [m for e in edges for m in _regrasp_problems(s, e)]
    which = ", ".join(
        f"edge {e} {mode_name(s.mode[e])} lifts finger {int(np.argmax(s.mode[e] == LIFTED))}"
        for e in edges
    )
    return result(
        "regrasp edges",
        not bad,
        "; ".join(bad)
        or f"{len(edges)} of {s.n_edges} edges ({which}): the others rolling, the object at rest (within "
        f"{TOL['object_rest']:g} m and rotation entries), the lifted finger at rest at both ends "
        f"(|qd| <= {TOL['rest']:g} rad/s) and off the object between (contact NaN)",
    )


def _regrasp_problems(s: PlanSamples, e: int) -> list[str]:
    """What regrasp edge e breaks of :func:`check_regrasp_edges` (one message each)."""
    idx = _samples(s, e)
    mode = s.mode[e]
    lifted = np.nonzero(mode == LIFTED)[0]
    bad = []
    if len(lifted) != 1:
        bad.append(f"edge {e} lifts fingers {lifted.tolist()}: a regrasp edge lifts one")
    if np.any(mode[mode != LIFTED] != ROLLING):
        bad.append(f"edge {e} ({mode_name(mode)}): the fingers it does not lift must roll")
    dx = np.abs(s.x[idx] - s.x[idx[0]]).max(1)
    dR = np.abs(s.R[idx] - s.R[idx[0]]).max((1, 2))
    moved = np.maximum(dx, dR)  # (samples of the edge,), NaN where a pose is not finite
    if not np.max(moved) <= TOL["object_rest"]:
        k = int(np.argmax(np.where(np.isnan(moved), np.inf, moved)))
        bad.append(
            f"edge {e}: the object moves during the regrasp (at sample {int(idx[k])} by "
            f"{dx[k]:.1e} m, rotation entries by {dR[k]:.1e}; at rest within "
            f"{TOL['object_rest']:g})"
        )
    for i in lifted:
        bad += _lifted_finger_problems(s, e, idx, int(i))
    return bad


def _lifted_finger_problems(s: PlanSamples, e: int, idx, i: int) -> list[str]:
    """What finger i, lifted on edge e (samples idx), breaks: rest and a contact at both
    ends, no contact (NaN) between."""
    joints = list(s.model.finger_joints[i])
    c, n = s.plan.samples.contact_point, s.plan.samples.contact_normal
    bad = []
    for end, k in (("first", int(idx[0])), ("last", int(idx[-1]))):
        v = float(np.max(np.abs(s.qd[k, joints])))
        if not v <= TOL["rest"]:
            bad.append(
                f"edge {e}: lifted finger {i} not at rest at its {end} sample {k} "
                f"(max |qd| of its joints {v:.1e} rad/s > {TOL['rest']:g})"
            )
        if not (np.all(np.isfinite(c[k, i])) and np.all(np.isfinite(n[k, i]))):
            bad.append(f"edge {e}: lifted finger {i} has no contact at its {end} sample {k}")
    inner = idx[1:-1]
    for key, a in (("contact_point", c), ("contact_normal", n)):
        set_ = inner[~np.all(np.isnan(a[inner, i]), -1)]
        if len(set_):
            bad.append(
                f"edge {e}: lifted finger {i}'s {key} is not NaN at {len(set_)} samples "
                f"between the ends (first {int(set_[0])})"
            )
    return bad


def check_start_and_goal(s: PlanSamples) -> Check:
    """The path's first node is the config's X_init and its last X_goal, or a pose inside
    ``planner.goal_tolerance`` of it (mm and deg, both). X_goal from the config's goal keys
    (:func:`jaxmanip.planning.poses.goal_pose`), relative to ``task.init_position`` or, where
    the config leaves that to the grasp solve, to the plan's first node."""
    cfg, tol, nodes = s.cfg, TOL["continuity"], s.plan.nodes
    if cfg.task.init_position is None:
        init = tuple(float(v) for v in nodes.pos[0])
        cfg = dataclasses.replace(cfg, task=dataclasses.replace(cfg.task, init_position=init))
    x0, R0 = (np.asarray(a) for a in initial_pose(cfg))
    xg, Rg = (np.asarray(a) for a in goal_pose(cfg))
    bad = []
    if not (np.allclose(nodes.pos[0], x0, atol=tol) and np.allclose(nodes.rot[0], R0, atol=tol)):
        bad.append("the path does not start at X_init")
    d = float(np.linalg.norm(nodes.pos[-1] - xg))
    cos = np.clip((np.trace(Rg.T @ nodes.rot[-1]) - 1.0) / 2.0, -1.0, 1.0)
    ang = float(np.degrees(np.arccos(cos)))
    mm, deg = cfg.planner.goal_tolerance
    exact = np.allclose(nodes.pos[-1], xg, atol=tol) and np.allclose(nodes.rot[-1], Rg, atol=tol)
    region = (mm > 0 or deg > 0) and d <= 1e-3 * mm and ang <= deg
    if not (exact or region):
        bad.append(
            f"the path ends {1e3 * d:.3g} mm, {ang:.3g} deg from X_goal "
            f"(planner.goal_tolerance {mm:g} mm, {deg:g} deg)"
        )
    where = "X_goal" if exact else f"{1e3 * d:.2f} mm, {ang:.2f} deg from X_goal"
    return result("start and goal", not bad, "; ".join(bad) or f"from X_init to {where}")
