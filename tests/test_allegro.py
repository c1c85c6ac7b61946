"""The Allegro hand (issue 38): a real hand's URDF with fixed joints and round fingertips plans
its reference task end to end (slow: compiles the local planner for 16 joints and 15 modes),
and the plan passes ``jaxmanip check``, replays in MuJoCo within the config's tolerances and
fails the checker where its contacts are moved off the spheres."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from jaxmanip.check import check_plan
from jaxmanip.config import CONFIGS_DIR, load_config, load_model
from jaxmanip.io.planfile import plan_arrays, read_plan, write_plan
from jaxmanip.kernels.contact import contact_state
from jaxmanip.kernels.hand import load_hand
from jaxmanip.planning.grasp import initial_grasp
from jaxmanip.planning.planners import plan as plan_seeds

pytestmark = pytest.mark.slow
CFG = load_config(CONFIGS_DIR / "allegro.toml")
SEED = 0


@pytest.fixture(scope="module")
def model():
    return load_model(CFG)


def test_the_urdf_as_read(model):
    """16 revolute joints of the file (its 4 fixed tip joints welded), four round tips of the
    URDF's 12 mm spheres at the tip links' origins, and the config's torque limit and caps."""
    raw = load_hand(CFG.hand.urdf)
    assert (model.n_joints, model.n_fingers) == (16, 4)
    assert model.round_tips == (True,) * 4
    np.testing.assert_array_equal(model.tip_radius, 0.012)
    np.testing.assert_array_equal(raw.effort, 15.0)  # the URDF's
    np.testing.assert_array_equal(model.effort, CFG.hand.effort)  # the config's
    np.testing.assert_allclose(model.tip_cap, np.radians(CFG.hand.tip_cap_deg))
    axis = np.asarray(CFG.hand.tip_axis) / np.linalg.norm(CFG.hand.tip_axis)
    np.testing.assert_allclose(np.asarray(model.plate_R)[:, :, 2], np.tile(axis, (4, 1)))
    # the tip link hangs 26.7 mm (42.3 mm on the thumb) beyond the distal joint's link origin
    np.testing.assert_allclose(np.asarray(model.plate_p)[:, 2], [0.0267] * 3 + [0.0423])
    # each distal body carries its tip link's mass (0.0168 kg), welded by the fixed joint
    np.testing.assert_allclose(model.mass[[3, 7, 11]], 0.0096 + 0.0168)


@pytest.mark.parametrize("name", ["allegro.toml", "allegro_long.toml"])
def test_initial_grasp_holds(name):
    """Both Allegro configs (the second a long object): the grasp solve finds the object's
    centre, the IK touches every sphere, the forces hold the object within the torque limits."""
    cfg = load_config(CONFIGS_DIR / name)
    model = load_model(cfg)
    g = initial_grasp(cfg, model)
    assert g.feasible and g.ik_residual < 1e-6
    assert np.all(np.abs(g.contacts.gap) < 1e-9)
    assert np.all(g.force[:, 2] >= cfg.contact.f_min * (1 - 1e-9))
    assert np.all(np.abs(g.tau) <= np.asarray(model.effort))
    # every contact on its usable cap
    assert np.all(np.abs(g.contacts.uv) <= g.plate_half)


@pytest.fixture(scope="module")
def result(model):
    with jax.enable_x64(True):
        (res,) = plan_seeds(CFG, model, seeds=[SEED])
    return res


def test_plans(result):
    assert result.success
    assert all(len(s) == 4 and "F" not in s for s in result.mode_sequence)
    np.testing.assert_allclose(result.path[-1].object_pos[-1], result.goal_pos, atol=1e-12)
    np.testing.assert_allclose(result.path[-1].object_rot[-1], result.goal_rot, atol=1e-12)


@pytest.fixture(scope="module")
def plan(result, model, tmp_path_factory):
    path = tmp_path_factory.mktemp("allegro") / "plan.npz"
    write_plan(path, plan_arrays(result, CFG, model))
    return read_plan(path)


def test_check_passes(plan):
    checks = check_plan(plan)
    assert all(c.ok for c in checks), "\n".join(c.line() for c in checks)


def test_samples_touch_the_spheres(plan, model):
    """The plan's contacts are where contact_state puts them: on the object and 0 gap from
    each sphere (within gap_tol), at every sample."""
    s = plan.samples
    radii = np.asarray(CFG.object.radii)
    for k in range(0, len(s.q), 10):
        cs = contact_state(model, radii, s.q[k], s.object_pos[k], s.object_rot[k])
        assert np.all(np.abs(np.asarray(cs.gap)) <= CFG.contact.gap_tol)
        np.testing.assert_allclose(np.asarray(cs.point), s.contact_point[k], atol=2e-4)


def test_checker_fails_contacts_off_the_spheres(plan):
    """The same plan with its contact points pushed 1 mm along their normals (off the sphere
    and off the object) fails the contact checks: the checker reads sphere geometry."""
    samples = dataclasses.replace(
        plan.samples, contact_point=plan.samples.contact_point + 1e-3 * plan.samples.contact_normal
    )
    bad = dataclasses.replace(plan, samples=samples)
    failed = {c.name for c in check_plan(bad) if not c.ok}
    assert {"contact on plate", "contact on object"} <= failed


def test_replays_within_tolerance(plan):
    from jaxmanip.sim.runner import replay

    report, _ = replay(plan)
    assert report["within"], report.get("failures", report)
