"""``jaxmanip check`` on plans with a regrasp edge (finger gaiting, docs/design.md "Lifted
fingers"; docs/checking.md "Regrasp edges"): a lifted
finger (mode code 2, "F") carries no force, has no contact between its edge's ends (NaN there)
and touches down where the next edge starts, the object at rest meanwhile.

A plan of the four-finger hand (``configs/yashima4f.toml``, as tests/test_hands.py plans it)
gets a synthetic regrasp edge inserted at one of its nodes (:func:`insert_regrasp`): one finger
lifts off in joint space along a smooth bump and comes back to the same posture, the three others
hold the object with the static forces of the least-torque solve that leaves the lifted finger
out, and the torques are eq. (11)'s at every sample. check passes on it; each corrupted copy fails
the check meant to see the corruption (slow: the plan compiles the local planner's 15 modes)."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _planner_cases import CFG4

from jaxmanip import Plan
from jaxmanip.check import TOL, check_plan
from jaxmanip.io.planfile import as_plan, plan_arrays, plan_model
from jaxmanip.kernels import dynamics, ellipsoid
from jaxmanip.kernels.collision import plate_object_gap
from jaxmanip.kernels.contact import LIFTED, contact_state, grasp_map, hand_jacobian, mode_name
from jaxmanip.kernels.friction import solve_forces
from jaxmanip.planning.params import solver_settings
from jaxmanip.planning.path import switches

pytestmark = pytest.mark.slow
LIFT_RAD = 0.1  # the lifted finger's second joint's excursion: its plate ~1 cm off the object
DURATION = 1.0  # [s] of the regrasp edge
STEPS = 51

CFG = CFG4


# ----------------------------------------------------------------------------- the regrasp edge


def bump(s):
    """b(s) = 16 s^2 (1 - s)^2 on s in [0, 1] and its first two derivatives: 0 -> 1 -> 0, with
    zero rate at both ends (the finger at rest where it lifts off and where it touches down)."""
    b = 16 * s**2 * (1 - s) ** 2
    db = 32 * s * (1 - s) * (1 - 2 * s)
    ddb = 32 * (1 - 6 * s + 6 * s**2)
    return b, db, ddb


def _lift_direction(model, radii, q, x, R, finger) -> float:
    """+1 or -1: the sign of the change of the finger's second joint that opens the plate's gap
    to the object (:func:`jaxmanip.kernels.collision.plate_object_gap`)."""
    joint = model.finger_joints[finger][1]

    def gap(d):
        qq = q.at[joint].add(d)
        cs = contact_state(model, radii, qq, x, R)
        return float(plate_object_gap(model, radii, x, R, cs.link_R, cs.link_p)[finger])

    return 1.0 if gap(LIFT_RAD) > gap(-LIFT_RAD) else -1.0


def _static_forces(cfg, model, q, x, R, finger):
    """(F, 3) contact-frame forces holding the object still at (x, R) with the hand at q, every
    contact rolling, ``finger`` left out (its columns of G and rows of J zeroed, its force set to
    0), or None where the others cannot hold it; the contact state and J (3F, J) with the
    finger's rows zeroed: the least-torque solve of eqs. (6, 10, 11) at rest."""
    dt = jnp.float64
    radii = jnp.asarray(cfg.object.radii, dt)
    cs = contact_state(model, radii, q, x, R)
    F = model.n_fingers
    keep = jnp.asarray(np.repeat(np.arange(F) != finger, 3), dt)
    G = grasp_map(cs.point, cs.frame, x) * keep[None, :]
    J = hand_jacobian(model, cs) * keep[:, None]
    z = jnp.zeros(3, dt)
    mass = jnp.asarray(cfg.object.mass, dt)
    g = jnp.asarray(cfg.world.gravity, dt)
    w = dynamics.object_wrench(mass, ellipsoid.inertia(radii, mass), R, z, z, z, g)
    tau0 = dynamics.inverse_dynamics(model, q, jnp.zeros_like(q), jnp.zeros_like(q), g)
    W = jnp.asarray(cfg.cost.torque_weights, dt)
    sol = solve_forces(
        G, w, J, tau0, W, jnp.zeros(F, bool), jnp.zeros((F, 2), dt), solver_settings(cfg)
    )
    f = np.array(sol.f).reshape(F, 3)
    f[finger] = 0.0
    return (f if bool(sol.feasible) else None), cs, np.asarray(J)


