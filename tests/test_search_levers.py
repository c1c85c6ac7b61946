"""Partial extension (planner.partial_extension; slow: compiles a planner): a failed edge's
feasible prefix is tried as an edge of its own, from the same node to the pose at its last
passing sample, and becomes a subgoal when REACHABLE passes it; off, the search is the paper's.
"""

from __future__ import annotations

import numpy as np
import pytest
from _planner_cases import CFG, MODEL

from jaxmanip import Planner, check_plan, plan_arrays, read_plan, write_plan
from jaxmanip.kernels import geometry
from jaxmanip.planning.search_tree import EdgeKind
from jaxmanip.study.tasks import goal_task, random_goals, with_overrides

pytestmark = pytest.mark.slow

FRACTION = 0.3


@pytest.fixture(scope="module")
def planner():
    return Planner(CFG, MODEL, batch=1)


def _sample_poses(pA, RA, pB, RB):
    """The object's pose at every sample of the edge A -> B (eqs. 13-16): (T, 3), (T, 3, 3)."""
    T, dT = CFG.trajectory.steps, CFG.trajectory.dT
    t = geometry.edge_times(T, dT)
    X = geometry.edge_trajectory(pA, RA, pB, RB, t, dT)
    return np.asarray(X.pos), np.asarray(X.rot)


def _failed_edges(r):
    """Every failed edge of a run as (node, target pos, target rot, latest first failing
    step): the candidates and the edges to X_goal."""
    kinds = (EdgeKind.CANDIDATE, EdgeKind.GOAL)
    return [(c.near, c.pos, c.rot, int(c.first_fail.max())) for c in r.log
            if c.kind in kinds and not c.reachable]  # fmt: skip


def test_prefixes_lie_on_their_failed_edges(planner):
    """On a random goal the paper's search misses, every partial edge starts at a node of the
    tree and ends at the pose of the last passing sample (the latest first failing step less
    one, at least FRACTION of the way) of a failed edge from that node: the same straight line
    and geodesic, eqs. 13-16. Each one REACHABLE passed is a subgoal whose parent is its
    node; the rest of the search (candidates drawn) is the same sequence of draws."""
    goal = random_goals(2, 0)[1]  # 51 deg: the paper's search does not plan it
    over = {"planner.max_iterations": 40, "planner.angle_range_deg": 180.0}
    cfg = goal_task(with_overrides(CFG, {**over, "planner.partial_extension": FRACTION}), goal)
    planner.set_task(cfg)
    (r,) = planner.run([1], explain=False)
    T = CFG.trajectory.steps
    partial = r.tried(EdgeKind.PARTIAL)
    assert partial, "no failed edge left a prefix: the test exercises nothing"
    failed = _failed_edges(r)
    for c in partial:
        assert 0 <= c.near < len(r.nodes_pos)
        pA, RA = r.nodes_pos[c.near], r.nodes_rot[c.near]
        matches = []
        for node, pB, RB, s in failed:
            if node != c.near or s - 1 < FRACTION * (T - 1):
                continue
            pos, rot = _sample_poses(pA, RA, pB, RB)
            if np.allclose(pos[s - 1], c.pos, atol=1e-12) and np.allclose(
                rot[s - 1], c.rot, atol=1e-12
            ):
                matches.append(s)
        assert matches, f"partial edge from node {c.near} lies on no failed edge from it"
    # subgoals: the reachable candidates and the reachable partial edges, each at its pose
    reached = [c for c in partial if c.reachable]
    subgoals = sum(c.reachable for c in r.tried(EdgeKind.CANDIDATE))
    assert r.subgoals == subgoals + len(reached)
    for c in reached:
        k = int(np.flatnonzero(np.all(np.isclose(r.nodes_pos, c.pos, atol=0), axis=1))[0])
        assert r.parent[k] == c.near
        np.testing.assert_array_equal(r.nodes_rot[k], c.rot)
    # the candidates drawn are the paper search's draws (a prefix takes no draw)
    planner.set_task(goal_task(with_overrides(CFG, over), goal))
    (off,) = planner.run([1], explain=False)
    assert off.tried(EdgeKind.PARTIAL) == [] and off.candidates == 40
    for a, b in zip(r.drawn, off.drawn, strict=False):
        np.testing.assert_array_equal(a.pos, b.pos)  # X_rand (no steering)
    d = r.diagnosis()["rejections"]["partial"]
    assert all(sum(h.values()) == len(partial) for h in d.values())
    planner.set_task(CFG)


