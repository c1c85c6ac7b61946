"""The search's own kernels (planning/sampling.py): candidate sampling with its options, nearest
node and RRT-style steering, and the random-goal tasks (study/tasks.py). Fast: no planner is
compiled."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxmanip.config import load_config, with_search
from jaxmanip.errors import ConfigError
from jaxmanip.kernels import geometry
from jaxmanip.planning.sampling import (
    Candidate,
    TreeNodes,
    nearest_and_steer,
    sample_candidate,
    search_task,
)
from jaxmanip.study.tasks import goal_task, random_goals, with_overrides

CFG = with_search(load_config(), "paper")  # the paper's algorithm in every search key
sample = jax.jit(sample_candidate)
steer = jax.jit(nearest_and_steer)


def _task(**planner):
    return search_task(
        dataclasses.replace(CFG, planner=dataclasses.replace(CFG.planner, **planner))
    )


def test_default_options_draw_the_papers_candidates():
    """With the defaults, X_rand is geometry.sample_subgoal's draw from the same key (the
    paper's sampling), and never the goal."""
    task = _task()
    for index in range(20):
        draw = sample(3, index, task)
        key = jax.random.fold_in(jax.random.PRNGKey(3), index)
        p_ref, R_ref = geometry.sample_subgoal(
            key, task.mid, task.radius, task.R0, task.angle_range
        )
        # the same draws (compiled and eager arithmetic differ in the last bit only)
        np.testing.assert_allclose(draw.pos, p_ref, rtol=0, atol=1e-15)
        np.testing.assert_allclose(draw.rot, R_ref, rtol=0, atol=1e-15)
        assert float(draw.dT) == CFG.trajectory.dT and not bool(draw.goal_biased)


def test_goal_bias_frequency():
    task = _task(goal_bias=0.25)
    draws = [sample(0, i, task) for i in range(400)]
    hits = [bool(d.goal_biased) for d in draws]
    assert 0.18 < np.mean(hits) < 0.32  # binomial(400, 0.25): 7 sigma
    assert all(bool(d.goal_biased) for d in (sample(0, i, _task(goal_bias=1.0)) for i in range(10)))
    # the random pose is drawn all the same (the paper's draw from the same key)
    np.testing.assert_allclose(draws[0].pos, sample(0, 0, _task()).pos, rtol=0, atol=1e-15)


def test_goal_biased_candidate_skips_blocked_nodes():
    """A goal-biased candidate is X_goal, extended from the nearest node not yet extended
    toward it; when every node is, the random candidate stands."""
    rng = np.random.default_rng(0)
    pos, rot = _nodes(rng, 5)
    task = _task()
    p, R = rng.normal(scale=0.05, size=3), np.eye(3)
    blocked = np.zeros(16, bool)
    rho_goal = np.asarray(geometry.rho(pos[:5], rot[:5], task.xg, task.Rg, 1.0, 0.1))
    order = np.argsort(rho_goal)
    X_rand = Candidate(pos=p, rot=R, goal_biased=True)
    for k in range(5):
        ext = steer(TreeNodes(pos=pos, rot=rot, n=5, blocked=blocked), X_rand, task)
        assert bool(ext.goal) and bool(ext.reached) and int(ext.near) == order[k]
        np.testing.assert_array_equal(ext.pos, task.xg)
        np.testing.assert_array_equal(ext.rot, task.Rg)
        blocked[int(ext.near)] = True
    ext = steer(TreeNodes(pos=pos, rot=rot, n=5, blocked=blocked), X_rand, task)
    assert not bool(ext.goal)
    np.testing.assert_array_equal(ext.pos, p)
    rho = np.asarray(geometry.rho(pos[:5], rot[:5], p, R, 1.0, 0.1))
    assert int(ext.near) == int(np.argmin(rho))  # blocking concerns goal-biased candidates only


