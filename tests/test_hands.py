"""Other hands (issue 10): the four-finger hand of ``configs/yashima4f.toml`` plans end to end
(slow: compiles the local planner for its 15 modes). The paper's goal, rotations sampled within
+-45 deg (as in ``_planner_cases``), one seed; the plan file it writes re-verifies, the
clearance between neighbouring plates (90 deg apart) included."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _planner_cases import CFG4, SEED4

from jaxmanip.check import check_plan
from jaxmanip.config import load_model
from jaxmanip.io.planfile import plan_arrays, read_plan, write_plan
from jaxmanip.kernels.collision import rect_distance
from jaxmanip.kernels.contact import admissible_modes, mode_name
from jaxmanip.kernels.geometry import so3_exp
from jaxmanip.planning.grasp import initial_grasp

pytestmark = pytest.mark.slow
SEED = SEED4
ROUNDING = 1e-12  # [N] float64 rounding of sums of a few forces of a few N (~1e-15), 1000x
CFG = CFG4


@pytest.fixture(scope="module")
def model():
    return load_model(CFG)


def test_four_fingers_fifteen_modes(model):
    assert model.n_fingers == 4 and model.n_joints == 12
    assert [len(j) for j in model.finger_joints] == [3, 3, 3, 3]
    modes = admissible_modes(model.n_fingers, model.n_joints)
    # eq. 19 by brute force: 6 <= 3 n_R + n_S <= 12 with n_R + n_S = 4
    want = [
        m
        for m in itertools.product((0, 1), repeat=4)
        if 6 <= 3 * (4 - sum(m)) + sum(m) <= model.n_joints
    ]
    assert modes.shape == (15, 4) and len(want) == 15
    assert sorted(map(tuple, modes.tolist())) == sorted(want)
    assert "SSSS" not in {mode_name(m) for m in modes}  # 3 n_R + n_S = 4 < 6


def test_initial_grasp_holds(model):
    g = initial_grasp(CFG, model)
    assert g.feasible and g.ik_residual < 1e-3
    assert np.all(g.force[:, 2] >= CFG.contact.f_min) and np.all(g.margin > 0)
    # The net force's error is within the solve's wrench residual (its force rows), which the
    # feasible verdict bounds by res_tol (|w| + F f_min): the solver's stated accuracy (all
    # steps run, measured 2e-15 N), up to float64 rounding (ROUNDING [N]).
    weight = CFG.object.mass * np.asarray(CFG.world.gravity)
    assert np.linalg.norm(g.force_world.sum(0) + weight) <= g.residual + ROUNDING
    F = model.n_fingers
    assert g.residual <= CFG.solver.tol_residual * (np.linalg.norm(weight) + F * CFG.contact.f_min)
    assert np.all(np.abs(g.tau) <= np.asarray(model.effort))


def test_rect_distance_against_dense_samples():
    """The planner's exact plate-plate distance (the point samples on the plates missed plates of
    neighbouring fingers of this hand passing through each other) against dense grids: never
    above the grids' least distance, below it by less than the grid spacing; parallel plates
    and crossing plates (distance 0) included."""
    rng = np.random.default_rng(7)
    f = jax.jit(rect_distance)
    n = 30
    u = np.linspace(-1.0, 1.0, n)
    UV = np.stack(np.meshgrid(u, u), -1).reshape(-1, 2)
    zeros = 0
    for i in range(80):
        c = rng.normal(size=(2, 3)) * 0.08
        Ra = np.asarray(so3_exp(jnp.asarray(rng.normal(size=3) * 2.0)))
        Rb = Ra if i % 6 == 0 else np.asarray(so3_exp(jnp.asarray(rng.normal(size=3) * 2.0)))
        h = rng.uniform(0.01, 0.1, size=(2, 2))
        d = float(f(*(jnp.asarray(a) for a in (c[0], Ra.T, h[0], c[1], Rb.T, h[1]))))
        A = c[0] + (UV * h[0]) @ Ra.T[:2]
        B = c[1] + (UV * h[1]) @ Rb.T[:2]
        dense = np.sqrt(((A[:, None] - B[None]) ** 2).sum(-1)).min()
        spacing = 2 * h.max() / (n - 1)
        assert d <= dense + 1e-12 and dense - d <= 1.5 * spacing, (i, d, dense)
        zeros += d == 0.0
    assert 0 < zeros < 80  # both crossing and separate pairs were drawn


@pytest.fixture(scope="module")
def result(four_finger_run):
    """The plan of seed SEED (Planner(CFG, model, batch=1).run([SEED])): made once per session
    (tests/conftest.py), tests/test_check_lifted.py plans on it too."""
    return four_finger_run[1]


def test_plans(result, model):
    assert result.success and result.seed == SEED
    assert 1 <= result.candidates <= CFG.planner.max_iterations
    assert np.asarray(result.modes).shape == (15, 4)
    seq = result.mode_sequence
    admissible = {mode_name(m) for m in admissible_modes(model.n_fingers, model.n_joints)}
    assert result.edges == len(result.path) == len(seq) >= 1
    assert all(len(s) == 4 and s in admissible for s in seq)
    assert result.switches == sum(a != b for a, b in zip(seq[:-1], seq[1:], strict=True))
    for a, b in zip(result.path[:-1], result.path[1:], strict=True):
        np.testing.assert_allclose(a.q[-1], b.q[0], atol=1e-12)
    np.testing.assert_allclose(result.path[-1].object_pos[-1], result.goal_pos, atol=1e-12)
    np.testing.assert_allclose(result.path[-1].object_rot[-1], result.goal_rot, atol=1e-12)


@pytest.fixture(scope="module")
def plan(result, model, tmp_path_factory):
    path = tmp_path_factory.mktemp("plan4f") / "plan.npz"
    write_plan(path, plan_arrays(result, CFG, model))
    return read_plan(path)


def test_plan_file(plan, result, model):
    K = sum(e.t.shape[0] for e in result.path)
    E, F, J = len(result.path), model.n_fingers, model.n_joints
    assert (F, J) == (4, 12)
    assert plan.samples.q.shape == (K, J) and plan.samples.tau.shape == (K, J)
    assert plan.samples.contact_force.shape == (K, F, 3) and plan.edges.mode.shape == (E, F)
    assert (plan.n_fingers, plan.n_joints, len(plan.edges), len(plan.nodes)) == (F, J, E, E + 1)
    assert plan.meta.mode_sequence == result.mode_sequence
    assert "yashima4f" in plan.meta.model.urdf_xml
    for e, edge in enumerate(result.path):
        np.testing.assert_array_equal(plan.edge_samples(e).q, edge.q)


def test_plan_file_round_trips(plan, result, model):
    """The read plan gives the planner's arrays back exactly: every array (dtype included) and
    the meta's JSON string, its tree included."""
    want = plan_arrays(result, CFG, model)
    back = plan.to_arrays()
    assert set(back) == set(want)
    for k, v in want.items():
        if k != "meta":
            assert back[k].dtype == v.dtype and np.array_equal(back[k], v, equal_nan=True), k
    assert str(back["meta"]) == str(want["meta"])


def test_check_passes(plan):
    checks = check_plan(plan)
    assert len(checks) >= 12 and "clearance" in {c.name for c in checks}
    assert all(c.ok for c in checks), "\n".join(c.line() for c in checks)