def test_plans_through_prefixes_pass_check(planner, tmp_path):
    """With partial extension on, plans of the paper task pass every check of `jaxmanip
    check`, and at least one of them runs through a subgoal a prefix made."""
    planner.set_task(with_overrides(CFG, {"planner.partial_extension": FRACTION}))
    through = 0
    for seed in range(4):
        (r,) = planner.run([seed], explain=False)
        if not r.success:
            continue
        prefixes = {tuple(c.pos) for c in r.tried(EdgeKind.PARTIAL) if c.reachable}
        through += sum(tuple(r.nodes_pos[k]) in prefixes for k in r.path_nodes)
        path = tmp_path / f"plan{seed}.npz"
        write_plan(path, plan_arrays(r, planner.cfg, MODEL))
        failed = [c.name for c in check_plan(read_plan(path)) if not c.ok]
        assert failed == [], (seed, failed)
    assert through > 0, "no plan went through a prefix: the test exercises nothing"
    planner.set_task(CFG)


def test_node_margins_at_their_bounds(planner):
    """node_margins: joints at mid-range give 1, one joint at a limit gives 0 (either side),
    and the contacts' plate margin is 1 - |u|/h, 1 - |v|/h of contact_state's plate
    coordinates, the least of them."""
    from jaxmanip.kernels.contact import contact_state
    from jaxmanip.planning.tree import node_margins

    params, q0, x0, R0 = planner.params, planner.grasp.q, planner.x0, planner.R0
    lo, hi = np.asarray(MODEL.lower), np.asarray(MODEL.upper)
    mid = 0.5 * (lo + hi)
    mq, _ = node_margins(MODEL, params, mid, x0, R0)
    assert abs(float(mq) - 1.0) < 1e-12
    for j in (0, len(q0) - 1):
        for limit in (lo, hi):
            q = mid.copy()
            q[j] = limit[j]
            assert abs(float(node_margins(MODEL, params, q, x0, R0)[0])) < 1e-12
    q = q0.copy()
    assert float(node_margins(MODEL, params, q, x0, R0)[0]) == pytest.approx(
        float(np.min(2 * np.minimum(q - lo, hi - q) / (hi - lo)))
    )
    uv = np.asarray(contact_state(MODEL, params.radii, q0, x0, R0).uv)
    half = np.asarray(MODEL.plate_size)[:, :2] / 2 - CFG.contact.plate_margin
    _, mp = node_margins(MODEL, params, q0, x0, R0)
    assert float(mp) == pytest.approx(float(np.clip(np.min(1 - np.abs(uv) / half), 0, 1)))


def test_margin_weight_selects_by_the_hand_state(planner):
    """planner.margin_weight: X_near of every candidate minimises rho + w (1 - margin) over
    the tree as it stood (nodes in order of insertion), and that is not always rho's argmin."""
    from jaxmanip.planning.tree import node_margins

    w = 0.02
    over = {"planner.margin_weight": w, "planner.max_iterations": 40}
    planner.set_task(with_overrides(CFG, over))
    (r,) = planner.run([0], explain=False)
    pen = np.array([
        w * (1 - min(float(v) for v in node_margins(MODEL, planner.params, r.nodes_q[k],
                                                    r.nodes_pos[k], r.nodes_rot[k])))
        for k in range(len(r.nodes_q))
    ])  # fmt: skip
    n, moved = 1, 0
    for c in r.drawn:
        rho = np.asarray(geometry.rho(r.nodes_pos[:n], r.nodes_rot[:n], c.pos, c.rot,
                                      CFG.planner.w_p, CFG.planner.w_phi))  # fmt: skip
        score = rho + pen[:n]
        assert score[c.near] <= score.min() + 1e-12
        moved += c.near != int(np.argmin(rho))
        n += bool(c.reachable and c.kind is EdgeKind.CANDIDATE)
    assert moved > 0, "the margins changed no X_near: the test shows nothing"
    planner.set_task(CFG)


