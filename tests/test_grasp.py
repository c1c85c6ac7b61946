"""The initial grasp of the paper task: plates touch, contacts on the plates, forces in the
cones hold the object against gravity, torques = Pinocchio's static torques + J^T f."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from jaxmanip.cli import main
from jaxmanip.config import load_config, load_model
from jaxmanip.grasp import initial_grasp


@pytest.fixture(scope="module")
def setup():
    cfg = load_config()
    model = load_model(cfg)
    return cfg, model, initial_grasp(cfg, model)


def test_plates_touch_inside(setup):
    cfg, model, g = setup
    assert g.feasible
    np.testing.assert_allclose(g.contacts.gap, 0.0, atol=1e-8)
    assert np.all(np.abs(g.contacts.uv) <= g.plate_half)
    # near the plate centre, at the configured place (DESIGN section 1 figures)
    assert np.all(np.abs(g.contacts.uv) < 1e-3)
    r = np.hypot(g.contacts.point[:, 0], g.contacts.point[:, 1])
    np.testing.assert_allclose(r, 0.2 * np.cos(np.deg2rad(50)), atol=1e-3)
    np.testing.assert_allclose(
        g.contacts.point[:, 2], 0.3546 - 0.16 * np.sin(np.deg2rad(50)), atol=1e-3
    )
    assert np.all((g.q >= model.lower) & (g.q <= model.upper))


def test_forces_hold_object(setup):
    cfg, model, g = setup
    mu = cfg.contact.friction
    f = g.force
    assert np.all(f[:, 2] >= cfg.contact.f_min - 1e-9)
    assert np.all(np.hypot(f[:, 0], f[:, 1]) <= mu * f[:, 2] + 1e-9)
    np.testing.assert_allclose(g.margin, mu * f[:, 2] - np.hypot(f[:, 0], f[:, 1]), atol=1e-9)
    assert np.all(g.margin >= -1e-9)
    weight = cfg.object.mass * np.asarray(cfg.world.gravity)
    np.testing.assert_allclose(g.force_world.sum(0) + weight, 0.0, atol=1e-6)
    x0 = np.asarray(cfg.task.init_position)
    moment = np.cross(g.contacts.point - x0, g.force_world).sum(0)
    np.testing.assert_allclose(moment, 0.0, atol=1e-6)


def test_torques_match_pinocchio(setup):
    cfg, model, g = setup
    pm = pin.buildModelFromUrdf(model.urdf_path)
    pm.gravity.linear = np.asarray(cfg.world.gravity)
    data = pm.createData()
    qp = np.zeros(pm.nq)
    idx = {}
    for j, name in enumerate(model.joint_names):
        jid = pm.getJointId(name)
        idx[j] = pm.joints[jid].idx_q
        qp[idx[j]] = g.q[j]
    g_pin = pin.computeGeneralizedGravity(pm, data, qp)
    pin.computeJointJacobians(pm, data, qp)
    pin.updateFramePlacements(pm, data)
    tau = g_pin.copy()
    for i, leaf in enumerate(model.leaf):
        jid = pm.getJointId(model.joint_names[leaf])
        Jw = pin.getJointJacobian(pm, data, jid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        # shift the linear part from the joint origin to the contact point
        r = g.contacts.point[i] - data.oMi[jid].translation
        Jv = Jw[:3] - np.cross(r, Jw[3:].T).T
        tau += Jv.T @ g.force_world[i]
    perm = np.array([idx[j] for j in range(model.n_joints)])
    np.testing.assert_allclose(g.tau, tau[perm], atol=1e-9)
    np.testing.assert_allclose(g.gravity_tau, g_pin[perm], atol=1e-9)
    assert np.all(np.abs(g.tau) <= model.effort)


def test_grasp_cli(capsys):
    assert main(["grasp"]) == 0
    out = capsys.readouterr().out
    for fragment in (
        "joint angles",
        "f1_joint2",
        "holding forces",
        "cone margin",
        "joint torques",
        "FEASIBLE",
    ):
        assert fragment in out