def regrasp_site(plan: Plan) -> tuple[int, int]:
    """(edge position, finger) of the first regrasp the plan's nodes admit: node 1 first (after
    the first edge), then the others, the first finger without which the others hold the object
    there (:func:`_static_forces`)."""
    cfg, model = plan_model(plan)
    E, smp = len(plan.edges), plan.samples
    for at in [*range(1, E), 0]:
        k = plan.edges.samples(at).start
        with jax.enable_x64(True):
            q, x, R = (jnp.asarray(a[k]) for a in (smp.q, smp.object_pos, smp.object_rot))
            for finger in range(model.n_fingers):
                if _static_forces(cfg, model, q, x, R, finger)[0] is not None:
                    return at, finger
    raise AssertionError("no node of the plan is held without one of its fingers")


def regrasp_edge(plan: Plan, k: int, finger: int) -> dict:
    """The samples (plan file keys, STEPS each, t from 0) of a regrasp edge at the state of
    sample k: the object at rest, ``finger`` lifted along ``q_A + b(s) (q_lift - q_A)``
    (:func:`bump`) and back, the others holding with :func:`_static_forces`."""
    cfg, model = plan_model(plan)
    smp = plan.samples
    with jax.enable_x64(True):
        q_A, x, R = (jnp.asarray(a[k]) for a in (smp.q, smp.object_pos, smp.object_rot))
        radii = jnp.asarray(cfg.object.radii)
        dq = np.zeros(model.n_joints)
        dq[model.finger_joints[finger][1]] = LIFT_RAD * _lift_direction(
            model, radii, q_A, x, R, finger
        )
        f, cs, J = _static_forces(cfg, model, q_A, x, R, finger)
        assert f is not None, f"the others do not hold the object without finger {finger}"
        s = np.linspace(0.0, 1.0, STEPS)
        b, db, ddb = bump(s)
        q = np.asarray(q_A) + b[:, None] * dq
        qd = db[:, None] * dq / DURATION
        qdd = ddb[:, None] * dq / DURATION**2
        g = jnp.asarray(cfg.world.gravity)
        inv = jax.jit(jax.vmap(lambda a, c, d: dynamics.inverse_dynamics(model, a, c, d, g)))
        # eq. (11): the held fingers' J^T f is constant (their joints do not move)
        tau = np.asarray(inv(*(jnp.asarray(a) for a in (q, qd, qdd)))) + J.T @ f.reshape(-1)
        frame = np.asarray(cs.frame)
    point = np.repeat(smp.contact_point[k][None], STEPS, 0)
    normal = np.repeat(smp.contact_normal[k][None], STEPS, 0)
    point[1:-1, finger] = np.nan  # off the object between lift-off and touchdown
    normal[1:-1, finger] = np.nan
    return {
        "t": s * DURATION,
        "object_pos": np.repeat(smp.object_pos[k][None], STEPS, 0),
        "object_rot": np.repeat(smp.object_rot[k][None], STEPS, 0),
        "q": q,
        "qd": qd,
        "qdd": qdd,  # not a plan key: for the tests that edit q
        "tau": tau,
        "contact_point": point,
        "contact_normal": normal,
        "contact_force": np.repeat(np.einsum("fab,fb->fa", frame, f)[None], STEPS, 0),
    }


