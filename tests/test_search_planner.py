"""The planner beyond the paper (slow: compiles a planner): failures explained (why the run
stopped, the rejection histograms, the closest node), tasks changed without recompiling, and
RRT-style steering with goal bias producing plans that pass `jaxmanip check`."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _planner_cases import CFG, MODEL, lowered_during, write_config

from jaxmanip import Planner, check_plan, plan_arrays, read_plan, write_plan
from jaxmanip.cli import main
from jaxmanip.kernels import geometry
from jaxmanip.planning.plan_result import STAGES, TOLERANCES
from jaxmanip.planning.search_tree import EdgeKind
from jaxmanip.study.tasks import random_goals, with_overrides

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def planner():
    return Planner(CFG, MODEL, batch=1)


def test_failure_explained(planner):
    """A run cut short after 4 candidates: it says it stopped at the iteration limit; the
    histograms count every mode of every edge once; the closest node is rho's argmin over the
    tree; the goal's static grasp is attached."""
    cfg = with_overrides(CFG, {"planner.max_iterations": 4, "planner.angle_range_deg": 180.0})
    planner.set_task(cfg)
    (r,) = planner.run([0])
    assert not r.success and r.stop == "max_iterations" and r.candidates == 4
    d = r.diagnosis()
    rej = d["rejections"]
    assert set(rej) == set(STAGES)
    for mode_hist in rej[STAGES[0]].values():
        assert sum(mode_hist.values()) == r.candidates
    for mode_hist in rej[STAGES[1]].values():
        assert sum(mode_hist.values()) == d["goal_edges"] == 1 + r.subgoals
    # what was reachable shows as 'ok' in the mode that reached it
    oks = sum(h.get("ok", 0) > 0 for h in rej[STAGES[0]].values())
    assert (oks > 0) == (r.subgoals > 0)
    rho = geometry.rho(r.nodes_pos, r.nodes_rot, r.goal_pos, r.goal_rot, 1.0, 0.1)
    c = d["closest"]
    assert c["node"] == int(np.argmin(rho))
    assert abs(c["rho"] - float(np.min(rho))) < 1e-9
    assert abs(c["rho"] - (c["distance_m"] + 0.1 * np.radians(c["angle_deg"]))) < 1e-9
    assert d["goal_grasp"]["feasible"] in (True, False) and d["goal_grasp"]["starts"] >= 1
    rec = r.record()
    assert rec["stop"] == "max_iterations" and rec["diagnosis"]["rejections"] == rej
    # the goal regions, from the nodes' own poses
    dist = np.linalg.norm(r.nodes_pos - r.goal_pos, axis=-1)
    ang = np.degrees(np.asarray(geometry.rotation_angle(r.nodes_rot, r.goal_rot)))
    assert d["within"]["exact"] is False
    for name, (m, deg) in TOLERANCES.items():
        assert d["within"][name] == bool(np.any((dist <= m) & (ang <= deg)))


def _improvements(r) -> list[int]:
    """The candidate counts (1-based) at which a new node came nearer to X_goal by rho than
    every node before it, from the run's log and nodes alone (node k is the k-th reachable
    candidate that was not X_goal itself)."""
    rho = np.asarray(geometry.rho(r.nodes_pos, r.nodes_rot, r.goal_pos, r.goal_rot,
                                  CFG.planner.w_p, CFG.planner.w_phi))  # fmt: skip
    added = [i + 1 for i, c in enumerate(r.drawn) if c.reachable and c.kind is EdgeKind.CANDIDATE]
    return [added[k - 1] for k in range(1, len(rho)) if rho[k] < rho[:k].min()]


def test_a_stalled_search_stops_early(planner):
    """planner.stall_candidates: the run stops ("stalled") exactly that many candidates after
    its nearest node to X_goal last improved, long before max_iterations; without the key the
    same seed draws the same candidates and goes on."""
    over = {"planner.angle_range_deg": 180.0, "planner.max_iterations": 400}
    stall = 12
    planner.set_task(with_overrides(CFG, {**over, "planner.stall_candidates": stall}))
    (r,) = planner.run([0], explain=False)
    assert not r.success and r.stop == "stalled", (r.stop, r.candidates)
    last = max([0, *_improvements(r)])
    assert r.candidates - last == stall and r.candidates < 400
    planner.set_task(with_overrides(CFG, over))
    (full,) = planner.run([0], explain=False)
    assert full.candidates > r.candidates
    for a, b in zip(r.drawn, full.drawn, strict=False):
        np.testing.assert_array_equal(a.pos, b.pos)
        assert a.reachable == b.reachable and a.near == b.near
    assert all(i <= last for i in _improvements(full) if i <= r.candidates)
    planner.set_task(CFG)


def test_full_tree_says_so():
    """A tree of 2 nodes on the paper's task (whose direct edge fails): the first subgoal fills
    it, its goal edge fails, and the run says the tree is full."""
    cfg = with_overrides(CFG, {"planner.angle_range_deg": 180.0})
    small = dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, capacity=2))
    (r,) = Planner(small, MODEL, batch=1).run([0], explain=False)
    assert not r.success and r.stop == "capacity" and r.subgoals == 1
    assert r.candidates < cfg.planner.max_iterations and "goal_grasp" not in r.diagnosis()


