"""The object-path search (planner.search = "path"): the object level's waypoints lie on the
init -> goal geodesic at the configured steps and end exactly at X_init and X_goal (hypothesis
over goals); the frontier hands out the best open states, keeps a bounded number per level and
relocates where the contacts stop advancing; end to end, its plans pass every check of
`jaxmanip check` (a regrasp edge included, four fingers), are the same for the same seed, and a
goal it cannot reach fails with the waypoint where its frontier died named."""

from __future__ import annotations

import math
import re

import jax.numpy as jnp
import numpy as np
import pytest
from _planner_cases import CHECK_NAMES, CONFIG4, MODEL
from hypothesis import given
from hypothesis import strategies as st

from jaxmanip.check import check_plan
from jaxmanip.config import load_config, load_model, with_search
from jaxmanip.io.planfile import as_plan, plan_arrays
from jaxmanip.kernels import geometry
from jaxmanip.planning.frontier import MAX_EXPANSIONS, Frontier, PathState
from jaxmanip.planning.object_path import STEP_M, geodesic, interpolate, waypoint_count
from jaxmanip.planning.planners import make_planner
from jaxmanip.planning.search_tree import EdgeKind
from jaxmanip.study.tasks import with_overrides

vec = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
    lambda v: np.linalg.norm(v) > 1e-3
)


@given(axis=vec, angle=st.floats(0.0, 3.1), shift=vec, step=st.floats(5.0, 60.0))
def test_waypoints_lie_on_the_geodesic_at_the_steps(axis, angle, shift, step):
    """n waypoints: the first X_init, the last X_goal; consecutive ones at most ``step`` deg
    and STEP_M apart, all equally spaced in angle and position (eqs. 13-14's path)."""
    R0 = np.asarray(geometry.so3_exp(jnp.asarray([0.3, -0.2, 0.1])))
    k = np.asarray(axis) / np.linalg.norm(axis)
    Rg = R0 @ np.asarray(geometry.so3_exp(jnp.asarray(angle * k)))
    x0 = np.array([0.0, 0.0, 0.35])
    xg = x0 + 0.03 * np.asarray(shift)
    n = waypoint_count(x0, R0, xg, Rg, step)
    pos, rot = geodesic(x0, R0, xg, Rg, np.arange(n + 1) / n)
    np.testing.assert_allclose(pos[0], x0, atol=1e-12)
    np.testing.assert_allclose(rot[0], R0, atol=1e-12)
    np.testing.assert_allclose(pos[-1], xg, atol=1e-12)
    np.testing.assert_allclose(rot[-1], Rg, atol=1e-9)
    gaps = [math.degrees(float(geometry.rotation_angle(rot[i], rot[i + 1]))) for i in range(n)]
    assert max(gaps) <= step + 1e-6
    np.testing.assert_allclose(gaps, gaps[0], atol=1e-6)
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    assert steps.max() <= STEP_M + 1e-12
    for R in rot:  # proper rotations
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


@given(frac=st.floats(0.0, 1.0), axis=vec)
def test_interpolate_runs_as_the_edge_does(frac, axis):
    """The pose at a fraction of an edge is the edge's own (geometry.edge_rotation's geodesic,
    the straight line): its angle from the start is that fraction of the edge's."""
    Ra = np.eye(3)
    Rb = np.asarray(geometry.so3_exp(jnp.asarray(1.2 * np.asarray(axis) / np.linalg.norm(axis))))
    pa, pb = np.zeros(3), np.array([0.01, -0.02, 0.03])
    p, R = interpolate(pa, Ra, pb, Rb, frac)
    np.testing.assert_allclose(p, pa + frac * (pb - pa), atol=1e-12)
    assert abs(float(geometry.rotation_angle(Ra, R)) - frac * 1.2) < 1e-9