def insert_regrasp(plan: Plan, at: int, finger: int) -> tuple[Plan, dict]:
    """A copy of the read plan with a regrasp edge lifting ``finger`` inserted as edge ``at``,
    at node ``at`` (the later edges' numbers and times shifted, the node repeated, meta's counts
    updated), and the regrasp edge's own samples (:func:`regrasp_edge`)."""
    smp, edge, mode = plan.samples, plan.samples.edge, plan.edges.mode
    k = plan.edges.samples(at).start  # node `at`: the first sample of edge `at`
    new = regrasp_edge(plan, k, finger)
    out = {}
    for key in ("object_pos", "object_rot", "q", "qd", "tau"):
        out[key] = np.concatenate([getattr(smp, key)[:k], new[key], getattr(smp, key)[k:]])
    for key in ("contact_point", "contact_normal", "contact_force"):
        out[key] = np.concatenate([getattr(smp, key)[:k], new[key], getattr(smp, key)[k:]])
    t0 = smp.t[k]
    out["t"] = np.concatenate([smp.t[:k], t0 + new["t"], smp.t[k:] + DURATION])
    out["edge"] = np.concatenate(
        [edge[:k], np.full(STEPS, at, edge.dtype), np.where(edge[k:] >= at, edge[k:] + 1, edge[k:])]
    )
    row = np.zeros((1, mode.shape[1]), mode.dtype)
    row[0, finger] = LIFTED
    out["mode"] = np.concatenate([mode[:at], row, mode[at:]])
    out["nodes_pos"] = np.concatenate([plan.nodes.pos[: at + 1], plan.nodes.pos[at:]])
    out["nodes_rot"] = np.concatenate([plan.nodes.rot[: at + 1], plan.nodes.rot[at:]])
    names = [mode_name(m) for m in out["mode"]]
    meta = dataclasses.replace(
        plan.meta, mode_sequence=names, edges=len(names), switches=switches(names)
    )
    out["meta"] = meta.to_dict()
    return as_plan(out), new


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def base_plan(four_finger_run):
    """The four-finger hand's plan (tests/test_hands.py's task and seed, planned once per
    session: tests/conftest.py), as read."""
    model, r = four_finger_run
    assert r.success
    return as_plan(plan_arrays(r, CFG, model))


@dataclasses.dataclass(frozen=True)
class Regrasp:
    """The regrasp fixture: a plan with a regrasp edge and where that edge is."""

    plan: Plan  # the plan with a regrasp edge
    at: int  # that edge's index
    finger: int  # the finger it lifts
    k0: int  # its first sample
    new: dict  # its samples (regrasp_edge)


@pytest.fixture(scope="module")
def regrasp(base_plan) -> Regrasp:
    at, finger = regrasp_site(base_plan)
    plan, new = insert_regrasp(base_plan, at, finger)
    return Regrasp(plan, at, finger, plan.edges.samples(at).start, new)


def _copy(plan: Plan) -> dict:
    """The plan's arrays, copies to corrupt (meta a mapping)."""
    arrays = plan.to_arrays()
    return {k: (json.loads(str(v)) if k == "meta" else v.copy()) for k, v in arrays.items()}


def _failed(arrays: dict) -> dict:
    return {c.name: c for c in check_plan(as_plan(arrays)) if not c.ok}


# ----------------------------------------------------------------------------- tests


def test_regrasp_plan_passes(regrasp):
    plan, at, i = regrasp.plan, regrasp.at, regrasp.finger
    checks = check_plan(plan)
    assert all(c.ok for c in checks), "\n".join(c.line() for c in checks)
    by_name = {c.name: c for c in checks}
    name = mode_name(plan.edges.mode[at])
    assert f"edge {at} {name} lifts finger {i}" in by_name["regrasp edges"].detail
    assert "lifted plates vs object" in by_name["clearance"].detail
    assert "lifted fingers: max |f|" in by_name["friction cones"].detail
    assert "F" in name and name in by_name["counts"].detail
    assert plan.edges.regrasp.tolist() == [e == at for e in range(len(plan.edges))]


