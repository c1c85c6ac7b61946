"""An object beyond ellipsoids (issue 38): the Allegro hand turns a rounded cube (a
superellipsoid of exponent 4, configs/allegro_cube.toml) end to end (slow: compiles the local
planner for 16 joints): the plan passes ``jaxmanip check``, its file records the exponent,
it replays in MuJoCo against the cube's mesh within the config's tolerances, and the checker
fails it where its contacts are moved off the cube. Configs that pair flat faces with plates
are refused (tests/test_config.py covers the key's range)."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from jaxmanip.check import check_plan
from jaxmanip.config import CONFIGS_DIR, load_config, load_model
from jaxmanip.errors import ConfigError
from jaxmanip.io.planfile import plan_arrays, read_plan, write_plan
from jaxmanip.kernels.contact import contact_state
from jaxmanip.kernels.shape import ObjectShape, level
from jaxmanip.planning.grasp import initial_grasp, resolve_task
from jaxmanip.planning.planners import plan as plan_seeds
from jaxmanip.planning.poses import initial_pose

pytestmark = pytest.mark.slow
CFG = load_config(CONFIGS_DIR / "allegro_cube.toml")
SHAPE = ObjectShape(np.asarray(CFG.object.radii), CFG.object.exponent)


@pytest.fixture(scope="module")
def model():
    return load_model(CFG)


def test_plates_on_flat_faces_are_refused():
    """A plate hand (the paper's) with an exponent above 2: ConfigError naming the key."""
    cfg = load_config(CONFIGS_DIR / "yashima2004.toml")
    cfg = dataclasses.replace(cfg, object=dataclasses.replace(cfg.object, exponent=4.0))
    with pytest.raises(ConfigError, match="object.exponent"):
        from jaxmanip.config import check_against_model
        from jaxmanip.kernels.hand import load_hand

        check_against_model(cfg, load_hand(cfg.hand.urdf))


def test_initial_grasp_holds(model):
    """The grasp solve puts every sphere on the cube (zero gap, on its cap), and the forces
    hold it within the torque limits; the contacts lie on the superellipsoid (level 1), not on
    the ellipsoid of the same semi-axes."""
    g = initial_grasp(CFG, model)
    assert g.feasible and g.ik_residual < 1e-6
    assert np.all(np.abs(g.contacts.gap) < 1e-9)
    assert np.all(np.abs(g.contacts.uv) <= g.plate_half)
    assert np.all(np.abs(g.tau) <= np.asarray(model.effort))
    x, R = (np.asarray(v) for v in initial_pose(resolve_task(CFG, model)))
    local = (np.asarray(g.contacts.point) - x) @ R
    np.testing.assert_allclose(np.asarray(level(SHAPE, local)), 1.0, atol=1e-12)
    assert np.max(np.abs(np.linalg.norm(local / SHAPE.radii, axis=-1) - 1)) > 1e-3


@pytest.fixture(scope="module")
def plan(model, tmp_path_factory):
    with jax.enable_x64(True):
        (res,) = plan_seeds(CFG, model, seeds=[0])
    assert res.success
    path = tmp_path_factory.mktemp("cube") / "plan.npz"
    write_plan(path, plan_arrays(res, CFG, model))
    return read_plan(path)


def test_check_passes_and_file_records_the_shape(plan):
    assert plan.meta.model.object_exponent == CFG.object.exponent
    checks = check_plan(plan)
    assert all(c.ok for c in checks), "\n".join(c.line() for c in checks)


def test_samples_touch_the_cube(plan, model):
    """The plan's contacts are where contact_state puts them on the superellipsoid: 0 gap from
    each sphere (within gap_tol), at every tenth sample."""
    s = plan.samples
    for k in range(0, len(s.q), 10):
        cs = contact_state(model, SHAPE, s.q[k], s.object_pos[k], s.object_rot[k])
        assert np.all(np.abs(np.asarray(cs.gap)) <= CFG.contact.gap_tol)
        np.testing.assert_allclose(np.asarray(cs.point), s.contact_point[k], atol=2e-4)


def test_checker_fails_contacts_off_the_cube(plan):
    """Contacts pushed 1 mm along their normals fail the contact checks, and so does the same
    plan read as an ellipsoid of the same semi-axes (its contacts then off that surface)."""
    samples = dataclasses.replace(
        plan.samples, contact_point=plan.samples.contact_point + 1e-3 * plan.samples.contact_normal
    )
    failed = {c.name for c in check_plan(dataclasses.replace(plan, samples=samples)) if not c.ok}
    assert {"contact on plate", "contact on object"} <= failed
    cfg = dict(plan.meta.config)
    cfg["object"] = {**cfg["object"], "exponent": 2.0}
    as_ellipsoid = dataclasses.replace(plan, meta=dataclasses.replace(plan.meta, config=cfg))
    failed = {c.name for c in check_plan(as_ellipsoid) if not c.ok}
    assert "contact on object" in failed


def test_replays_within_tolerance_on_the_mesh(plan):
    import mujoco

    from jaxmanip.io.planfile import plan_model
    from jaxmanip.sim.model import build_model
    from jaxmanip.sim.runner import replay

    sim = build_model(plan, plan_model(plan)[0].replay)
    assert sim.m.geom_type[sim.object_geom] == mujoco.mjtGeom.mjGEOM_MESH
    report, _ = replay(plan)
    assert report["within"], report.get("failures", report)


@pytest.mark.parametrize(
    "radii,pose,tol", [(1.0, 0.0, 5e-5), (1.03, 0.0, 2e-3), (1.0, 0.002, 2e-3)]
)
def test_seated_cube_touches_every_sphere(plan, radii, pose, tol):
    """Re-seating under a radii or pose perturbation puts the cube against the four spheres
    (MuJoCo's distance between each sphere and the mesh): within the mesh's accuracy at the
    planned size, within 2 mm where four tips over-determine the three unknowns of the seat (a
    sphere's seat plane once passed through its centre, 12 mm off)."""
    import mujoco

    from jaxmanip.io.planfile import plan_model
    from jaxmanip.sim.model import build_model
    from jaxmanip.sim.perturbation import Perturbation
    from jaxmanip.sim.tracking import initial_state

    pert = Perturbation(radii=radii, pose=pose)
    sim = build_model(plan, plan_model(plan)[0].replay, pert)
    qpos, _ = initial_state(sim, plan, pert, np.random.default_rng(3))
    d = mujoco.MjData(sim.m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(sim.m, d)
    fromto = np.zeros(6)
    for g in sim.plate_geom:
        dist = mujoco.mj_geomDistance(sim.m, d, int(g), sim.object_geom, 0.05, fromto)
        assert abs(dist) < tol, (int(g), dist)