def test_set_task_compiles_nothing_and_matches_a_new_planner(planner):
    """Another goal through set_task: nothing is lowered, and the plan is the one a planner
    built for that task finds."""
    goal = random_goals(1, seed=3)[0]
    cfg = with_overrides(CFG, {f"task.{k}": v for k, v in goal.items()})
    cfg = with_overrides(cfg, {"planner.steer_step": 0.04, "planner.goal_bias": 0.2})
    planner.set_task(cfg)
    (r,), lowered = lowered_during(lambda: planner.run([1], explain=False))
    assert lowered == []
    (fresh,) = Planner(cfg, MODEL, batch=1).run([1], explain=False)
    keys = ("success", "candidates", "subgoals", "edges", "mode_sequence", "stop")
    assert {k: r.counts()[k] for k in keys} == {k: fresh.counts()[k] for k in keys}
    np.testing.assert_array_equal(r.nodes_pos, fresh.nodes_pos)


def test_set_task_refuses_new_shapes(planner):
    bad = dataclasses.replace(CFG, trajectory=dataclasses.replace(CFG.trajectory, steps=41))
    with pytest.raises(Exception, match="trajectory.steps"):
        planner.set_task(bad)


def test_steered_plan_passes_check(planner, tmp_path):
    """Steering with goal bias: every edge into a subgoal is at most one step of rho long, the
    plan reaches the goal and passes every check of `jaxmanip check`."""
    step = 0.03
    cfg = with_overrides(CFG, {"planner.steer_step": step, "planner.goal_bias": 0.3})
    planner.set_task(cfg)
    (r,) = planner.run([2])
    assert r.success, r.diagnosis()
    w_p, w_phi = cfg.planner.w_p, cfg.planner.w_phi
    for a, b in zip(r.path_nodes[:-1], r.path_nodes[1:], strict=True):
        d = float(
            geometry.rho(r.nodes_pos[a], r.nodes_rot[a], r.nodes_pos[b], r.nodes_rot[b], w_p, w_phi)
        )
        assert d <= step + 1e-9
    path = tmp_path / "steered.npz"
    write_plan(path, plan_arrays(r, planner.cfg, MODEL))
    plan = read_plan(path)
    assert plan.meta.config["planner"]["steer_step"] == step
    failed = [c.line() for c in check_plan(plan) if not c.ok]
    assert failed == []


def test_goal_region_ends_the_search_at_a_subgoal(planner, tmp_path):
    """planner.goal_tolerance: the search ends at the first subgoal within it of X_goal (both
    distance and angle), the path's last node; the plan passes check with its config and fails
    "start and goal" alone once the tolerance is taken out of its meta."""
    import json

    mm, deg = 40.0, 15.0  # a region the paper's task reaches within a few subgoals
    cfg = with_overrides(CFG, {"planner.goal_tolerance": [mm, deg]})
    planner.set_task(cfg)
    (r,) = planner.run([1], explain=False)
    planner.set_task(CFG)
    assert r.success and r.goal_node is not None, r.diagnosis()
    k = r.goal_node
    assert r.path_nodes[-1] == k and len(r.path) == len(r.path_nodes) - 1
    dist = float(np.linalg.norm(r.nodes_pos[k] - r.goal_pos))
    ang = float(np.degrees(geometry.rotation_angle(r.nodes_rot[k], r.goal_rot)))
    assert dist <= 1e-3 * mm and ang <= deg
    np.testing.assert_array_equal(r.path[-1].object_pos[-1], r.nodes_pos[k])
    # the first subgoal inside: no node added before k is inside the region
    d_all = np.linalg.norm(r.nodes_pos[:k] - r.goal_pos, axis=-1)
    a_all = np.degrees(np.asarray(geometry.rotation_angle(r.nodes_rot[:k], r.goal_rot)))
    assert not np.any((d_all <= 1e-3 * mm) & (a_all <= deg))
    assert r.diagnosis()["within"]["exact"] is False
    arrays = plan_arrays(r, cfg, MODEL)
    np.testing.assert_array_equal(arrays["nodes_pos"][-1], r.nodes_pos[k])
    path = tmp_path / "region.npz"
    write_plan(path, arrays)
    failed = [c.line() for c in check_plan(read_plan(path)) if not c.ok]
    assert failed == []
    meta = json.loads(str(arrays["meta"]))
    meta["config"]["planner"]["goal_tolerance"] = [0.0, 0.0]
    exact = tmp_path / "exact.npz"
    write_plan(exact, {**arrays, "meta": np.array(json.dumps(meta))})
    failed = [c.name for c in check_plan(read_plan(exact)) if not c.ok]
    assert failed == ["start and goal"]


def test_goal_bias_alone_is_the_papers_search(planner):
    """Without steering (and with every subgoal tried toward the goal when it is added, the
    paper's rule), a goal-biased candidate would repeat an edge already tried from every node:
    it falls back to the random candidate, and the search is the paper's, draw for draw."""
    planner.set_task(CFG)
    (paper,) = planner.run([1], explain=False)
    planner.set_task(with_overrides(CFG, {"planner.goal_bias": 0.5}))
    (biased,) = planner.run([1], explain=False)
    assert paper.counts() | {"time_s": 0} == biased.counts() | {"time_s": 0}
    np.testing.assert_array_equal(paper.nodes_pos, biased.nodes_pos)
    assert sum(c.kind is EdgeKind.GOAL for c in biased.drawn) == 0


def test_plan_cli_explains_failure(tmp_path, capsys):
    cfg = with_overrides(CFG, {"planner.max_iterations": 2, "planner.angle_range_deg": 180.0})
    path = write_config(tmp_path, cfg)
    assert main(["plan", "--config", str(path), "--seed", "0"]) == 1
    err = capsys.readouterr().err
    for fragment in (
        "no plan found: planner.max_iterations = 2 candidates were tried",
        "closest node to the goal",
        "edges near -> rand (2), per mode",
        "edges -> goal",
        "static grasp",
    ):
        assert fragment in err