def test_base_plan_has_no_regrasp_edges(base_plan):
    checks = {c.name: c for c in check_plan(base_plan)}
    assert all(c.ok for c in checks.values())
    assert checks["regrasp edges"].detail == "no regrasp edges"


def test_lifted_finger_force_fails(regrasp):
    """A lifted finger pushing (at one sample between its ends) fails the friction-cone check,
    which names the edge and the finger; the force is counted nowhere else."""
    plan, at, k0, i = regrasp.plan, regrasp.at, regrasp.k0, regrasp.finger
    bad = _copy(plan)
    k = k0 + STEPS // 3
    bad["contact_force"][k, i] = 0.5 * bad["contact_force"][k, (i + 1) % 4]
    failed = _failed(bad)
    assert list(failed) == ["friction cones"], [c.line() for c in failed.values()]
    assert f"lifted finger {i} of edge {at}" in failed["friction cones"].detail


def test_lifted_finger_force_at_touchdown_fails(regrasp):
    plan, k0, i = regrasp.plan, regrasp.k0, regrasp.finger
    bad = _copy(plan)
    bad["contact_force"][k0 + STEPS - 1, i, 2] = 1e-3
    assert list(_failed(bad)) == ["friction cones"]


def test_object_moving_during_regrasp_fails(regrasp):
    """The object creeping by 10 um during the regrasp (the held contacts with it, so that every
    contact stays exact) passes every other check: only the regrasp check sees it."""
    plan, at, k0, i = regrasp.plan, regrasp.at, regrasp.k0, regrasp.finger
    bad = _copy(plan)
    idx = k0 + np.arange(STEPS)
    shift = 1e-5 * bump(np.linspace(0.0, 1.0, STEPS))[0][:, None] * np.array([1.0, 0.0, 0.0])
    bad["object_pos"][idx] += shift
    for j in range(bad["contact_point"].shape[1]):
        if j != i:  # the held contacts move with the object
            bad["contact_point"][idx, j] += shift
    failed = _failed(bad)
    assert list(failed) == ["regrasp edges"], [c.line() for c in failed.values()]
    assert f"edge {at}: the object moves" in failed["regrasp edges"].detail


def test_lifted_plate_in_the_object_fails(regrasp):
    """The lifted finger's posture at the middle sample pushed the other way, its plate into the
    object (the torque there recomputed, so that eq. 11 still holds): the clearance check sees it
    by the plate-object gap bound."""
    plan, at, k0, i, new = (regrasp.plan, regrasp.at, regrasp.k0, regrasp.finger, regrasp.new)
    cfg, model = plan_model(plan)
    bad = _copy(plan)
    mid = STEPS // 2
    k = k0 + mid
    q_A = new["q"][0]
    q = q_A - 0.5 * (new["q"][mid] - q_A)
    g = jnp.asarray(cfg.world.gravity)
    with jax.enable_x64(True):
        d_tau = dynamics.inverse_dynamics(
            model, *(jnp.asarray(a) for a in (q, new["qd"][mid], new["qdd"][mid])), g
        ) - dynamics.inverse_dynamics(
            model, *(jnp.asarray(a) for a in (new["q"][mid], new["qd"][mid], new["qdd"][mid])), g
        )
    bad["q"][k] = q
    bad["tau"][k] += np.asarray(d_tau)
    failed = _failed(bad)
    assert list(failed) == ["clearance"], [c.line() for c in failed.values()]
    assert f"finger {i}, sample {k} of edge {at}" in failed["clearance"].detail


