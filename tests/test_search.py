"""The search's own kernels (tree.py): candidate sampling with its options, nearest node and
RRT-style steering, and the random-goal tasks (tasks.py). Fast: no planner is compiled."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxmanip.config import load_config
from jaxmanip.errors import ConfigError
from jaxmanip.kernels import geometry
from jaxmanip.planning.tree import nearest_and_steer, sample_candidate, search_task
from jaxmanip.study.tasks import goal_task, random_goals, with_overrides

CFG = load_config()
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
        pos, rot, dT, goal_biased = sample(3, index, task)
        key = jax.random.fold_in(jax.random.PRNGKey(3), index)
        p_ref, R_ref = geometry.sample_subgoal(
            key, task.mid, task.radius, task.R0, task.angle_range
        )
        # the same draws (compiled and eager arithmetic differ in the last bit only)
        np.testing.assert_allclose(pos, p_ref, rtol=0, atol=1e-15)
        np.testing.assert_allclose(rot, R_ref, rtol=0, atol=1e-15)
        assert float(dT) == CFG.trajectory.dT and not bool(goal_biased)


def test_goal_bias_frequency():
    task = _task(goal_bias=0.25)
    draws = [sample(0, i, task) for i in range(400)]
    hits = [bool(d[3]) for d in draws]
    assert 0.18 < np.mean(hits) < 0.32  # binomial(400, 0.25): 7 sigma
    assert all(bool(d[3]) for d in (sample(0, i, _task(goal_bias=1.0)) for i in range(10)))
    # the random pose is drawn all the same (the paper's draw from the same key)
    np.testing.assert_allclose(draws[0][0], sample(0, 0, _task())[0], rtol=0, atol=1e-15)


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
    for k in range(5):
        near, p_new, R_new, goal, reached, _ = steer(pos, rot, 5, p, R, task, True, blocked)
        assert bool(goal) and bool(reached) and int(near) == order[k]
        np.testing.assert_array_equal(p_new, task.xg)
        np.testing.assert_array_equal(R_new, task.Rg)
        blocked[int(near)] = True
    near, p_new, R_new, goal, _, _ = steer(pos, rot, 5, p, R, task, True, blocked)
    assert not bool(goal)
    np.testing.assert_array_equal(p_new, p)
    rho = np.asarray(geometry.rho(pos[:5], rot[:5], p, R, 1.0, 0.1))
    assert int(near) == int(np.argmin(rho))  # blocking concerns goal-biased candidates only


def test_geodesic_sampling_stays_near_the_geodesic():
    """Orientations are R_c exp(phi k) with R_c on the init -> goal geodesic and |phi| <= the
    range: each is within the range of some point of the geodesic."""
    task = _task(sampling="geodesic", angle_range_deg=10.0)
    xi = geometry.so3_log(task.R0.T @ task.Rg)
    on_geo = jnp.stack([task.R0 @ geometry.so3_exp(s * xi) for s in jnp.linspace(0, 1, 201)])
    for i in range(30):
        _, rot, _, _ = sample(1, i, task)
        ang = geometry.rotation_angle(on_geo, jnp.broadcast_to(rot, on_geo.shape))
        assert float(jnp.min(ang)) <= math.radians(10.0) + 2e-3
    # the paper's sampling with the same range stays near R_init instead; the goal is 30 deg away
    far = [
        float(geometry.rotation_angle(task.Rg, sample(1, i, _task(angle_range_deg=10.0))[1]))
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
    near, p_new, R_new, goal, reached, goal_parts = steer(pos, rot, n, p, R, task)
    assert not bool(goal)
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
    near = int(steer(pos, rot, n, p, R, task, False, None, penalty)[0])
    rho = np.asarray(geometry.rho(pos[:n], rot[:n], p, R, task.w_p, task.w_phi))
    score = rho + penalty[:n]
    assert score[near] <= score.min() + 1e-15
    zero = int(steer(pos, rot, n, p, R, task, False, None, np.zeros(pos.shape[0]))[0])
    assert zero == int(steer(pos, rot, n, p, R, task)[0]) == int(np.argmin(rho))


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
    """A config without the search keys (SEARCH_KEYS) loads with PlannerSection's defaults:
    partial extension at 0.3 and 5 slip targets (the best search bench_goals measured), the
    rest the paper's algorithm; the shipped paper config names the paper's value of each."""
    from jaxmanip.config import SEARCH_KEYS, search_defaults

    names = tuple(k.split(".")[1] for k in SEARCH_KEYS)
    assert {"steer_step", "goal_bias", "partial_extension", "slip_targets"} <= set(names)
    text = (CFG.path and open(CFG.path).read()).splitlines()
    kept = [ln for ln in text if not ln.startswith(tuple(n + " " for n in names))]
    assert len(text) - len(kept) == len(names)  # the paper config names every one
    kept = [
        ln.replace('urdf = "hands/', f'urdf = "{CFG.hand.urdf.rsplit("/hands/", 1)[0]}/hands/')
        for ln in kept
    ]
    p = tmp_path / "old.toml"
    p.write_text("\n".join(kept) + "\n")
    cfg = load_config(p)
    assert (cfg.planner.partial_extension, cfg.planner.slip_targets) == (0.3, 5)
    assert (cfg.planner.steer_step, cfg.planner.goal_bias) == (0.0, 0.0)
    assert (cfg.planner.sampling, cfg.planner.connect_radius) == ("paper", 0.0)
    assert cfg.planner.stall_candidates == 0 and cfg.planner.margin_weight == 0.0
    # the paper's config: the paper's algorithm, explicitly, in every search key
    from jaxmanip.config import PAPER_SEARCH, config_value

    assert set(PAPER_SEARCH) == set(SEARCH_KEYS)
    assert {k: config_value(CFG, k) for k in SEARCH_KEYS} == PAPER_SEARCH
    assert any(search_defaults()[k] != v for k, v in PAPER_SEARCH.items())


def test_old_plan_files_keep_the_papers_search():
    """A plan file whose meta config predates the search keys was planned with the paper's
    search: reading its config gives PAPER_SEARCH, not the new defaults."""
    from jaxmanip.config import PAPER_SEARCH, SEARCH_KEYS, config_value
    from jaxmanip.io.planfile import plan_model

    data = CFG.to_dict()
    for k in SEARCH_KEYS:
        data["planner"].pop(k.split(".")[1])
    cfg, _ = plan_model({"meta": {"config": data, "model": {"urdf": CFG.hand.urdf}}})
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
    assert plain == CFG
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