@given(
    progress=st.lists(st.floats(0.0, 6.0), min_size=1, max_size=40),
    tries=st.lists(st.integers(0, MAX_EXPANSIONS), min_size=40, max_size=40),
    margins=st.lists(st.floats(0.0, 1.0), min_size=40, max_size=40),
)
def test_frontier_hands_out_the_best_open_states(progress, tries, margins):
    """select() returns at most ``beam`` open states, none scoring below a state it leaves
    out; no level holds more than ``per_level`` states added without a relocation."""
    fr = Frontier(beam=3, per_level=4, max_chain=0)
    for i, p in enumerate(progress):
        fr.add(PathState(i, p, margins[i], expansions=tries[i]))
    levels: dict[int, int] = {}
    for s in fr.states:
        levels[s.level] = levels.get(s.level, 0) + 1
    assert max(levels.values()) <= 4
    chosen = fr.select()
    assert len(chosen) <= 3 and all(s.expansions < MAX_EXPANSIONS for s in chosen)
    left = [s for s in fr.states if s not in chosen and fr.open(s)]
    if chosen and left:
        assert min(s.score() for s in chosen) >= max(s.score() for s in left)
    assert not any(fr.wants_regrasp(s) for s in fr.states)  # max_chain 0: no gaiting


def test_relocation_where_the_contacts_stop_advancing():
    """With gaiting a state's turn after a failed try is a relocation, once; a low margin asks
    for one before any try; a chain lifts each finger at most once."""
    fr = Frontier(beam=2, per_level=4, max_chain=4, regrasp_margin=0.3)
    s = PathState(0, 1.0, margin=0.8)
    assert not fr.wants_regrasp(s)
    s.expansions = 1
    assert fr.wants_regrasp(s)
    s.regrasped = True
    assert not fr.wants_regrasp(s)
    assert fr.wants_regrasp(PathState(1, 1.0, margin=0.1))
    assert not fr.wants_regrasp(PathState(2, 1.0, margin=0.1, lifted=frozenset(range(4))))


@pytest.fixture(scope="module")
def paper_path_plan():
    """The paper's task planned by the object-path search, seed 0, twice (a fresh planner
    each time is not needed: the seed alone decides the draws)."""
    cfg = with_search(load_config(), "path")
    planner = make_planner(cfg, MODEL)
    first, second = planner.run([0, 0], explain=False)
    return cfg, first, second


def test_path_search_plans_pass_every_check(paper_path_plan):
    cfg, res, _ = paper_path_plan
    assert res.success and res.stop == "goal"
    arrays = plan_arrays(res, cfg, MODEL)
    checks = check_plan(as_plan(arrays))
    assert [c.name for c in checks] == CHECK_NAMES
    assert all(c.ok for c in checks), [c for c in checks if not c.ok]
    # every edge tried is one the object-path search sends: toward a waypoint (or a detour), to
    # X_goal, or a failed edge's prefix; with three fingers no regrasp
    assert {e.kind for e in res.log} <= {EdgeKind.WAYPOINT, EdgeKind.GOAL, EdgeKind.PARTIAL}
    assert res.path_search["waypoints"] == waypoint_count(
        res.nodes_pos[0], res.nodes_rot[0], res.goal_pos, res.goal_rot, cfg.planner.path_step_deg
    )


def test_path_search_is_deterministic_per_seed(paper_path_plan):
    _, a, b = paper_path_plan
    assert a.mode_sequence == b.mode_sequence
    for ea, eb in zip(a.path, b.path, strict=True):
        np.testing.assert_array_equal(ea.q, eb.q)
        np.testing.assert_array_equal(ea.contact_force, eb.contact_force)


@pytest.fixture(scope="module")
def unreachable():
    """A goal far beyond the three-finger hand (170 deg), 200 candidates: the object-path search
    alone, and followed by the tree from its nodes (``planner.path_fallback``, the default)."""
    cfg = with_overrides(
        with_search(load_config(), "path"),
        {"task.goal_angle_deg": 170.0, "planner.max_iterations": 200},
    )
    alone = with_overrides(cfg, {"planner.path_fallback": False})
    (res_alone,) = make_planner(alone, MODEL).run([1])
    (res,) = make_planner(cfg, MODEL).run([1])
    return cfg, res_alone, res