def test_geodesic_sampling_stays_near_the_geodesic():
    """Orientations are R_c exp(phi k) with R_c on the init -> goal geodesic and |phi| <= the
    range: each is within the range of some point of the geodesic."""
    task = _task(sampling="geodesic", angle_range_deg=10.0)
    xi = geometry.so3_log(task.R0.T @ task.Rg)
    on_geo = jnp.stack([task.R0 @ geometry.so3_exp(s * xi) for s in jnp.linspace(0, 1, 201)])
    for i in range(30):
        rot = sample(1, i, task).rot
        ang = geometry.rotation_angle(on_geo, jnp.broadcast_to(rot, on_geo.shape))
        assert float(jnp.min(ang)) <= math.radians(10.0) + 2e-3
    # the paper's sampling with the same range stays near R_init instead; the goal is 30 deg away
    far = [
        float(geometry.rotation_angle(task.Rg, sample(1, i, _task(angle_range_deg=10.0)).rot))
        for i in range(30)
    ]
    assert min(far) > math.radians(30.0 - 10.0) - 1e-9


def _nodes(rng, n, cap=16):
    pos = np.zeros((cap, 3))
    rot = np.broadcast_to(np.eye(3), (cap, 3, 3)).copy()
    for k in range(n):
        pos[k] = rng.normal(scale=0.03, size=3)
        rot[k] = np.asarray(geometry.so3_exp(jnp.asarray(rng.normal(scale=0.6, size=3))))
    return pos, rot


@given(st.integers(0, 2**31 - 1), st.integers(1, 16), st.just(0.0) | st.floats(1e-6, 0.2))
def test_nearest_and_steer(seed, n, step):
    """The nearest node is the argmin of rho (eq. 12) among the first n only; the steered pose
    lies on the X_near -> X_rand edge at rho = step from X_near, or is X_rand when that is
    within the step (or steering is off)."""
    rng = np.random.default_rng(seed)
    pos, rot = _nodes(rng, n)
    p = rng.normal(scale=0.05, size=3)
    R = np.asarray(geometry.so3_exp(jnp.asarray(rng.normal(scale=1.0, size=3))))
    task = _task(steer_step=step)
    ext = steer(TreeNodes(pos=pos, rot=rot, n=n), Candidate(pos=p, rot=R), task)
    near, p_new, R_new, reached, goal_parts = (
        ext.near,
        ext.pos,
        ext.rot,
        ext.reached,
        ext.goal_parts,
    )
    assert not bool(ext.goal)
    rho = np.asarray(geometry.rho(pos[:n], rot[:n], p, R, task.w_p, task.w_phi))
    assert int(near) == int(np.argmin(rho))
    d = rho[int(near)]
    if step == 0 or d <= step:
        assert bool(reached)
        np.testing.assert_array_equal(p_new, p)
        np.testing.assert_array_equal(R_new, R)
    else:
        assert not bool(reached)
        pn, Rn = pos[int(near)], rot[int(near)]
        got = float(geometry.rho(pn, Rn, p_new, R_new, task.w_p, task.w_phi))
        assert abs(got - step) < 1e-9
        # on the edge: the rest of the way is rho(new, rand) = d - step (a geodesic split)
        rest = float(geometry.rho(p_new, R_new, p, R, task.w_p, task.w_phi))
        assert abs(rest - (d - step)) < 1e-9
        np.testing.assert_allclose(R_new @ R_new.T, np.eye(3), atol=1e-12)
    want = [
        np.linalg.norm(p_new - task.xg),
        float(geometry.rotation_angle(R_new, task.Rg)),
        float(geometry.rho(p_new, R_new, task.xg, task.Rg, task.w_p, task.w_phi)),
    ]
    np.testing.assert_allclose(goal_parts, want, atol=1e-12)


