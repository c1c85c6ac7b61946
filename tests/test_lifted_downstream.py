"""Lifted fingers downstream of the planner (finger gaiting; docs/replay.md and docs/views.md,
"Lifted fingers"): the MuJoCo replay (jaxmanip.sim), the visual record (jaxmanip.viz) and
refinement (jaxmanip.planning.refine) of plans with a regrasp edge.

The plans are synthetic: :func:`insert_regrasp` puts a regrasp edge into a plan after one of
its edges, as the planner writes one: the object at rest, one finger's second joint lifted and
put back by a smooth bump (``q = q_A + b(t) dq``, ``b`` 0 -> 1 -> 0 with zero rate and
acceleration at both ends, the sign of ``dq`` the one that takes the plate off the object, by
:func:`jaxmanip.kernels.collision.plate_object_gap`), the other fingers still, their forces the
least-torque statics of the object on them alone (:func:`jaxmanip.kernels.friction.solve_forces`),
``tau`` eq. 11 of those forces and the lifted finger's own motion; the lifted finger's force 0,
its contact point and normal NaN between the edge's ends, the old contact at both (it touches
down where it left). The base plans: the four-finger hand holding its initial grasp still
(fast), a plan of the four-finger task (slow), and for refinement the paper hand's small edge
split in four (as tests/test_refine.py builds it).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _planner_cases import CFG, MODEL, run_cli

from jaxmanip import goal_pose, initial_pose
from jaxmanip.config import load_config, load_model, with_search
from jaxmanip.io.planfile import (
    SAMPLE_KEYS,
    as_plan,
    model_meta,
    path_arrays,
    plan_model,
    read_plan,
    write_plan,
)
from jaxmanip.kernels import dynamics, ellipsoid, friction, geometry
from jaxmanip.kernels.collision import plate_object_gap
from jaxmanip.kernels.contact import LIFTED, contact_state, grasp_map, hand_jacobian, mode_name
from jaxmanip.kernels.hand import forward_kinematics
from jaxmanip.planning.grasp import initial_grasp, statics_settings
from jaxmanip.planning.path import switches
from jaxmanip.study.tasks import with_overrides

CONFIG4 = Path(__file__).resolve().parents[1] / "configs" / "yashima4f.toml"
CFG4 = with_search(load_config(CONFIG4), "paper")
MODEL4 = load_model(CFG4)
# the four-finger hand with fingers 1 and 3 turned 30 deg toward finger 2's side: without
# finger 2 the paper's three-finger grasp, which holds the object (the config's own, 90 deg
# apart, needs all four: the statics without any one finger are infeasible)
CFG4_HOLD = with_overrides(CFG4, {"grasp.azimuth_deg": [0.0, 120.0, 180.0, 240.0]})
T_REGRASP = 51  # samples of the regrasp edge
LIFT = 0.1  # [rad] the lifted finger's second joint at the bump's top


# --------------------------------------------------------------------------------------------
# Synthetic plans
# --------------------------------------------------------------------------------------------


def _bump(T: int, dT: float):
    """b, db/dt, d2b/dt2 (T,) of b(s) = 64 s^3 (1 - s)^3, s = t / dT: 0 -> 1 -> 0, at rest with
    zero acceleration at both ends."""
    P = np.polynomial.Polynomial([0, 0, 0, 64, -192, 192, -64])
    s = np.linspace(0.0, 1.0, T)
    return P(s), P.deriv()(s) / dT, P.deriv(2)(s) / dT**2


def _statics_without(cfg, model, q, x, R, finger: int):
    """The least-torque forces (F - 1, 3) in {U} of the fingers other than ``finger`` holding
    the object at rest at (x, R) with the hand at q, their contact Jacobian rows (3 (F - 1), J)
    and whether the force solve found them feasible."""
    radii = jnp.asarray(cfg.object.radii, jnp.float64)
    g = jnp.asarray(cfg.world.gravity, jnp.float64)
    cs = jax.tree.map(np.asarray, contact_state(model, radii, jnp.asarray(q), x, R))
    F = model.n_fingers
    on = np.array([i for i in range(F) if i != finger])
    G = grasp_map(jnp.asarray(cs.point[on]), jnp.asarray(cs.frame[on]), jnp.asarray(x))
    Jc = np.asarray(hand_jacobian(model, cs)).reshape(F, 3, -1)[on].reshape(3 * len(on), -1)
    zero = jnp.zeros(3, jnp.float64)
    inertia = ellipsoid.inertia(radii, cfg.object.mass)
    w = dynamics.object_wrench(cfg.object.mass, inertia, jnp.asarray(R), zero, zero, zero, g)
    sol = friction.solve_forces(
        G,
        w,
        jnp.asarray(Jc),
        dynamics.gravity_torques(model, jnp.asarray(q), g),
        jnp.asarray(cfg.cost.torque_weights, jnp.float64),
        jnp.zeros(len(on), bool),
        jnp.zeros((len(on), 2), jnp.float64),
        statics_settings(cfg),
    )
    f = np.asarray(sol.f)
    fw = np.einsum("fab,fb->fa", cs.frame[on], f.reshape(-1, 3))
    return fw, Jc, f, bool(sol.feasible)


def insert_regrasp(
    plan, after: int, finger=None, lift: float = LIFT, into=False, dT=1.0, statics=True
):
    """The arrays of ``plan`` (a read plan) with a regrasp edge inserted after edge ``after``
    (module docstring); ``finger``: the lifted one (None: the first whose statics without it
    are feasible at that node, else finger 0); ``into``: lift toward the object instead (the
    plate goes through it); ``statics=False``: the other fingers keep the node's forces (a
    three-finger hand, which cannot hold the object on two). Returns ``(arrays, finger)``."""
    cfg, model = plan_model(plan)
    radii = jnp.asarray(cfg.object.radii, jnp.float64)
    g = jnp.asarray(cfg.world.gravity, jnp.float64)
    k = int(np.nonzero(plan.samples.edge == after)[0][-1])  # the node: the edge's last sample
    x, R, qA = (
        np.asarray(getattr(plan.samples, n)[k], np.float64)
        for n in ("object_pos", "object_rot", "q")
    )
    F = model.n_fingers
    if finger is None:
        feasible = [i for i in range(F) if _statics_without(cfg, model, qA, x, R, i)[3]]
        finger = feasible[0] if feasible else 0
    on = np.arange(F) != finger
    if statics:
        fw, Jc, f, _ = _statics_without(cfg, model, qA, x, R, finger)
    else:
        cs = contact_state(model, radii, jnp.asarray(qA), x, R)
        Jc = np.asarray(hand_jacobian(model, cs)).reshape(F, 3, -1)[on].reshape(-1, len(qA))
        fw = plan.samples.contact_force[k][on]
        f = np.einsum("fab,fa->fb", np.asarray(cs.frame)[on], fw).reshape(-1)

    def gap(dq):
        Rl, pl = forward_kinematics(model, jnp.asarray(qA + dq))
        return float(plate_object_gap(model, radii, jnp.asarray(x), jnp.asarray(R), Rl, pl)[finger])

    dq = np.zeros_like(qA)
    dq[model.finger_joints[finger][1]] = lift
    if (gap(dq) < gap(-dq)) != into:  # off the object (or into it)
        dq = -dq
    b, bd, bdd = _bump(T_REGRASP, dT)
    q, qd, qdd = qA + b[:, None] * dq, bd[:, None] * dq, bdd[:, None] * dq
    free = [
        dynamics.inverse_dynamics(model, *map(jnp.asarray, a), g)
        for a in zip(q, qd, qdd, strict=True)
    ]
    tau = np.stack([np.asarray(t) for t in free]) + (Jc.T @ f)[None]  # eq. 11
    cp = np.repeat(plan.samples.contact_point[k][None], T_REGRASP, 0)
    cn = np.repeat(plan.samples.contact_normal[k][None], T_REGRASP, 0)
    cf = np.zeros((T_REGRASP, F, 3))
    cf[:, on] = fw
    cp[1:-1, finger] = cn[1:-1, finger] = np.nan  # in the air; touchdown where it left
    edge = dict(
        t=plan.samples.t[k] + np.linspace(0.0, dT, T_REGRASP),
        edge=np.full(T_REGRASP, after + 1),
        object_pos=np.repeat(x[None], T_REGRASP, 0),
        object_rot=np.repeat(R[None], T_REGRASP, 0),
        q=q,
        qd=qd,
        tau=tau,
        contact_point=cp,
        contact_normal=cn,
        contact_force=cf,
    )
    out = {}
    for key in SAMPLE_KEYS:
        old = getattr(plan.samples, key)
        tail = old[k + 1 :] + {"t": dT, "edge": 1}.get(key, 0)
        out[key] = np.concatenate([old[: k + 1], edge[key].astype(old.dtype), tail])
    row = np.where(on, 0, LIFTED)[None].astype(plan.edges.mode.dtype)
    out["mode"] = np.concatenate([plan.edges.mode[: after + 1], row, plan.edges.mode[after + 1 :]])
    out["nodes_pos"] = np.insert(plan.nodes.pos, after + 1, x, axis=0)
    out["nodes_rot"] = np.insert(plan.nodes.rot, after + 1, R, axis=0)
    seq = [mode_name(m) for m in out["mode"]]
    meta = {
        **plan.meta.to_dict(),
        "mode_sequence": seq,
        "edges": len(seq),
        "switches": switches(seq),
    }
    out["meta"] = np.array(json.dumps(meta))
    return out, finger


def hold_plan(cfg=CFG4_HOLD, model=MODEL4, durations=(0.5, 0.5), T: int = 21) -> dict:
    """A read plan of the initial grasp held still, one RRRR edge of T samples per duration."""
    g = initial_grasp(cfg, model)
    assert g.feasible
    x, R = (np.asarray(a, np.float64) for a in initial_pose(cfg))
    E, F = len(durations), model.n_fingers
    K = E * T
    rep = lambda a: np.repeat(np.asarray(a, np.float64)[None], K, 0)  # noqa: E731
    t0 = np.concatenate([[0.0], np.cumsum(durations)])
    meta = dict(
        config=cfg.to_dict(),
        model=model_meta(cfg, model),
        seed=0,
        edges=E,
        mode_sequence=["R" * F] * E,
        switches=0,
        solver={"f_min": cfg.contact.f_min},
    )
    return as_plan(
        dict(
            t=np.concatenate([t0[e] + np.linspace(0.0, d, T) for e, d in enumerate(durations)]),
            edge=np.repeat(np.arange(E), T),
            object_pos=rep(x),
            object_rot=rep(R),
            q=rep(g.q),
            qd=np.zeros((K, model.n_joints)),
            tau=rep(g.tau),
            contact_point=rep(g.contacts.point),
            contact_normal=rep(np.asarray(g.contacts.frame)[:, :, 2]),
            contact_force=rep(g.force_world),
            mode=np.zeros((E, F), np.int64),
            nodes_pos=np.repeat(x[None], E + 1, 0),
            nodes_rot=np.repeat(R[None], E + 1, 0),
            meta=meta,
        )
    )


@pytest.fixture(scope="module")
def hold(tmp_path_factory):
    """The four-finger hold plan with a regrasp edge after its first edge: (plan, finger, path)."""
    arrays, finger = insert_regrasp(hold_plan(), 0)
    path = tmp_path_factory.mktemp("lifted") / "hold.npz"
    write_plan(path, arrays)
    return as_plan(arrays), finger, path


def _regrasp_steps(plan, trace, finger):
    """(N,) bool: the replay's steps on the plan's regrasp edge."""
    (e,) = np.nonzero(plan.edges.mode[:, finger] == LIFTED)[0]
    return e, trace.edge == e


def _floats(x):
    """Every number in a JSON-ready report (nested dicts and lists)."""
    if isinstance(x, dict):
        for v in x.values():
            yield from _floats(v)
    elif isinstance(x, (list, tuple)):
        for v in x:
            yield from _floats(v)
    elif isinstance(x, (float, int, np.floating)) and not isinstance(x, bool):
        yield float(x)


def test_insert_regrasp_writes_the_design_format(hold):
    """The synthetic regrasp edge is as a plan file has it: one finger at code 2, zero
    force, NaN contacts between the ends, the old contact at both ends; the plate off the object
    in between; the file reads back."""
    plan, finger, path = hold
    back = read_plan(path)
    (e,) = np.nonzero((back.edges.mode == LIFTED).any(axis=1))[0]
    assert back.edges.mode[e].tolist() == [LIFTED if i == finger else 0 for i in range(4)]
    ks = np.nonzero(back.samples.edge == e)[0]
    assert np.all(back.samples.contact_force[ks, finger] == 0.0)
    assert np.isnan(back.samples.contact_point[ks[1:-1], finger]).all()
    assert np.isfinite(back.samples.contact_point[ks[[0, -1]], finger]).all()
    assert np.isfinite(np.delete(back.samples.contact_point[ks], finger, axis=1)).all()
    assert back.meta.mode_sequence[e] == mode_name(back.edges.mode[e])
    Rl, pl = forward_kinematics(MODEL4, jnp.asarray(back.samples.q[ks[len(ks) // 2]]))
    x, R = back.samples.object_pos[ks[0]], back.samples.object_rot[ks[0]]
    gap = plate_object_gap(MODEL4, jnp.asarray(CFG4.object.radii), x, R, Rl, pl)
    assert float(gap[finger]) > 5e-3


# --------------------------------------------------------------------------------------------
# Replay (jaxmanip.sim)
# --------------------------------------------------------------------------------------------


mujoco = pytest.importorskip("mujoco")

from jaxmanip import sim as rp  # noqa: E402
from jaxmanip.sim.tracking import set_plate_contacts  # noqa: E402


@pytest.fixture(scope="module")
def hold_replay(hold):
    plan, finger, _ = hold
    return rp.replay(plan, CFG4.replay)


def test_a_lifted_plate_makes_no_contact_in_mujoco(hold):
    """With a regrasp edge's settings a plate pushed into the object makes no contact with it
    (the other plates keep theirs), and the next edge's settings give it back: the collision
    filter, not the recording, leaves it out."""
    plan, finger, _ = hold
    sim = rp.build_model(plan, CFG4.replay)
    m = sim.m
    d = mujoco.MjData(m)
    d.qpos[:], _ = rp.initial_state(sim, plan, rp.Perturbation(), np.random.default_rng(0))
    j = MODEL4.finger_joints[finger][1]
    # the plate into the object: the opposite of the lift that takes it off
    sign = (
        1.0
        if plan.samples.q[plan.samples.edge == 1][T_REGRASP // 2, j] < plan.samples.q[0, j]
        else -1.0
    )
    d.qpos[sim.hand_qpos[j]] += sign * 0.05
    contype = m.geom_contype[sim.plate_geom].copy()
    none, up = np.zeros(4, bool), np.arange(4) == finger

    def touching():
        mujoco.mj_forward(m, d)
        pairs = {(int(d.contact[i].geom1), int(d.contact[i].geom2)) for i in range(d.ncon)}
        return [any(int(g) in p and sim.object_geom in p for p in pairs) for g in sim.plate_geom]

    fromto = np.zeros(6)
    mujoco.mj_kinematics(m, d)
    assert mujoco.mj_geomDistance(m, d, int(sim.plate_geom[finger]), sim.object_geom, 1, fromto) < 0
    base = touching()
    assert base[finger]
    set_plate_contacts(sim, none, up, contype)
    assert touching() == [b and not u for b, u in zip(base, up, strict=True)]
    assert m.geom_contype[sim.plate_geom[finger]] == 0
    set_plate_contacts(sim, none, none, contype)
    assert touching() == base
    np.testing.assert_array_equal(m.geom_contype[sim.plate_geom], contype)


def test_replay_of_a_regrasp_leaves_the_lifted_plate_off_the_object(hold, hold_replay):
    """Replay of a plan with a regrasp edge: no NaN anywhere in the report; on the regrasp edge
    the lifted plate has no contact and no force, its joints follow the plan, it gets off the
    object and touches it again when the next edge starts; the other fingers hold the object."""
    plan, finger, _ = hold
    rep, trace = hold_replay
    e, steps = _regrasp_steps(plan, trace, finger)
    assert trace.dropped_at is None
    # nothing NaN: force errors, slips and contact figures leave the lifted finger out
    assert all(np.isfinite(v) for v in _floats({k: v for k, v in rep.items() if k != "series"}))
    for key in ("fn_plan", "fn_sim"):
        assert all(v is not None for row in rep["series"][key] for v in row), key
    ed = rep["edges"][e]
    assert ed["mode"] == mode_name(plan.edges.mode[e]) and ed["mode"][finger] == "F"
    assert ed["slip_rolling"][finger] is None and ed["slip_sliding"][finger] is None
    assert ed["contact_lost"][finger] == 0.0
    # the lifted plate: no contact, no force, off the object by about the plan's lift
    assert not trace.touching[steps, finger].any()
    assert np.all(trace.normal_force[steps, finger] == 0.0)
    assert np.all(trace.force[steps, finger] == 0.0)
    assert ed["lifted_gap_max"][finger] > 5e-3
    assert ed["lifted_penetration"][finger] < 1e-4  # the contact's compression as it leaves
    assert all(
        ed[k][i] is None for k in ("lifted_gap_max", "touchdown_s") for i in range(4) if i != finger
    )
    # its joints tracked as planned
    ks = np.nonzero(plan.samples.edge == e)[0]
    err = np.abs(trace.q[trace.sample[ks]] - plan.samples.q[ks])[
        :, list(MODEL4.finger_joints[finger])
    ]
    assert err.max() < 2e-3, err.max()
    # touchdown: contact again soon after the next edge starts; the other fingers touch throughout
    assert 0.0 <= ed["touchdown_s"][finger] < 0.01
    assert (rep["regrasps"], rep["touchdowns"], rep["touchdowns_missed"]) == (1, 1, [])
    assert trace.touching[steps][:, np.arange(4) != finger][1:].all()
    assert "1 regrasp edge: 1/1 touchdowns made" in rp.format_report(rep)
    assert "lifted" in rp.format_edges(rep).splitlines()[e + 1]
    # held by the others
    assert ed["pos_err_max"] < CFG4.replay.pos_tol, ed
    assert ed["rot_err_max_deg"] < CFG4.replay.rot_tol_deg, ed


def test_force_errors_skip_the_lifted_finger(hold, hold_replay):
    """The planned normal force of a lifted finger is 0 (not NaN), its relative error is left
    out, and the other fingers' errors are those of the formula."""
    from jaxmanip.sim.metrics import force_errors, lifted_samples

    plan, finger, _ = hold
    _, trace = hold_replay
    err = rp.errors(plan, trace)
    lifted = lifted_samples(plan)
    assert lifted[:, finger].sum() == T_REGRASP and lifted.sum() == T_REGRASP
    assert np.all(err.fn_plan[lifted] == 0.0) and np.isfinite(err.fn_plan).all()
    rel = force_errors(err)
    assert np.isnan(rel[lifted]).all() and np.isfinite(rel[~lifted]).all()
    floor = 0.1 * np.median(err.fn_plan[~lifted])
    want = np.abs(err.fn_sim - err.fn_plan) / np.maximum(err.fn_plan, floor)
    np.testing.assert_allclose(rel[~lifted], want[~lifted])