def test_unreachable_goal_fails_fast_naming_the_waypoint(unreachable):
    """The search alone stops within its edge budget and names the waypoint its frontier died
    before, with the checks that stopped it."""
    cfg, res, _ = unreachable
    assert not res.success and res.stop in ("frontier", "max_iterations")
    assert res.candidates <= 200 + cfg.planner.path_batch
    assert "tree_after" not in res.path_search
    died = res.diagnosis()["path_search"]["died_before"]
    assert 1 <= died["waypoint"] <= res.path_search["waypoints"]
    assert sum(died["reasons"].values()) > 0
    assert res.goal_grasp is not None  # the goal's static check, as the tree's failures


def test_the_tree_goes_on_from_the_path_search_nodes(unreachable):
    """With the tree after it, the same seed's search is the same up to the handover (the tree
    keeps every node the path search grew, in order) and the tree then draws its own budget,
    max_iterations candidates (or fewer when the tree fills), of the paper's kinds."""
    cfg, alone, res = unreachable
    assert not res.success
    n = len(alone.nodes_pos)
    assert len(res.nodes_pos) > n
    np.testing.assert_array_equal(res.nodes_pos[:n], alone.nodes_pos)
    np.testing.assert_array_equal(res.nodes_rot[:n], alone.nodes_rot)
    after = res.path_search["tree_after"]
    assert after["success"] is False and after["stop"] == res.stop
    assert res.candidates == alone.candidates + after["candidates"]
    if res.stop == "max_iterations":
        assert after["candidates"] == cfg.planner.max_iterations
    assert res.path_search["died_before"] == alone.path_search["died_before"]
    tree_kinds = {e.kind for e in res.log[len(alone.log) :] if hasattr(e, "kind")}
    assert EdgeKind.CANDIDATE in tree_kinds and EdgeKind.WAYPOINT not in tree_kinds


def test_the_tree_after_it_follows_the_planner_to_a_new_task():
    """Moved to another task (``set_task``) after a failure built the tree after it, the tree
    plans the new task: its result names the new goal."""
    cfg = with_overrides(
        with_search(load_config(), "path"),
        {"task.goal_angle_deg": 170.0, "planner.max_iterations": 40},
    )
    planner = make_planner(cfg, MODEL)
    (first,) = planner.run([1], explain=False)
    assert not first.success and "tree_after" in first.path_search
    other = with_overrides(cfg, {"task.goal_angle_deg": 160.0})
    planner.set_task(other)
    (second,) = planner.run([1], explain=False)
    assert "tree_after" in second.path_search
    np.testing.assert_allclose(second.goal_rot, planner.task.Rg, atol=1e-12)
    assert not np.allclose(second.goal_rot, first.goal_rot)


@pytest.mark.slow
def test_four_finger_relocation_plan_passes_every_check():
    """Four fingers with gaiting on a 76 deg goal the tree rarely plans: the search relocates
    fingers (regrasp edges on the path) and the plan passes every check, regrasps included."""
    base = load_config(CONFIG4)
    model = load_model(base)
    goal = {  # random_goals(8, seed=0, angle_deg=(10, 180))[4]
        "task.goal_axis": [-0.404999, 0.194830, -0.893318],
        "task.goal_angle_deg": 76.1166,
        "task.goal_translation": [-0.021894, 0.013289, 0.001521],
    }
    cfg = with_overrides(with_search(base, "path"), goal)
    (res,) = make_planner(cfg, model).run([4], explain=False)
    if not res.success:
        pytest.fail(f"no plan: {res.diagnosis()['path_search']}")
    checks = check_plan(as_plan(plan_arrays(res, cfg, model)))
    assert all(c.ok for c in checks), [c for c in checks if not c.ok]


def test_plan_command_with_the_path_search(tmp_path, capsys):
    """`jaxmanip plan --search path` plans, prints the object path's waypoints reached and
    writes a plan that `jaxmanip check` passes."""
    from jaxmanip.cli import main

    out = tmp_path / "p.npz"
    assert main(["plan", "--search", "path", "--seed", "0", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert re.search(r"object path: \d+ waypoints \(.*deg\); the frontier reached", text), text
    assert main(["check", str(out)]) == 0
