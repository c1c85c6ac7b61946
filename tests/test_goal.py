"""The static grasp at the goal (goal.py, `jaxmanip goal`): a held posture satisfies Newton-Euler
of the object at rest, the cones, the plates and the limits, with torques equal to Pinocchio's
static torques + J^T f; the initial pose as goal is held; an unreachable goal is not."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _oracles import PinOracle

from jaxmanip import Reason, goal_pose, initial_grasp
from jaxmanip.cli import main
from jaxmanip.config import load_config, load_model
from jaxmanip.kernels.contact import contact_state
from jaxmanip.planning.goal import goal_grasp, summary

CFG = load_config()
MODEL = load_model(CFG)
# [N] a wrench recomputed here from the planner's forces (a few N) differs from the solver's own
# by float64 rounding (~1e-15 N): the allowance where it meets the solver's threshold, 1000x.
ROUNDING = 1e-12


def _goal(angle, translation, axis=None):
    task = dataclasses.replace(
        CFG.task,
        goal_angle_deg=angle,
        goal_translation=tuple(translation),
        goal_axis=CFG.task.goal_axis if axis is None else tuple(axis),
    )
    return dataclasses.replace(CFG, task=task)


@pytest.fixture(scope="module")
def paper_goal():
    return goal_grasp(CFG, MODEL)


def _pin_static_torques(q, points, forces, gravity):
    return PinOracle(MODEL, gravity=gravity).static_torques(q, points, forces)


def test_held_postures_hold(paper_goal):
    """Every posture said to hold satisfies the statics independently of the solver."""
    g = paper_goal
    xg, Rg = (np.asarray(a) for a in goal_pose(CFG))
    held = np.nonzero(g.reason == Reason.OK)[0]
    assert g.feasible and len(held) >= 1 and g.best in held
    mu, m = CFG.contact.friction, CFG.object.mass
    weight = m * np.asarray(CFG.world.gravity)
    res_bound = CFG.solver.tol_residual * (
        np.linalg.norm(weight) + MODEL.n_fingers * CFG.contact.f_min
    )
    for k in held:
        cs = contact_state(MODEL, np.asarray(CFG.object.radii), g.q[k], xg, Rg)
        np.testing.assert_allclose(cs.gap, 0.0, atol=CFG.contact.gap_tol)
        assert np.all(np.abs(cs.uv) <= np.asarray(MODEL.plate_size)[:, :2] / 2)
        assert np.all((g.q[k] >= MODEL.lower) & (g.q[k] <= MODEL.upper))
        f, c = g.force[k], g.point[k]
        # Newton-Euler at rest: the net wrench (force, and moment over the grasp's length l)
        # is the solve's residual |S (G f - w)|, which its feasible verdict (reason OK) bounds
        # by res_tol (|S w| + F f_min), w = [-m g; 0]. The planner's settings stop at the first
        # block where that holds, so this bound (1.0e-3 N here) is the solver's accuracy.
        lever = c - xg
        length = np.sqrt(2 * np.mean(np.sum(lever**2, axis=1)) / 3)  # |G_moment|_F / |G_force|_F
        moment = np.cross(lever, f).sum(0)
        error = np.hypot(np.linalg.norm(f.sum(0) + weight), np.linalg.norm(moment) / length)
        assert error <= res_bound + ROUNDING, (k, error, res_bound)
        n = np.asarray(cs.frame)[:, :, 2]  # into the object
        f_n = np.sum(f * n, axis=1)
        f_t = np.linalg.norm(f - f_n[:, None] * n, axis=1)
        assert np.all(f_n >= CFG.contact.f_min - 1e-6)
        assert np.all(f_t <= mu * f_n + 1e-3 * (1 + f_n))
        np.testing.assert_allclose(g.margin[k], mu * f_n - f_t, atol=1e-9)
        tau = _pin_static_torques(g.q[k], c, f, CFG.world.gravity)
        np.testing.assert_allclose(g.tau[k], tau, atol=1e-8)
        assert np.all(np.abs(g.tau[k]) <= MODEL.effort)


def test_initial_pose_as_goal_is_held():
    """The goal X_init: from the unperturbed start posture the IK lands next to the initial
    grasp (whose contacts are within 1 mm of the plate centres the IK aims at), and holds."""
    g = goal_grasp(_goal(0.0, (0.0, 0.0, 0.0)), MODEL)
    k = g.names.index("initial posture, joints 1/2/3 +0/+0/+0 deg")
    assert g.reason[k] == Reason.OK
    np.testing.assert_allclose(g.q[k], initial_grasp(CFG, MODEL).q, atol=2e-3)


def test_unreachable_goal_is_not_held():
    """30 cm above the hand no plate reaches the object: every posture fails, by a geometric
    check, before any force is solved."""
    g = goal_grasp(_goal(0.0, (0.0, 0.0, 0.3)), MODEL)
    assert not g.feasible and g.best == -1
    assert set(int(r) for r in g.reason) <= {Reason.OFF_PLATE, Reason.CONTACT_LOST}
    s = summary(g, MODEL)
    assert s["feasible"] is False and s["held"] == 0 and "best" not in s
    assert sum(s["reasons"].values()) == s["starts"] == len(g.names)


def test_goal_cli(tmp_path, capsys):
    assert main(["goal"]) == 0
    out = capsys.readouterr().out
    assert "admits a static grasp" in out and "least-torque" in out
    text = (
        open(CFG.path)
        .read()
        .replace("goal_translation = [0.02, 0.02, 0.02]", "goal_translation = [0.0, 0.0, 0.3]")
    )
    text = text.replace('urdf = "hands/', f'urdf = "{CFG.hand.urdf.rsplit("/hands/", 1)[0]}/hands/')
    p = tmp_path / "far.toml"
    p.write_text(text)
    assert main(["goal", "--config", str(p)]) == 1
    assert "admits NO static grasp" in capsys.readouterr().out


def test_static_grasps_batch_matches_one_pose_at_a_time():
    """The batched check (many poses x start postures in one call) gives, pose by pose and
    start by start, the verdicts and postures of the unbatched touch IK and check (a second
    formulation: one jitted call per pair)."""
    import jax.numpy as jnp

    from jaxmanip.kernels.geometry import so3_exp
    from jaxmanip.planning.goal import _check_static, held, starts, static_grasps, touch_ik
    from jaxmanip.planning.params import params_from_config
    from jaxmanip.planning.task import task_from_config

    task = task_from_config(CFG, MODEL)
    params = params_from_config(CFG, MODEL)
    _, q_starts = starts(CFG, MODEL, task.grasp)
    q_starts = q_starts[[0, 13, 22, 31, 44]]  # 5 of the 45, the initial posture (22) among them
    rng = np.random.default_rng(3)
    poses = [(task.x0, task.R0), (task.xg, task.Rg)]
    for _ in range(2):
        axis = rng.normal(size=3)
        R = np.asarray(task.R0) @ np.asarray(so3_exp(0.9 * axis / np.linalg.norm(axis)))
        poses.append((np.asarray(task.x0) + rng.uniform(-0.03, 0.03, 3), R))
    pos = np.stack([np.asarray(p) for p, _ in poses])
    rot = np.stack([np.asarray(R) for _, R in poses])
    radii = jnp.asarray(CFG.object.radii, jnp.float64)
    q, c = static_grasps(MODEL, params, radii, q_starts, pos, rot)
    assert np.asarray(c.reason).shape == (len(poses), len(q_starts))
    for w in range(len(poses)):
        for k in range(len(q_starts)):
            q1 = touch_ik(MODEL, radii, jnp.asarray(q_starts[k]), pos[w], rot[w])
            c1 = _check_static(MODEL, params, q1, pos[w], rot[w])
            # the IK converges to ~1e-12 rad; batched and single programs round differently
            np.testing.assert_allclose(np.asarray(q)[w, k], np.asarray(q1), atol=1e-8)
            assert int(np.asarray(c.reason)[w, k]) == int(c1.reason)
    ok = held(c.reason)
    assert ok[0] and ok.dtype == bool  # the initial pose is held (the initial grasp holds it)