def test_touchdown_off_the_plate_fails(regrasp):
    """A touchdown on the object's surface but beyond the plate's end (along its length) fails
    the contact checks that hold at an edge's last sample, and continuity with the next edge."""
    plan, at, k0, i = regrasp.plan, regrasp.at, regrasp.k0, regrasp.finger
    cfg, model = plan_model(plan)
    bad = _copy(plan)
    k = k0 + STEPS - 1
    x, R = plan.samples.object_pos[k], plan.samples.object_rot[k]
    radii = np.asarray(cfg.object.radii)
    with jax.enable_x64(True):
        cs = contact_state(model, jnp.asarray(radii), jnp.asarray(plan.samples.q[k]), x, R)
    u, v = np.asarray(cs.frame)[i, :, 0], np.asarray(cs.frame)[i, :, 1]  # the plate's axes
    face = np.asarray(cs.point)[i] - np.asarray(cs.uv)[i] @ np.stack([u, v])  # its centre
    half = float(model.plate_size[i][0]) / 2
    p = R.T @ (face + 1.5 * half * u - x)  # past the plate's end, in the object frame
    c = x + R @ (p / np.sqrt(np.sum((p / radii) ** 2)))  # onto the surface
    assert abs((c - face) @ u) > half  # still past the end
    bad["contact_point"][k, i] = c
    failed = _failed(bad)
    assert "contact on object" not in failed
    assert {"contact inside plate", "contact on plate", "continuity"} <= set(failed), list(failed)
    where = f"worst: finger {i} at sample {k} of edge {at}"
    assert where in failed["contact inside plate"].detail, failed["contact inside plate"].line()
    assert f"finger(s) [{i}] jumps between edges {at} and {at + 1}" in (failed["continuity"].detail)


def test_two_lifted_fingers_fail(regrasp):
    """Two fingers at code 2 on one edge (meta's counts matching): the regrasp check names them
    (the second one's contact is not NaN between the ends and its force is not zero either)."""
    plan, at, i = regrasp.plan, regrasp.at, regrasp.finger
    bad = _copy(plan)
    other = (i + 1) % bad["mode"].shape[1]
    bad["mode"][at, other] = LIFTED
    names = [mode_name(m) for m in bad["mode"]]
    bad["meta"].update(mode_sequence=names, switches=switches(names))
    failed = _failed(bad)
    assert "counts" not in failed
    assert "regrasp edges" in failed, [c.line() for c in check_plan(as_plan(bad))]
    detail = failed["regrasp edges"].detail
    assert f"edge {at} lifts fingers {sorted([i, other])}" in detail
    assert f"lifted finger {other}'s contact_point is not NaN" in detail


def test_lifted_finger_moving_at_the_end_fails(regrasp):
    """The lifted finger still moving (1e-5 rad/s) at touchdown: the regrasp check names it, and
    continuity's hand-at-rest check sees it too."""
    plan, k0, i = regrasp.plan, regrasp.k0, regrasp.finger
    _, model = plan_model(plan)
    bad = _copy(plan)
    k = k0 + STEPS - 1
    bad["qd"][k, model.finger_joints[i][1]] = 10 * TOL["rest"]
    failed = _failed(bad)
    assert list(failed) == ["continuity", "regrasp edges"], [c.line() for c in failed.values()]
    assert f"lifted finger {i} not at rest at its last sample {k}" in (
        failed["regrasp edges"].detail
    )


def test_lifted_contact_between_the_ends_must_be_nan(regrasp):
    plan, at, k0, i = regrasp.plan, regrasp.at, regrasp.k0, regrasp.finger
    bad = _copy(plan)
    k = k0 + 5
    bad["contact_point"][k, i] = bad["contact_point"][k0, i]
    failed = _failed(bad)
    assert list(failed) == ["regrasp edges"]
    assert f"edge {at}: lifted finger {i}'s contact_point is not NaN at 1 samples" in (
        failed["regrasp edges"].detail
    )


def test_mode_sequence_must_name_the_lifted_finger(regrasp):
    plan, at = regrasp.plan, regrasp.at
    bad = _copy(plan)
    bad["meta"]["mode_sequence"][at] = "RRRR"
    assert list(_failed(bad)) == ["counts"]
