"""Finger gaiting end to end (issue 23): a rotation the four-finger hand plans only with regrasps.

One planner of configs/yashima4f.toml (gaiting on, the search keys at their defaults, 40
candidates), one goal of 82 deg (random_goals(6, seed=11, angle_deg=(60, 120))[1], planner seed
1): with ``planner.regrasp_margin = 0`` no regrasp is ever tried and the budget runs out; at the
config's 0.3 the tree relocates fingers and reaches the goal. The plan passes every check of
``jaxmanip check`` and replays in MuJoCo within the ``[replay]`` tolerances, every touchdown
making its contact again.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jaxmanip.config import load_config, load_model, search_defaults
from jaxmanip.kernels.contact import LIFTED
from jaxmanip.planning.search_tree import EdgeKind
from jaxmanip.study.tasks import goal_task, random_goals, with_overrides

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs():
    from jaxmanip import Planner

    base = load_config(ROOT / "configs" / "yashima4f.toml")
    assert base.planner.gaiting and base.planner.regrasp_margin == 0.3
    base = with_overrides(base, {**search_defaults(), "planner.max_iterations": 40})
    goal = random_goals(6, seed=11, angle_deg=(60.0, 120.0))[1]
    cfg = goal_task(base, goal)
    model = load_model(cfg)
    planner = Planner(cfg, model)
    out = {}
    for margin in (0.0, 0.3):
        planner.set_task(with_overrides(cfg, {"planner.regrasp_margin": margin}))
        (out[margin],) = planner.run([1], explain=False)
    return planner, model, out


def test_without_regrasps_the_budget_runs_out(runs):
    _, _, out = runs
    r = out[0.0]
    assert not r.success and r.stop == "max_iterations"
    assert r.tried(EdgeKind.REGRASP) == [] and r.relocations == 0


def test_with_regrasps_the_goal_is_reached(runs):
    _, model, out = runs
    r = out[0.3]
    assert r.success and r.relocations >= 1
    regrasp_edges = [e for e in r.path if np.any(e.mode == LIFTED)]
    assert len(regrasp_edges) == r.relocations
    for e in regrasp_edges:
        assert np.sum(e.mode == LIFTED) == 1 and np.all(e.mode[e.mode != LIFTED] == 0)
    assert any("F" in name for name in r.mode_sequence)
    made = [
        t for t in r.tried(EdgeKind.REGRASP) if t.node >= 0
    ]  # a feasible regrasp that raised the margin
    assert made and all(t.reachable and t.finger >= 0 for t in made)
    assert {int(k) for k in r.path_nodes} & {t.node for t in made}  # the path goes through them


def test_the_plan_passes_check_and_replays(runs, tmp_path):
    from jaxmanip import check_plan, plan_arrays, read_plan, sim, write_plan

    planner, model, out = runs
    path = tmp_path / "plan.npz"
    write_plan(path, plan_arrays(out[0.3], planner.cfg, model))
    plan = read_plan(path)
    assert plan.meta.relocations == out[0.3].relocations
    failed = [f"{c.name}: {c.detail}" for c in check_plan(plan) if not c.ok]
    assert not failed, failed
    rep, _ = sim.replay(plan)
    assert rep["within"], rep["failures"]
    assert rep["touchdowns"] == rep["regrasps"] == out[0.3].relocations
    assert not rep["touchdowns_missed"]