@given(st.integers(0, 2**31 - 1), st.integers(1, 16), st.floats(0.0, 0.1))
def test_nearest_node_weighs_the_penalty(seed, n, weight):
    """Node selection by the hand state: X_near is the argmin of rho + penalty among the first
    n nodes; a zero penalty picks rho's argmin, the paper's X_near."""
    rng = np.random.default_rng(seed)
    pos, rot = _nodes(rng, n)
    p = rng.normal(scale=0.05, size=3)
    R = np.asarray(geometry.so3_exp(jnp.asarray(rng.normal(scale=1.0, size=3))))
    task = _task()
    penalty = weight * rng.uniform(size=pos.shape[0])
    X_rand = Candidate(pos=p, rot=R)
    near = int(steer(TreeNodes(pos=pos, rot=rot, n=n, penalty=penalty), X_rand, task).near)
    rho = np.asarray(geometry.rho(pos[:n], rot[:n], p, R, task.w_p, task.w_phi))
    score = rho + penalty[:n]
    assert score[near] <= score.min() + 1e-15
    zeros = TreeNodes(pos=pos, rot=rot, n=n, penalty=np.zeros(pos.shape[0]))
    zero = int(steer(zeros, X_rand, task).near)
    plain = int(steer(TreeNodes(pos=pos, rot=rot, n=n), X_rand, task).near)
    assert zero == plain == int(np.argmin(rho))


def test_random_goals_deterministic_and_in_range():
    a, b = random_goals(40, seed=5), random_goals(40, seed=5)
    assert a == b and random_goals(40, seed=6) != a
    assert random_goals(10, seed=5) == a[:10]  # goal i depends on the suite seed and i only
    for g in a:
        assert abs(np.linalg.norm(g["goal_axis"]) - 1) < 1e-12
        assert 10.0 <= g["goal_angle_deg"] <= 60.0
        assert max(abs(v) for v in g["goal_translation"]) <= 0.03
    cfg = goal_task(CFG, a[0])
    assert cfg.task.goal_angle_deg == a[0]["goal_angle_deg"]
    assert cfg.planner == CFG.planner and cfg.object == CFG.object


@pytest.mark.parametrize(
    "overrides, key",
    [
        ({"planner.sampling": "uniform"}, "planner.sampling"),
        ({"planner.steer_step": -0.1}, "planner.steer_step"),
        ({"planner.goal_bias": 1.5}, "planner.goal_bias"),
        ({"planner.no_such_key": 1}, "planner.no_such_key"),
        ({"nosection.x": 1}, "nosection"),
    ],
)
def test_overrides_validated(overrides, key):
    with pytest.raises(ConfigError) as e:
        with_overrides(CFG, overrides)
    assert key in str(e.value)


def test_search_options_left_out_get_the_measured_defaults(tmp_path):
    """The shipped configs state the task and the hand, no search key (SEARCH_KEYS): they load
    with PlannerSection's defaults, the search measured best. ``search = "paper"`` (or
    ``--search paper``) gives the paper's algorithm in every key the config leaves out, and a
    key the config names still wins."""
    from jaxmanip.config import PAPER_SEARCH, SEARCH_KEYS, config_value, search_defaults

    names = tuple(k.split(".")[1] for k in SEARCH_KEYS)
    assert {"search", "steer_step", "partial_extension", "slip_targets"} <= set(names)
    for cfg in (load_config(), load_config(CFG.path.replace("yashima2004", "yashima4f"))):
        text = open(cfg.path).read().splitlines()
        assert not [ln for ln in text if ln.startswith(tuple(n + " " for n in names))]
        assert {k: config_value(cfg, k) for k in SEARCH_KEYS} == search_defaults()
    assert set(PAPER_SEARCH) == set(SEARCH_KEYS)
    assert {k: config_value(CFG, k) for k in SEARCH_KEYS} == PAPER_SEARCH
    assert any(search_defaults()[k] != v for k, v in PAPER_SEARCH.items())
    text = open(load_config().path).read()
    root = CFG.hand.urdf.rsplit("/hands/", 1)[0]
    text = text.replace('urdf = "hands/', f'urdf = "{root}/hands/')
    paper = text.replace("[planner]\n", '[planner]\nsearch = "paper"\n')
    p = tmp_path / "paper.toml"
    p.write_text(paper)
    assert {k: config_value(load_config(p), k) for k in SEARCH_KEYS} == PAPER_SEARCH
    p.write_text(paper.replace('search = "paper"\n', 'search = "paper"\nslip_targets = 3\n'))
    cfg = load_config(p)
    assert cfg.planner.slip_targets == 3 and cfg.planner.partial_extension == 0.0