def test_a_lifted_plate_goes_through_the_object_without_moving_it(hold):
    """A regrasp edge whose lift goes into the object (a wrong plan): the lifted plate's contact
    is off, so the object stays where the other fingers hold it, and the replay reports how deep
    the plate went into it."""
    plan, finger, _ = hold
    base = hold_plan()
    arrays, _ = insert_regrasp(base, 0, finger=finger, lift=0.05, into=True)
    bad = as_plan(arrays)
    rep, trace = rp.replay(bad, CFG4.replay)
    e, steps = _regrasp_steps(bad, trace, finger)
    ed = rep["edges"][e]
    assert ed["lifted_penetration"][finger] > 2e-3, ed
    assert not trace.touching[steps, finger].any()
    assert ed["pos_err_max"] < CFG4.replay.pos_tol, ed
    # and holds it against the position tolerance: a replay failure
    assert not rep["within"] and any("lifted plate went" in f for f in rep["failures"])


def test_a_regrasp_without_touchdown_fails(hold):
    """When the lifted finger stays off the object after its regrasp edge (here: a wrong plan
    that keeps its joint where the lift took it, from the top of the bump on), the replay says
    so."""
    plan, finger, _ = hold
    arrays, _ = insert_regrasp(hold_plan(), 0, finger=finger)
    j = MODEL4.finger_joints[finger][1]
    ks = np.nonzero(arrays["edge"] == 1)[0]
    up = ks[len(ks) // 2] <= np.arange(len(arrays["t"]))  # from the top of the bump on
    arrays["q"][up, j] = arrays["q"][ks[len(ks) // 2], j]
    arrays["qd"][up, j] = 0.0
    rep, _ = rp.replay(as_plan(arrays), CFG4.replay)
    assert (rep["regrasps"], rep["touchdowns"], rep["touchdowns_missed"]) == (1, 0, [[1, finger]])
    assert f"finger {finger + 1} made no contact again after regrasp edge 1" in rep["failures"]
    assert not rep["within"]
    assert "1 regrasp edge: 0/1 touchdowns made" in rp.format_report(rep)


def test_a_finger_lifted_twice_in_a_row_touches_down_once(hold):
    """Two regrasp edges of one finger in a row (a valid plan: it relocates twice): its
    contact stays off across the node between them, where the plan has no touchdown (force 0
    at both), and the one touchdown after the second is made."""
    plan, finger, _ = hold
    once, _ = insert_regrasp(hold_plan(), 0, finger=finger)
    twice, _ = insert_regrasp(as_plan(once), 1, finger=finger)
    plan2 = as_plan(twice)
    assert [mode_name(m)[finger] for m in plan2.edges.mode] == ["R", "F", "F", "R"]
    rep, trace = rp.replay(plan2, CFG4.replay)
    on_12 = np.isin(trace.edge, [1, 2])
    assert not trace.touching[on_12, finger].any()
    assert (rep["regrasps"], rep["touchdowns"], rep["touchdowns_missed"]) == (2, 1, [])
    assert rep["edges"][1]["touchdown_s"][finger] is None  # lifted again: none planned
    assert rep["edges"][2]["touchdown_s"][finger] is not None
    assert not any("no contact again" in f for f in rep["failures"])


def test_a_plan_without_regrasps_reports_none(hold):
    rep, trace = rp.replay(hold_plan(durations=(0.3,)), CFG4.replay)
    assert (rep["regrasps"], rep["touchdowns"], rep["lifted_penetration_max"]) == (0, 0, 0.0)
    assert rep["edges"][0]["touchdown_s"] == [None] * 4
    assert "regrasps" not in rp.format_report(rep)
    assert rep["contact_lost"] == [float(x) for x in (~trace.touching).mean(axis=0)]


# --------------------------------------------------------------------------------------------
# The visual record (jaxmanip.viz)
# --------------------------------------------------------------------------------------------

from test_viz import column, png_size, read_rrd, times  # noqa: E402

from jaxmanip.viz import record_plan, record_replay, replay_figure, write_figures  # noqa: E402


def _per_sample(ents, path, name, timeline="sample"):
    """A component of an animated entity, one row per logged time (sorted by ``timeline``)."""
    rows = []
    for b in ents[path]:
        if name in b.schema.names and timeline in b.schema.names:
            ks = [int(v) for v in b.column(timeline).cast("int64").to_pylist()]
            rows += zip(ks, b.column(name).to_pylist(), strict=True)
    return [v for _, v in sorted(rows, key=lambda r: r[0])]


def _scalars(ents, path) -> list[float]:
    return [v[0] for v in column(ents[path], "Scalars:scalars")]


def test_recording_draws_the_lifted_finger_as_lifted(hold, tmp_path):
    """The .rrd of a plan with a regrasp edge: the lifted finger's plate is labelled "lifted"
    and translucent on that edge (only there), its contact is drawn only at the edge's ends and
    never with a force arrow, nothing logged is NaN, and the mode and force plots know it."""
    plan, finger, path = hold
    counts = record_plan(path, tmp_path / "lifted.rrd")
    K = len(plan.samples.t)
    assert counts["frames"] == K
    ents = read_rrd(tmp_path / "lifted.rrd")
    lifted = plan.edges.mode[plan.samples.edge][:, finger] == LIFTED
    name = f"f{finger + 1}"
    labels = _per_sample(ents, "/world/hand/plates", "Boxes3D:labels")
    colors = _per_sample(ents, "/world/hand/plates", "Boxes3D:colors")
    assert len(labels) == len(colors) == K
    for k in range(K):
        assert (labels[k][finger] == f"{name} lifted") == lifted[k], (k, labels[k])
        alpha = colors[k][finger] & 0xFF  # rerun's colours: 0xRRGGBBAA
        assert (alpha < 255) == lifted[k], (k, hex(colors[k][finger]))
    points = _per_sample(ents, "/world/contacts/points", "Points3D:positions")
    plabels = _per_sample(ents, "/world/contacts/points", "Points3D:labels")
    vectors = _per_sample(ents, "/world/contacts/forces", "Arrows3D:vectors")
    ks = np.nonzero(lifted)[0]
    for k in range(K):
        assert np.isfinite(np.asarray(points[k], float)).all() and np.isfinite(vectors[k]).all()
        ends = k in (ks[0], ks[-1])
        n_points = 4 - (lifted[k] and not ends)
        assert len(points[k]) == n_points and len(vectors[k]) == 4 - lifted[k], k
        assert (f"{name} lifted" in plabels[k]) == (lifted[k] and ends), (k, plabels[k])
    assert _scalars(ents, f"/plots/mode/{name}") == np.where(lifted, 2.0, 0.0).tolist()
    assert _scalars(ents, "/plots/lifted") == lifted.astype(float).tolist()
    assert _scalars(ents, "/plots/sliding") == [0.0] * K
    fn = np.asarray(_scalars(ents, f"/plots/normal_force/{name}"))
    assert np.isfinite(fn).all() and np.all(fn[lifted] == 0.0)
    assert sorted(times(ents[f"/plots/normal_force/{name}"], "sample")) == list(range(K))
    (info,) = column(ents["/info"], "TextDocument:text")[0]
    assert "lifted" in info and mode_name(plan.edges.mode[1]) in info


def test_figures_of_a_regrasp_plan(hold, tmp_path):
    """The static figures draw a plan with a regrasp edge (its NaN contacts and code 2) at their
    exact size."""
    _, _, path = hold
    paths = write_figures(path, tmp_path, size=(640, 480))
    assert {png_size(p) for p in paths.values()} == {(640, 480)}


def test_replay_recording_and_figure_of_a_regrasp(hold, hold_replay, tmp_path):
    """The replay's recording over a regrasp plan: the lifted plates labelled "lifted" (simulated
    and planned) on that edge, no planned contact drawn where it is NaN, no simulated contact of
    the lifted plate; and its figure."""
    plan, finger, _ = hold
    rep, trace = hold_replay
    record_replay(plan, trace, rep, tmp_path / "replay.rrd")
    ents = read_rrd(tmp_path / "replay.rrd")
    name = f"f{finger + 1} lifted"
    sim_labels = column(ents["/world/sim/hand/plates"], "Boxes3D:labels")
    plan_labels = column(ents["/world/plan/hand/plates"], "Boxes3D:labels")
    assert any(labs and labs[finger] == name for labs in sim_labels)
    assert any(labs and labs[finger] == name for labs in plan_labels)
    for pts in column(ents["/world/plan/contacts/points"], "Points3D:positions"):
        assert np.isfinite(np.asarray(pts, float)).all()
    for vec in column(ents["/world/plan/contacts/forces"], "Arrows3D:vectors"):
        assert np.isfinite(np.asarray(vec, float)).all()
    plan_fn = _scalars(ents, f"/plots/normal_force/f{finger + 1}/plan")
    assert len(plan_fn) == len(plan.samples.t)  # 0 on the regrasp edge, not a gap of NaN
    # the simulated contacts drawn during the regrasp edge: none of the lifted plate
    e, _ = _regrasp_steps(plan, trace, finger)
    ks = np.nonzero(plan.samples.edge == e)[0]
    t0, t1 = (round(plan.samples.t[ks[i]] * 1e9) for i in (0, -1))
    labels = _per_sample(ents, "/world/sim/contacts/points", "Points3D:labels", "time")
    when = sorted(times(ents["/world/sim/contacts/points"], "time"))
    during = [lab for w, lab in zip(when, labels, strict=True) if t0 < w < t1]
    assert during and all(len(lab) == 3 for lab in during)
    assert not any(x.startswith(f"f{finger + 1} ") for lab in during for x in lab)
    replay_figure(plan, rep, tmp_path / "r.png", size=(640, 480))
    assert png_size(tmp_path / "r.png") == (640, 480)


# --------------------------------------------------------------------------------------------
# Refinement (jaxmanip.planning.refine)
# --------------------------------------------------------------------------------------------

from jaxmanip.planning.refine import Refiner, RefineSettings, path_of_plan, segments  # noqa: E402

SPLIT = 4  # sub-edges of the small edge; the regrasp after the second


@pytest.fixture(scope="module")
def refiner():
    return Refiner(CFG, MODEL, batch=4)  # as tests/test_refine.py: one compiled program


@pytest.fixture(scope="module")
def regrasp_path_plan(refiner):
    """The paper hand's small edge (test_refine's) split in SPLIT sub-edges from the initial
    grasp, with a regrasp edge of finger 0 after sub-edge 1 (a plan's arrays, read back; the
    physics of a two-finger hold does not matter to refinement)."""
    g = initial_grasp(CFG, MODEL)
    x0, R0 = (np.asarray(a) for a in initial_pose(CFG))
    xg, Rg = (np.asarray(a) for a in goal_pose(CFG))
    k = np.asarray(geometry.so3_log(jnp.asarray(R0.T @ Rg)))
    rotvec, dp = np.deg2rad(5.0) * k / np.linalg.norm(k), np.full(3, 0.01)
    f = np.linspace(0.0, 1.0, SPLIT + 1)
    pos = x0 + f[:, None] * dp
    rot = np.stack([R0 @ np.asarray(geometry.so3_exp(jnp.asarray(s * rotvec))) for s in f])
    dT = np.ones((1, SPLIT))
    cost, outs = refiner.evaluate(pos[None], rot[None], dT, np.asarray(g.q))
    assert np.isfinite(cost[0])
    path = refiner.path_from(pos[None], rot[None], dT, outs, 0)
    arrays = path_arrays(path.edges)
    arrays["nodes_pos"], arrays["nodes_rot"] = path.nodes_pos, path.nodes_rot
    seq = path.mode_sequence
    arrays["meta"] = np.array(
        json.dumps(
            dict(
                config=CFG.to_dict(),
                model=model_meta(CFG, MODEL),
                seed=0,
                edges=SPLIT,
                mode_sequence=seq,
                switches=switches(seq),
                solver={},
            )
        )
    )
    out, _ = insert_regrasp(as_plan(arrays), 1, finger=0, statics=False)
    return as_plan(out)


def test_segments_split_at_regrasp_edges(regrasp_path_plan, refiner):
    path = path_of_plan(regrasp_path_plan, refiner.W)
    assert segments(path) == [(0, 2, False), (2, 3, True), (3, 5, False)]
    first = dataclasses.replace(path, edges=[path.edges[2]] + path.edges[1:])
    assert segments(first)[:2] == [(0, 1, True), (1, 2, False)]


def test_refine_keeps_a_regrasp_edge_bit_identical(refiner, regrasp_path_plan):
    """Refinement never shortcuts, re-times or merges a regrasp edge: it is in the output with
    every sample array bit-identical (its times shifted only), no edge of the output spans it,
    the run before it (which must end in the hand state it starts from) is kept as it was, and
    the run after it, from its touchdown to the goal, is refined (shortcut to one edge)."""
    plan = regrasp_path_plan
    reported = []
    r = refiner.refine(
        plan, RefineSettings(iterations=2, seed=1), lambda it, c: reported.append(c), check=False
    )
    out, info = as_plan(r.arrays), r.info
    # progress: the whole path's best cost (the run after the regrasp edge is optimised last)
    assert reported and reported[-1] == pytest.approx(info.cost_after, rel=1e-12)
    assert info.stages["optimised"] == pytest.approx(info.cost_after, rel=1e-12)  # run A: kept
    assert info.fixed_edges == [2] and info.kept_runs == [[0, 1]]
    assert info.changed and info.edges_after < info.edges_before
    assert info.cost_after <= info.cost_before
    lifted_rows = np.nonzero((out.edges.mode == LIFTED).any(axis=1))[0]
    assert lifted_rows.tolist() == [2]  # one regrasp edge, still the third
    np.testing.assert_array_equal(out.edges.mode[2], plan.edges.mode[2])
    a, b = (np.nonzero(p.samples.edge == 2)[0] for p in (plan, out))
    for key in SAMPLE_KEYS:
        if key not in ("t", "edge"):
            new, old = getattr(out.samples, key), getattr(plan.samples, key)
            np.testing.assert_array_equal(new[b], old[a], err_msg=key)  # NaN == NaN
    np.testing.assert_allclose(
        out.samples.t[b] - out.samples.t[b[0]], plan.samples.t[a] - plan.samples.t[a[0]], atol=1e-12
    )
    # nodes: the regrasp edge's ends, and the run before it, as they were
    np.testing.assert_array_equal(out.nodes.pos[:4], plan.nodes.pos[:4])
    np.testing.assert_array_equal(out.nodes.rot[:4], plan.nodes.rot[:4])
    before = plan.samples.edge < 2
    for key in SAMPLE_KEYS:
        new, old = getattr(out.samples, key), getattr(plan.samples, key)
        np.testing.assert_array_equal(new[: before.sum()], old[before], err_msg=key)
    # after it: one edge from the touchdown to the goal, starting in the regrasp's last state
    assert out.edges.mode.shape[0] == 4
    np.testing.assert_array_equal(out.nodes.pos[-1], plan.nodes.pos[-1])
    k = b[-1]
    np.testing.assert_allclose(out.samples.q[k + 1], out.samples.q[k], atol=1e-12)
    assert out.meta.mode_sequence[2] == mode_name(plan.edges.mode[2])
    assert out.meta.refine["fixed_edges"] == [2]


def test_refine_of_a_plan_without_regrasps_records_nothing_new(refiner, regrasp_path_plan):
    plan = regrasp_path_plan
    keep = plan.samples.edge < 2  # the first two sub-edges: an ordinary plan
    arrays = {k: getattr(plan.samples, k)[keep] for k in SAMPLE_KEYS}
    arrays.update(
        mode=plan.edges.mode[:2], nodes_pos=plan.nodes.pos[:3], nodes_rot=plan.nodes.rot[:3]
    )
    arrays["meta"] = {
        **plan.meta.to_dict(),
        "edges": 2,
        "mode_sequence": plan.meta.mode_sequence[:2],
    }
    r = refiner.refine(as_plan(arrays), RefineSettings(iterations=0), check=False)
    assert r.info.fixed_edges is None and r.info.kept_runs is None
    assert "fixed_edges" not in r.info.record() and r.info.edges_after == 1


# --------------------------------------------------------------------------------------------
# End to end: a plan of the four-finger task with a regrasp edge
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_planned_four_finger_plan_with_a_regrasp_replays_within_tolerance(tmp_path):
    """The four-finger task planned (CLI), a regrasp edge inserted after its first edge for a
    finger the others can do without there: the replay holds the object as the plan has it."""
    out = tmp_path / "plan.npz"
    r = run_cli(
        ["plan", "--config", str(CONFIG4), "--search", "paper", "--seed", "0", "--out", str(out)]
    )
    assert r.returncode == 0, r.stderr
    base = read_plan(out)
    arrays, finger = insert_regrasp(base, 0)
    k = np.nonzero(base.samples.edge == 0)[0][-1]
    node = (getattr(base.samples, key)[k] for key in ("q", "object_pos", "object_rot"))
    assert _statics_without(CFG4, MODEL4, *node, finger)[3], "no finger to lift at node 1"
    plan = as_plan(arrays)
    rep, trace = rp.replay(plan, CFG4.replay)
    e, steps = _regrasp_steps(plan, trace, finger)
    ed = rep["edges"][e]
    assert trace.dropped_at is None
    assert not trace.touching[steps, finger].any()
    assert ed["touchdown_s"][finger] is not None and rep["touchdowns"] == 1
    assert (
        ed["pos_err_max"] < CFG4.replay.pos_tol and ed["rot_err_max_deg"] < CFG4.replay.rot_tol_deg
    )
    assert rep["pos_err_final"] < CFG4.replay.pos_tol, rp.format_report(rep)
    assert all(np.isfinite(v) for v in _floats({k: v for k, v in rep.items() if k != "series"}))
