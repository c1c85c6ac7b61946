"""Object-level feedback in the replay (jaxmanip/sim/feedback.py, ``replay.feedback``).

Oracles: the rotation helpers against jaxmanip's own SO(3) kernels; the object reference against
the plan's samples and finite differences of itself; the corrective torques against the wrench
they stand for (each finger's contact force recovered from its torques through its own Jacobian
sums to the commanded wrench); and the physics: under a heavier object the feedback holds it
nearer its planned pose than the joint servos alone.
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest
from _planner_cases import CFG
from hypothesis import given, settings
from hypothesis import strategies as st

mujoco = pytest.importorskip("mujoco")

from test_replay import _grasp_plan  # noqa: E402

from jaxmanip import sim as rp  # noqa: E402
from jaxmanip.kernels import geometry  # noqa: E402
from jaxmanip.sim.feedback import (  # noqa: E402
    ObjectGains,
    _so3_exp,
    _so3_log,
    feedback_torques,
    object_reference,
)

rotvec = st.lists(st.floats(-1.8, 1.8), min_size=3, max_size=3).map(np.asarray)


@given(w=rotvec)
def test_so3_helpers_agree_with_the_kernels(w):
    R = np.asarray(geometry.so3_exp(jnp.asarray(w, jnp.float64)))
    np.testing.assert_allclose(_so3_exp(w), R, atol=1e-12)
    np.testing.assert_allclose(_so3_log(R), w, atol=1e-9)


def _samples(ws, xs, ts):
    rot = np.stack([_so3_exp(np.asarray(w)) for w in ws])
    return SimpleNamespace(samples=SimpleNamespace(t=np.asarray(ts), object_pos=np.asarray(xs),
                                                   object_rot=rot))  # fmt: skip


@settings(max_examples=30, deadline=None)
@given(
    ws=st.lists(rotvec, min_size=3, max_size=3),
    xs=st.lists(st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3), min_size=3, max_size=3),
    h=st.floats(0.2, 1.0),
)
def test_object_reference_meets_the_samples_and_its_own_derivative(ws, xs, h):
    """At the samples the reference is the plan's pose; in between its velocity and angular
    velocity are the finite differences of its pose (the rotation's in the world frame)."""
    ts = [0.0, h, 2 * h]
    plan = _samples(ws, xs, ts)
    ref = object_reference(plan, np.array(ts[:2]))
    np.testing.assert_allclose(ref.pos, np.asarray(xs)[:2], atol=1e-12)
    np.testing.assert_allclose(ref.rot, plan.samples.object_rot[:2], atol=1e-9)
    dt = 1e-6
    t = np.array([0.3 * h, 0.3 * h + dt])
    r = object_reference(plan, t)
    np.testing.assert_allclose(r.vel[0], (r.pos[1] - r.pos[0]) / dt, rtol=1e-6, atol=1e-8)
    w_fd = _so3_log(r.rot[1] @ r.rot[0].T) / dt
    np.testing.assert_allclose(r.omega[0], w_fd, rtol=1e-4, atol=1e-5)


@pytest.fixture(scope="module")
def held():
    """The initial grasp held still (one RRR edge), its MuJoCo model and a state at its start."""
    plan = _grasp_plan(1.0)
    sim = rp.build_model(plan, CFG.replay)
    d = mujoco.MjData(sim.m)
    d.qpos[:], d.qvel[:] = rp.initial_state(sim, plan, rp.Perturbation(), None)
    mujoco.mj_forward(sim.m, d)
    return plan, sim, d


def test_no_error_no_correction(held):
    plan, sim, d = held
    ref = object_reference(plan, np.zeros(1))
    g = ObjectGains.of(plan, 20.0)
    pts = plan.samples.contact_point[0]
    F = len(pts)
    tau = feedback_torques(sim, d, ref, 0, g, pts, np.ones(F, bool), np.zeros((3, sim.m.nv)))
    np.testing.assert_allclose(tau, 0.0, atol=1e-9)
    none = feedback_torques(sim, d, ref, 0, g, pts, np.zeros(F, bool), np.zeros((3, sim.m.nv)))
    np.testing.assert_array_equal(none, 0.0)


@given(shift=st.lists(st.floats(-0.005, 0.005), min_size=3, max_size=3),
       turn=st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3))  # fmt: skip
@settings(max_examples=20, deadline=None)
def test_corrective_torques_stand_for_the_commanded_wrench(held, shift, turn):
    """Each finger's force, recovered from its three joint torques through its own point
    Jacobian at the contact, sums (with its moment) to M (omega^2 e) for a pose error e."""
    plan, sim, d = held
    x, R = plan.samples.object_pos[0], plan.samples.object_rot[0]
    ref = dataclasses.replace(
        object_reference(plan, np.zeros(1)),
        pos=(x + np.asarray(shift))[None],
        rot=(_so3_exp(np.asarray(turn)) @ R)[None],
    )
    g = ObjectGains.of(plan, 20.0)
    pts = plan.samples.contact_point[0]
    F = len(pts)
    jac = np.zeros((3, sim.m.nv))
    tau = feedback_torques(sim, d, ref, 0, g, pts, np.ones(F, bool), jac)
    per = len(tau) // F
    force, moment = np.zeros(3), np.zeros(3)
    for i in range(F):
        mujoco.mj_jac(sim.m, d, jac, None, pts[i], int(sim.finger_body[i]))
        cols = sim.hand_dof[i * per : (i + 1) * per]
        f = np.linalg.solve(jac[:, cols].T, tau[i * per : (i + 1) * per])
        force += f
        moment += np.cross(pts[i] - x, f)
    om2 = g.omega**2
    np.testing.assert_allclose(force, g.mass * om2 * np.asarray(shift), atol=1e-8)
    expected = R @ g.inertia @ R.T @ (om2 * np.asarray(turn))
    np.testing.assert_allclose(moment, expected, atol=1e-8)


def test_object_feedback_holds_a_heavier_object_nearer(held):
    """Soft joint servos and an object 50 % heavier than planned: the object sags; with the
    object feedback it stays nearer the planned pose (open loop is reported as it is)."""
    plan = _grasp_plan(1.0)
    soft = dataclasses.replace(CFG.replay, kp=25.0)
    heavy = rp.Perturbation(mass=1.5)
    open_loop, _ = rp.replay(plan, soft, heavy)
    closed, _ = rp.replay(plan, dataclasses.replace(soft, feedback="object",
                                                    object_bandwidth=100.0), heavy)  # fmt: skip
    assert open_loop["feedback"] == "none" and closed["feedback"] == "object"
    assert closed["pos_err_final"] < 0.5 * open_loop["pos_err_final"]


def test_replay_command_names_the_feedback_mode(tmp_path):
    """`jaxmanip replay --feedback object` runs with it and says so; a mode it does not know is
    refused in one line (exit 2)."""
    import json

    from _planner_cases import one_line_error, run_cli
    from test_replay import _counts, _grasp_arrays

    from jaxmanip.io.planfile import write_plan

    arr = _grasp_arrays(1.0)
    arr["meta"] = np.array(json.dumps({**arr["meta"], **_counts()}))
    path = tmp_path / "held.npz"
    write_plan(path, arr)
    r = run_cli(["replay", str(path), "--feedback", "object"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "replay with object feedback: within tolerance" in r.stdout
    plain = run_cli(["replay", str(path)])
    assert plain.returncode == 0 and "replay: within tolerance" in plain.stdout
    assert "--feedback" in one_line_error(run_cli(["replay", str(path), "--feedback", "pose"]))