def test_old_plan_files_keep_the_papers_search():
    """A plan file whose meta config predates the search keys was planned with the paper's
    search: reading its config gives PAPER_SEARCH, not the new defaults."""
    from types import SimpleNamespace

    from jaxmanip import PlanMeta
    from jaxmanip.config import PAPER_SEARCH, SEARCH_KEYS, config_value, load_model
    from jaxmanip.io.planfile import model_meta, plan_model

    data = CFG.to_dict()
    for k in SEARCH_KEYS:
        data["planner"].pop(k.split(".")[1])
    meta = dict(config=data, model=model_meta(CFG, load_model(CFG)), seed=0, switches=0,
                edges=0, mode_sequence=[], solver={})  # fmt: skip
    cfg, _ = plan_model(SimpleNamespace(meta=PlanMeta.from_dict(meta)))
    assert {k: config_value(cfg, k) for k in SEARCH_KEYS} == PAPER_SEARCH


def test_search_defaults_from_the_command_line():
    """`--search defaults`: plan gets every search key at its default over the config's other
    values; a sweep gets one single-valued axis per search key not set, so each point (and
    each worker) plans with them, and a key given by --set keeps its values."""
    from jaxmanip.cli import build_parser
    from jaxmanip.cli.plan import load_task
    from jaxmanip.cli.sweep import grid_sets
    from jaxmanip.config import SEARCH_KEYS, search_defaults
    from jaxmanip.study.points import grid

    args = build_parser().parse_args(["plan", "--search", "defaults"])
    cfg, _ = load_task(args)
    assert (cfg.planner.partial_extension, cfg.planner.slip_targets) == (0.3, 5)
    assert dataclasses.replace(cfg, planner=CFG.planner) == CFG
    plain, _ = load_task(build_parser().parse_args(["plan"]))
    assert plain == load_config()
    paper, _ = load_task(build_parser().parse_args(["plan", "--search", "paper"]))
    assert paper == CFG
    path, _ = load_task(build_parser().parse_args(["plan", "--search", "path"]))
    assert path.planner.search == "path"
    assert dataclasses.replace(path, planner=plain.planner) == plain
    sw = build_parser().parse_args(
        ["sweep", "--seeds", "2", "--out", "x.jsonl", "--search", "defaults",
         "--set", "planner.slip_targets=1,3"]
    )  # fmt: skip
    pts = grid(CFG, grid_sets(sw))
    assert [p["planner.slip_targets"] for p in pts] == [1, 3]
    for p in pts:
        assert set(p) == set(SEARCH_KEYS)
        assert all(p[k] == v for k, v in search_defaults().items() if k != "planner.slip_targets")
    assert grid_sets(build_parser().parse_args(["sweep", "--seeds", "2", "--out", "x"])) == []