def test_allowed_modes_mask_optimal_cm(planner):
    """reachable(..., allowed): all True gives the unmasked answer field for field; a mask
    without the chosen mode makes REACHABLE pick the cheapest feasible mode among the rest,
    the masked modes reported infeasible at cost inf with their checks' first_fail kept."""
    import jax.numpy as jnp

    from jaxmanip.planning.local_planner import Edge, Reason, reachable

    x0, R0, q0 = planner.x0, planner.R0, planner.grasp.q
    R1 = R0 @ np.asarray(geometry.so3_exp(jnp.array([0.0, 0.12, 0.05])))
    # two edges, each twice: a batch of E = 4, the one of tests/test_reachable.py and of
    # Refiner(batch=4) (the unmasked program loaded from the persistent compilation cache) and
    # of tests/test_tree.py's batch-4 planner (the masked one, which that planner then loads);
    # at E = 2 both were compilations of their own (~40 s each on 2 cores)
    E = 4
    edges = Edge(
        p_A=np.stack([x0, x0] * 2), R_A=np.stack([R0, R0] * 2), p_B=np.stack([x0 + 0.004, x0] * 2),
        R_B=np.stack([R1, R0] * 2), q_A=np.stack([q0, q0] * 2), dT=np.ones(E),
    )  # fmt: skip
    params = planner.params
    N = len(params.modes)
    free = reachable(MODEL, params, edges)
    ones = reachable(MODEL, params, edges, np.ones((E, N), bool))
    for name in free.__dataclass_fields__:
        np.testing.assert_array_equal(np.asarray(getattr(free, name)),
                                      np.asarray(getattr(ones, name)), err_msg=name)  # fmt: skip
    feas = np.asarray(free.feasible)
    assert feas.any(axis=1).all(), "both edges should be reachable unmasked"
    mask = np.ones((E, N), bool)
    mask[np.arange(E), np.asarray(free.best)] = False
    mask[3] = True  # the last row all allowed: a masked batch leaves an unmasked row alone
    res = reachable(MODEL, params, edges, mask)
    cost = np.asarray(free.cost)
    for e in range(E):
        rest = feas[e] & mask[e]
        assert bool(res.reachable[e]) == bool(rest.any())
        if rest.any():
            assert int(res.best[e]) == int(np.argmin(np.where(rest, cost[e], np.inf)))
        assert not np.asarray(res.feasible)[e, ~mask[e]].any()
        assert np.isinf(np.asarray(res.cost)[e, ~mask[e]]).all()
        assert (np.asarray(res.reason)[e, ~mask[e]] == Reason.NOT_ALLOWED).all()
        np.testing.assert_array_equal(np.asarray(res.reason)[e, mask[e]],
                                      np.asarray(free.reason)[e, mask[e]])  # fmt: skip
    np.testing.assert_array_equal(np.asarray(res.first_fail), np.asarray(free.first_fail))


def test_recentring_in_place(planner, tmp_path):
    """planner.recentre_margin: every re-centring edge goes from a node to its own pose in a
    mode with a sliding finger; each that passed is a subgoal at that pose, child of the node,
    whose edge holds the object still; the plans found pass check."""
    from jaxmanip.kernels.contact import SLIDING

    over = {"planner.recentre_margin": 0.4, "planner.partial_extension": FRACTION}
    planner.set_task(with_overrides(CFG, over))
    seen = through = 0
    for seed in range(3):
        (r,) = planner.run([seed], explain=False)
        recentred = r.tried(EdgeKind.RECENTRE)
        for c in recentred:
            seen += 1
            np.testing.assert_array_equal(c.pos, r.nodes_pos[c.near])
            np.testing.assert_array_equal(c.rot, r.nodes_rot[c.near])
        kids = [k for k in range(1, len(r.parent))
                if np.array_equal(r.nodes_pos[k], r.nodes_pos[r.parent[k]])
                and np.array_equal(r.nodes_rot[k], r.nodes_rot[r.parent[k]])]  # fmt: skip
        assert len(kids) == sum(c.reachable for c in recentred)
        for k in kids:
            assert (r.modes[r.node_mode[k]] == SLIDING).any()
        if r.success:
            through += len(set(kids) & set(r.path_nodes))
            path = tmp_path / f"plan{seed}.npz"
            write_plan(path, plan_arrays(r, planner.cfg, MODEL))
            assert [c.name for c in check_plan(read_plan(path)) if not c.ok] == [], seed
    assert seen > 0, "no node was re-centred: the test exercises nothing"
    assert through > 0, "no plan went through a re-centred node: its check exercises nothing"
    planner.set_task(CFG)


def test_a_seeds_search_ignores_its_batch_with_every_lever_on(planner):
    """With partial extension, margins and re-centring on, a seed's run in a batch of two
    trees is the run it has alone: the pending edges are each tree's own."""
    over = {"planner.partial_extension": FRACTION, "planner.margin_weight": 0.02,
            "planner.recentre_margin": 0.4, "planner.max_iterations": 25}  # fmt: skip
    cfg = with_overrides(CFG, over)
    pair = Planner(cfg, MODEL, batch=2).run([0, 1], explain=False)
    planner.set_task(cfg)
    for r in pair:
        (alone,) = planner.run([r.seed], explain=False)
        assert (alone.candidates, alone.subgoals, alone.iterations) == (
            r.candidates, r.subgoals, r.iterations)  # fmt: skip
        np.testing.assert_array_equal(alone.nodes_pos, r.nodes_pos)
        np.testing.assert_array_equal(alone.parent, r.parent)
        for kind in (EdgeKind.PARTIAL, EdgeKind.RECENTRE):
            assert [c.near for c in alone.tried(kind)] == [c.near for c in r.tried(kind)]
    levers = (EdgeKind.PARTIAL, EdgeKind.RECENTRE)
    assert any(r.tried(k) for r in pair for k in levers), "no lever acted"
    planner.set_task(CFG)