def test_search_tree_owns_its_operations():
    """SearchTree: nodes enter through add_node (the root first; improved_at when a node comes
    nearer to X_goal than every node before it), edges through log_edge (REACHABLE's verdicts
    counted in iterations, drawn candidates in candidates, regrasps in neither); the edges
    owed come out goal first, then the prefix, then the re-centrings; the solution is the path
    from the root."""
    from jaxmanip.planning.search_tree import (
        EdgeKind,
        EdgeTry,
        RegraspTry,
        SearchEdge,
        SearchTree,
    )

    eye, N = np.eye(3), 2
    verdict = dict(reason=np.zeros(N, int), first_fail=np.full(N, 51))
    tr = SearchTree(seed=3, capacity=4, n_joints=2)
    assert tr.n == 0 and tr.pending_goal == 0  # X_init -> X_goal is owed first (Fig. 4 line 1)
    near = np.array([0.05, 0.1, 0.06])
    edges = [f"edge into {k}" for k in range(4)]  # stand-ins for the PathEdges
    root = tr.add_node(np.zeros(3), eye, np.zeros(2), parent=-1, mode=-1, edge=None,
                       goal_parts=np.array([0.1, 0.2, 0.12]), penalty=0.0)  # fmt: skip
    assert root == 0 and tr.n == 1 and tr.improved_at == 0
    e = SearchEdge(EdgeKind.CANDIDATE, near=0, pos=np.ones(3), rot=eye, dT=1.0, goal_parts=near,
                   draw=0)  # fmt: skip
    tr.log_edge(EdgeTry.of(e, True, **verdict))
    assert (tr.candidates, tr.iterations) == (1, 1)
    k1 = tr.add_node(e.pos, e.rot, np.ones(2), parent=0, mode=1, edge=edges[1], goal_parts=near,
                     penalty=0.0)  # fmt: skip
    assert k1 == 1 and tr.improved_at == 1  # nearer to X_goal than the root
    g = SearchEdge(EdgeKind.GOAL, near=1, pos=np.zeros(3), rot=eye, dT=1.0, goal_parts=np.zeros(3))
    tr.log_edge(EdgeTry.of(g, False, **verdict))
    tr.log_edge(RegraspTry(near=1, reachable=True, holds=np.ones(3, bool), reasons=[{}] * 3))
    assert (tr.candidates, tr.iterations) == (1, 2) and len(tr.log) == 3
    assert [r.kind for r in tr.log] == [EdgeKind.CANDIDATE, EdgeKind.GOAL, EdgeKind.REGRASP]
    tr.log_edge(EdgeTry.of(dataclasses.replace(e, near=1, draw=1), True, **verdict))
    assert tr.candidates == 2  # a node at the same rho, later, is no improvement
    k2 = tr.add_node(e.pos, e.rot, 2 * np.ones(2), parent=1, mode=3, edge=edges[2],
                     goal_parts=near, penalty=0.0)  # fmt: skip
    assert k2 == 2 and tr.improved_at == 1
    tr.supersede(1)
    assert tr.penalty[1] > tr.penalty[2] == 0.0
    assert tr.path_to(2) == [0, 1, 2] and tr.path_to(0) == [0] and tr.closest() == 1
    # the edges owed, in their order; taking one takes it off the queue
    assert tr.take_goal() == 0 and tr.take_goal() is None and tr.idle
    tr.queue_recentre(1)
    tr.queue_partial(e)
    tr.queue_goal(2)
    assert not tr.idle
    assert tr.take_goal() == 2 and tr.take_partial() is e and tr.take_recentre() == 1
    assert tr.idle and tr.take_partial() is None and tr.take_recentre() is None
    # full: the edges that would add a node are dropped, the edge to X_goal stays owed
    tr.add_node(e.pos, e.rot, np.ones(2), parent=2, mode=0, edge=edges[3], goal_parts=near,
                penalty=0.0)  # fmt: skip
    assert tr.full
    with pytest.raises(RuntimeError, match="full"):
        tr.add_node(e.pos, e.rot, np.ones(2), parent=3, mode=0, edge=None, goal_parts=near,
                    penalty=0.0)  # fmt: skip
    tr.queue_partial(e)
    tr.queue_recentre(3)
    tr.queue_goal(3)
    tr.drop_node_edges()
    assert tr.take_partial() is None and tr.take_recentre() is None and tr.take_goal() == 3
    # the solution: none while not done; the path from the root, then the goal edge
    assert not tr.done and tr.solution() == ([], [])
    tr.reach_goal(3, "goal edge")
    assert tr.done and tr.solution() == ([0, 1, 2, 3], [*edges[1:], "goal edge"])
