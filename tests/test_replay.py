"""MuJoCo replay (jaxmanip/sim/): an independent engine executes plans.

Oracles: MuJoCo's own kinematics against jaxmanip's (a third implementation beside Pinocchio),
the initial grasp's statics held in MuJoCo, plans tracked to sub-millimetre, and plans that are
physically wrong (tampered) failing. The end-to-end cases plan once per session (the +-45 deg
task of _planner_cases, seconds after compiling).
"""

from __future__ import annotations

import dataclasses
import json

import jax.numpy as jnp
import numpy as np
import pytest
from _planner_cases import CFG, MODEL, one_line_error, run_cli, write_config
from hypothesis import given
from hypothesis import strategies as st

mujoco = pytest.importorskip("mujoco")

from jaxmanip import Plan  # noqa: E402
from jaxmanip import sim as rp  # noqa: E402
from jaxmanip.errors import ConfigError, JaxmanipError  # noqa: E402
from jaxmanip.io.planfile import as_plan, model_meta, read_plan, write_plan  # noqa: E402
from jaxmanip.kernels.hand import forward_kinematics, plate_frames  # noqa: E402

SETTINGS = CFG.replay


def _meta(cfg=CFG, model=MODEL) -> dict:
    return {
        "config": cfg.to_dict(),
        "model": model_meta(cfg, model),
        "solver": {"f_min": cfg.contact.f_min},
    }


def _grasp_arrays(duration: float = 2.0) -> dict:
    """The arrays of a plan that holds the initial grasp still for ``duration`` (three samples,
    one RRR edge); its meta a mapping without the counts (:func:`_counts`)."""
    from jaxmanip import initial_pose
    from jaxmanip.planning.grasp import initial_grasp

    g = initial_grasp(CFG, MODEL)
    assert g.feasible
    x, R = (np.asarray(a) for a in initial_pose(CFG))
    F, J = MODEL.n_fingers, MODEL.n_joints
    two = lambda a: np.stack([np.asarray(a, float)] * 3)  # noqa: E731
    return {
        "t": np.array([0.0, duration / 2, duration]),
        "edge": np.zeros(3, int),
        "object_pos": two(x),
        "object_rot": two(R),
        "q": two(g.q),
        "qd": np.zeros((3, J)),
        "tau": two(g.tau),
        "contact_point": two(g.contacts.point),
        "contact_normal": two(np.asarray(g.contacts.frame)[:, :, 2]),
        "contact_force": two(g.force_world),
        "mode": np.zeros((1, F), int),
        "nodes_pos": two(x)[:2],
        "nodes_rot": two(R)[:2],
        "meta": _meta(),
    }


def _grasp_plan(duration: float = 2.0, **arrays) -> Plan:
    """:func:`_grasp_arrays` as a Plan, with ``arrays`` replacing some of them."""
    arr = {**_grasp_arrays(duration), **arrays}
    return as_plan({**arr, "meta": {**arr["meta"], **_counts()}})


def _joint_plan(t, edge, q, qd, tau) -> Plan:
    """A Plan of the joint samples ``q``, ``qd``, ``tau`` (K, J) at ``t`` on ``edge`` (K,), the
    object and the contacts zero (what :func:`jaxmanip.sim.reference` reads and no more)."""
    K, E, F = len(t), int(edge[-1]) + 1, MODEL.n_fingers
    seq = ["RRR"] * E
    return as_plan(
        {
            "t": t,
            "edge": edge,
            "object_pos": np.zeros((K, 3)),
            "object_rot": np.repeat(np.eye(3)[None], K, 0),
            "q": q,
            "qd": qd,
            "tau": tau,
            **{
                k: np.zeros((K, F, 3)) for k in ("contact_point", "contact_normal", "contact_force")
            },
            "mode": np.zeros((E, F), int),
            "nodes_pos": np.zeros((E + 1, 3)),
            "nodes_rot": np.repeat(np.eye(3)[None], E + 1, 0),
            "meta": {**_meta(), "seed": 0, "mode_sequence": seq, "switches": 0, "edges": E},
        }
    )


# --------------------------------------------------------------------------------------------
# The model MuJoCo builds
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sim():
    return rp.build_model(_grasp_plan(), SETTINGS)


@given(st.lists(st.floats(-1.0, 1.0), min_size=9, max_size=9))
def test_mujoco_plate_frames_equal_jaxmanip_fk(sim, u):
    """MuJoCo's forward kinematics of the URDF puts every plate where jaxmanip's FK does."""
    lo, hi = np.asarray(MODEL.lower), np.asarray(MODEL.upper)
    q = lo + (np.asarray(u) + 1) / 2 * (hi - lo)
    d = mujoco.MjData(sim.m)
    d.qpos[sim.hand_qpos] = q
    mujoco.mj_kinematics(sim.m, d)
    R, p = forward_kinematics(MODEL, jnp.asarray(q))
    Rb, face = (np.asarray(a) for a in plate_frames(MODEL, R, p))
    for i, g in enumerate(sim.plate_geom):
        Rg = d.geom_xmat[g].reshape(3, 3)
        centre = d.geom_xpos[g] + Rg[:, 2] * sim.m.geom_size[g][2]
        np.testing.assert_allclose(Rg, Rb[i], atol=1e-12)
        np.testing.assert_allclose(centre, face[i], atol=1e-12)
        np.testing.assert_allclose(sim.m.geom_size[g] * 2, MODEL.plate_size[i], atol=1e-12)


def test_object_inertia_is_the_solid_ellipsoids(sim):
    a, b, c = CFG.object.radii
    m = CFG.object.mass
    np.testing.assert_allclose(sim.m.body_mass[sim.object_body], m)
    np.testing.assert_allclose(
        sim.m.body_inertia[sim.object_body],
        [m / 5 * (b * b + c * c), m / 5 * (a * a + c * c), m / 5 * (a * a + b * b)],
    )
    np.testing.assert_allclose(sim.m.geom_size[sim.object_geom], CFG.object.radii)


def test_plates_collide_with_the_object_only(sim):
    m = sim.m
    g = list(sim.plate_geom)
    for i in g:
        for j in g:
            assert not (m.geom_contype[i] & m.geom_conaffinity[j])
        o = sim.object_geom
        assert m.geom_contype[i] & m.geom_conaffinity[o]


@pytest.mark.parametrize("radii", [0.97, 1.0, 1.03])
def test_seated_object_touches_every_plate(radii):
    """Re-seating (radii and pose perturbations) leaves every plate face tangent to the object."""
    plan = _grasp_plan()
    pert = rp.Perturbation(radii=radii, pose=0.002)
    sim = rp.build_model(plan, SETTINGS, pert)
    qpos, _ = rp.initial_state(sim, plan, pert, np.random.default_rng(3))
    d = mujoco.MjData(sim.m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(sim.m, d)
    fromto = np.zeros(6)
    for g in sim.plate_geom:
        dist = mujoco.mj_geomDistance(sim.m, d, int(g), sim.object_geom, 0.05, fromto)
        assert abs(dist) < 2e-6, dist


# --------------------------------------------------------------------------------------------
# Statics and tracking
# --------------------------------------------------------------------------------------------


def test_initial_grasp_holds_the_object_for_two_seconds():
    """The grasp's minimum-torque statics hold the object in MuJoCo: within 1 mm for 2 s, every
    finger touching, MuJoCo's normal forces those of the cone solve."""
    plan = _grasp_plan(2.0)
    sim = rp.build_model(plan, SETTINGS)
    tr = rp.simulate(sim, plan, SETTINGS)
    assert tr.dropped_at is None
    drift = np.linalg.norm(tr.object_pos - plan.samples.object_pos[0], axis=1)
    assert drift.max() < 1e-3, drift.max()
    assert tr.touching[10:].all()
    fn_plan = np.einsum("fa,fa->f", plan.samples.contact_force[0], plan.samples.contact_normal[0])
    np.testing.assert_allclose(np.median(tr.normal_force[200:], axis=0), fn_plan, rtol=0.02)
    # the net contact force carries the weight
    np.testing.assert_allclose(
        tr.force[-1].sum(axis=0), -CFG.object.mass * np.asarray(CFG.world.gravity), atol=0.02
    )


def test_without_feedforward_torques_the_servos_hold_by_sagging_and_squeezing():
    """The held grasp without its torques: the joint servos alone hold the object, but only by
    letting it sag (tenfold the nominal drift) and by a different squeeze: the per-finger normal
    forces are off by more than force_tol, all of it internal force (the net wrench, which
    carries the weight, stays the plan's; docs/replay.md, "Internal forces")."""
    nominal, _ = rp.replay(_grasp_plan(2.0), SETTINGS)
    plan = _grasp_plan(2.0, tau=np.zeros_like(_grasp_arrays(2.0)["tau"]))
    rep, _ = rp.replay(plan, SETTINGS)
    assert rep["pos_err_final"] > 10 * nominal["pos_err_final"]
    assert rep["force_err_median"] > SETTINGS.force_tol > nominal["force_err_median"]
    assert rep["wrench_err_median"] < 0.1 * rep["force_err_median"]


def test_reference_interpolates_the_plan():
    """q* is the cubic Hermite interpolant: exact at the samples, qd* its derivative."""
    rng = np.random.default_rng(0)
    t = np.concatenate([np.linspace(0, 1, 6), np.linspace(1, 2, 6)])
    edge = np.repeat([0, 1], 6)
    q, qd, tau = rng.normal(size=(3, 12, 4))
    plan = _joint_plan(t, edge, q, qd, tau)
    # at the samples (the second copy of a boundary node: the next edge's)
    ks = [0, 1, 2, 3, 4, 6, 7, 8, 9, 10]
    q_ref, qd_ref, tau_ref, e = rp.reference(plan, t[ks])
    np.testing.assert_allclose(q_ref, q[ks], atol=1e-12)
    np.testing.assert_allclose(qd_ref, qd[ks], atol=1e-12)
    np.testing.assert_allclose(tau_ref, tau[ks], atol=1e-12)
    np.testing.assert_array_equal(e, edge[ks])
    # qd* = d q*/dt between the samples
    s = np.linspace(0.01, 1.99, 57)
    h = 1e-6
    qp, _, _, _ = rp.reference(plan, s + h)
    qm, _, _, _ = rp.reference(plan, s - h)
    _, qd_mid, _, _ = rp.reference(plan, s)
    inner = np.abs(s - 1.0) > 2e-6
    np.testing.assert_allclose(((qp - qm) / (2 * h))[inner], qd_mid[inner], atol=1e-6)
    # held after the end
    q_end, qd_end, _, _ = rp.reference(plan, np.array([5.0]))
    np.testing.assert_allclose(q_end[0], q[-1])


# --------------------------------------------------------------------------------------------
# Perturbation specs
# --------------------------------------------------------------------------------------------


@given(
    st.floats(0.1, 3.0),
    st.floats(0.1, 3.0),
    st.floats(0.5, 1.5),
    st.floats(0.0, 0.5),
    st.floats(0.0, 0.01),
)
def test_perturbation_spec_round_trips(friction, mass, radii, noise, pose):
    p = rp.Perturbation(friction, mass, radii, noise, pose)
    back = rp.parse_perturbation(",".join(f"{k}={v!r}" for k, v in dataclasses.asdict(p).items()))
    assert back == p


@pytest.mark.parametrize(
    "spec, needle",
    [
        ("frict=0.8", "unknown key 'frict'"),
        ("friction", "expected KEY=VALUE"),
        ("mass=heavy", "mass: expected a number"),
        ("radii=0", "radii: a factor must be > 0"),
        ("torque_noise=-0.1", "torque_noise: must be >= 0"),
        ("pose=nan", "pose: must be finite"),
        ("mass=1.1,mass=1.2", "mass given twice"),
    ],
)
def test_bad_perturbation_specs_are_named(spec, needle):
    with pytest.raises(JaxmanipError, match=needle):
        rp.parse_perturbation(spec)


def test_replay_section_is_validated(tmp_path):
    from jaxmanip.config import parse_config

    data = CFG.to_dict()
    data["replay"] = {"kp": -1.0}
    with pytest.raises(ConfigError, match="replay.kp: must be > 0"):
        parse_config(data, str(tmp_path / "x.toml"))
    data["replay"] = {"robust_mass": [1.2, 1.0]}
    with pytest.raises(ConfigError, match="replay.robust_mass: lower bound"):
        parse_config(data, str(tmp_path / "x.toml"))
    data["replay"] = {"solref_timeconst": 0.0005}
    with pytest.raises(ConfigError, match="replay.solref_timeconst"):
        parse_config(data, str(tmp_path / "x.toml"))
    data["replay"] = {"gain": 1.0}
    with pytest.raises(ConfigError, match="replay.gain: unknown key"):
        parse_config(data, str(tmp_path / "x.toml"))
    del data["replay"]  # the section may be left out: its defaults
    assert parse_config(data, str(tmp_path / "x.toml")).replay == CFG.replay


# --------------------------------------------------------------------------------------------
# End to end: a real plan
# --------------------------------------------------------------------------------------------


PLAN_SEEDS = range(8)  # searched for a plan with a sliding edge (seed 0 has one when written)


def _has_sliding_edge(res) -> bool:
    from jaxmanip.kernels.contact import SLIDING

    return any(np.any(np.asarray(e.mode) == SLIDING) for e in res.path)


def _plan_file(tmp_path_factory, cfg, name):
    """The plan of the first seed of PLAN_SEEDS that succeeds with a sliding edge (so the
    sliding checks have something to check); none: the test fails."""
    from jaxmanip.io.planfile import plan_arrays
    from jaxmanip.planning.tree import Planner

    planner = Planner(cfg, MODEL)
    tried = []
    for seed in PLAN_SEEDS:
        (res,) = planner.run([seed])
        tried.append((seed, res.mode_sequence if res.success else None))
        if res.success and _has_sliding_edge(res):
            break
    else:
        pytest.fail(f"no plan with a sliding edge in seeds {list(PLAN_SEEDS)}: {tried}")
    path = tmp_path_factory.mktemp("replay") / name
    write_plan(path, plan_arrays(res, cfg, MODEL))
    return path


@pytest.fixture(scope="module")
def plan_path(tmp_path_factory):
    return _plan_file(tmp_path_factory, CFG, "plan.npz")


@pytest.fixture(scope="module")
def nominal(plan_path):
    plan = read_plan(plan_path)
    return plan, rp.replay(plan, SETTINGS)


@pytest.mark.slow
def test_a_plan_replays_within_tolerance(nominal):
    plan, (rep, tr) = nominal
    assert rep["within"], rep["failures"]
    assert (
        rep["pos_err_final"] < SETTINGS.pos_tol and rep["rot_err_final_deg"] < SETTINGS.rot_tol_deg
    )
    assert rep["force_err_median"] < SETTINGS.force_tol  # internal force included
    assert rep["wrench_err_median"] <= SETTINGS.force_tol
    assert not rep["dropped"]
    # rolling contacts do not slip (far less than the distance the contact travels)...
    assert rep["slip_rolling_max"] < 1e-3
    # ... and sliding ones slide as far as planned (the plan has a sliding edge: _plan_file)
    checked = 0
    for ed in rep["edges"]:
        for sim_d, plan_d in zip(ed["slip_sliding"], ed["slip_sliding_plan"], strict=True):
            if sim_d is not None and plan_d > 1e-3:
                assert abs(sim_d - plan_d) < 0.1 * plan_d, (sim_d, plan_d)
                checked += 1
    assert checked >= 1, [(ed["mode"], ed["slip_sliding_plan"]) for ed in rep["edges"]]
    json.dumps(rep)  # JSON-ready
    assert len(rep["series"]["t"]) == plan.samples.t.shape[0]


@pytest.mark.slow
def test_figures_draw_a_saved_replay(nominal, plan_path, tmp_path):
    from jaxmanip.cli import _write_json

    plan, (rep, _) = nominal
    js = tmp_path / "replay.json"
    _write_json(js, rep)
    out = tmp_path / "figs"
    r = run_cli(["figures", plan_path, "--out", out, "--size", "400x300", "--replay", js])
    assert r.returncode == 0, r.stderr
    assert (out / "replay.png").stat().st_size > 0 and (out / "tree.png").exists()
    js.write_text("{}")
    r = run_cli(["figures", plan_path, "--out", out, "--replay", js])
    assert r.returncode == 2 and "not a replay report" in r.stderr


@pytest.mark.slow
def test_replay_is_deterministic(nominal):
    plan, _ = nominal
    pert = rp.Perturbation(torque_noise=0.05, pose=0.001)
    a, ta = rp.replay(plan, SETTINGS, pert, seed=7)
    b, tb = rp.replay(plan, SETTINGS, pert, seed=7)
    np.testing.assert_array_equal(ta.object_pos, tb.object_pos)
    np.testing.assert_array_equal(ta.torque, tb.torque)
    strip = lambda r: {k: v for k, v in r.items() if k != "wall_s"}  # noqa: E731
    assert json.dumps(strip(a)) == json.dumps(strip(b))
    c, tc = rp.replay(plan, SETTINGS, pert, seed=8)
    assert not np.array_equal(ta.torque, tc.torque)


FAILURE_KINDS = (
    "dropped",
    "final position error",
    "final orientation error",
    "normal-force error",
    "a rolling contact slipped",
    "a planned contact was lost",
    "torque",
)


def _failure_kinds(rep) -> set:
    """The tolerances a replay exceeded, by the names of replay.evaluate's failure lines."""
    kinds = set()
    for line in rep["failures"]:
        (kind,) = [k for k in FAILURE_KINDS if line.startswith(k)]
        kinds.add(kind)
    return kinds


# What each tampering must break, and nothing else (the margins when written in brackets).
TAMPERED = {
    # the feed-forward of eq. 11 gone: the PD terms alone carry the object, which sags off the
    # plan (4.5 mm, 1.5 deg) with its rolling contacts slipping; the fingers' normal forces are
    # not the plan's (16 %), but the difference is an internal force (the sagged object is held
    # by the same net wrench), reported, not judged; the torques stay within effort (0.67)
    "torques_zeroed": {
        "final position error",
        "final orientation error",
        "a rolling contact slipped",
    },
    # finger 2's recorded force reversed: the commands (q, qd, tau) are the plan's, so the
    # motion is the nominal replay's; only the normal forces disagree with the plan's
    "finger_forces_reversed": {"normal-force error"},
    # twice the mass the plan was made for: the object sags (5 mm, 2.2 deg), the fingers press
    # about twice as hard (114 %), a rolling contact slips, and the PD terms need twice the
    # effort (1.95)
    "mass_doubled": {
        "final position error",
        "final orientation error",
        "normal-force error",
        "a rolling contact slipped",
        "torque",
    },
}


@pytest.mark.slow
@pytest.mark.parametrize("tamper", sorted(TAMPERED))
def test_a_tampered_plan_fails_replay(nominal, tamper):
    plan, (rep0, _) = nominal
    samples, meta = plan.samples, plan.meta
    if tamper == "torques_zeroed":
        samples = dataclasses.replace(samples, tau=np.zeros_like(samples.tau))
        rep_z, _ = rp.replay(dataclasses.replace(plan, samples=samples), SETTINGS)
        assert rep_z["force_err_median"] > SETTINGS.force_tol  # reported
        assert rep_z["wrench_err_median"] < rep_z["force_err_median"]
    elif tamper == "finger_forces_reversed":
        force = samples.contact_force.copy()
        force[:, 1] *= -1.0
        samples = dataclasses.replace(samples, contact_force=force)
    else:
        model = dataclasses.replace(meta.model, object_mass=2.0 * meta.model.object_mass)
        meta = dataclasses.replace(meta, model=model)
    bad = dataclasses.replace(plan, samples=samples, meta=meta)
    rep, _ = rp.replay(bad, SETTINGS)
    assert not rep["within"], rep["failures"]
    assert _failure_kinds(rep) == TAMPERED[tamper], rep["failures"]
    assert not rep["dropped"]
    if "final position error" in TAMPERED[tamper]:
        assert rep["pos_err_final"] > SETTINGS.pos_tol
    if tamper == "finger_forces_reversed":
        for k in ("pos_err_final", "rot_err_final_deg", "torque_ratio_max"):
            assert rep[k] == rep0[k], (k, rep[k], rep0[k])
        assert rep["force_err_median"] > 1.0  # finger 2: |f + f| / f ~ 2, far beyond force_tol
    if tamper == "mass_doubled":
        assert 0.5 < rep["force_err_median"] < 2.0  # about twice the planned normal forces


@pytest.mark.slow
def test_robustness_draws_from_the_ranges(nominal):
    plan, _ = nominal
    s = dataclasses.replace(SETTINGS, robust_friction=(0.9, 0.95), robust_mass=(1.02, 1.05))
    rob = rp.robustness(plan, s, 3, seed=1)
    assert rob["n"] == 3 and len(rob["runs"]) == 3
    for r in rob["runs"]:
        assert 0.9 <= r["perturbation"]["friction"] <= 0.95
        assert 1.02 <= r["perturbation"]["mass"] <= 1.05
    assert rob["worst"] in rob["runs"]
    assert rob["fraction"] == np.mean([r["within_robust"] for r in rob["runs"]])
    again = rp.robustness(plan, s, 3, seed=1)
    assert [r["perturbation"] for r in again["runs"]] == [r["perturbation"] for r in rob["runs"]]


@pytest.mark.slow
def test_margins_plan_inside_the_narrower_limits(tmp_path_factory):
    """contact.friction_margin m: every rolling contact's force within mu (1 - m) f_n (sliding
    ones keep mu: kinetic friction); hand.effort_margin e: every torque within (1 - e) of its
    effort; the plan checks and replays."""
    from jaxmanip.check import check_plan

    m, e = 0.2, 0.25
    cfg = dataclasses.replace(
        CFG,
        contact=dataclasses.replace(CFG.contact, friction_margin=m),
        hand=dataclasses.replace(CFG.hand, effort_margin=e),
    )
    plan = read_plan(_plan_file(tmp_path_factory, cfg, "margin.npz"))
    f, n = plan.samples.contact_force, plan.samples.contact_normal
    fn = np.einsum("kfa,kfa->kf", f, n)
    ft = np.linalg.norm(f - fn[..., None] * n, axis=-1)
    rolling = plan.edges.mode[plan.samples.edge] == 0
    mu = CFG.contact.friction
    assert np.all((ft <= mu * (1 - m) * fn + 1e-6)[rolling])
    assert np.all(ft <= mu * fn + 1e-6)
    sliding_slack = (mu * fn - ft)[~rolling]
    assert sliding_slack.size > 0  # the plan has a sliding edge (_plan_file)
    assert np.median(sliding_slack) < 1e-3  # on the mu ray, not inside mu (1 - m)
    assert np.any(ft[~rolling] > mu * (1 - m) * fn[~rolling] + 1e-6)  # beyond the rolling cones
    assert np.all(np.abs(plan.samples.tau) <= (1 - e) * np.asarray(MODEL.effort) + 1e-9)
    assert all(c.ok for c in check_plan(plan)), [c.line() for c in check_plan(plan) if not c.ok]
    rep, _ = rp.replay(plan)
    assert rep["within"], rep["failures"]


# --------------------------------------------------------------------------------------------
# The command line
# --------------------------------------------------------------------------------------------


def _one_line_error(r, needle):
    line = one_line_error(r)
    assert needle in line, line


def test_cli_bad_inputs(tmp_path):
    _one_line_error(run_cli(["replay", tmp_path / "none.npz"]), "plan file not found")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    _one_line_error(run_cli(["replay", junk]), "not a readable .npz plan file")
    good = tmp_path / "grasp.npz"
    arr = _grasp_arrays(0.2)
    arr["meta"] = np.array(json.dumps({**arr["meta"], **_counts()}))
    write_plan(good, arr)
    _one_line_error(run_cli(["replay", good, "--perturb", "mass=x"]), "--perturb: mass")
    _one_line_error(run_cli(["replay", good, "--robustness", "0"]), "--robustness must be >= 1")
    _one_line_error(
        run_cli(["replay", good, "--robustness", "2", "--perturb", "mass=1.1"]),
        "exclude each other",
    )
    _one_line_error(
        run_cli(["replay", good, "--json", tmp_path / "no" / "r.json"]), "does not exist"
    )
    cfg = write_config(
        tmp_path, dataclasses.replace(CFG, replay=dataclasses.replace(SETTINGS, kp=0.0))
    )
    _one_line_error(run_cli(["replay", good, "--config", cfg]), "replay.kp: must be > 0")


def _counts() -> dict:
    return {"seed": 0, "mode_sequence": ["RRR"], "switches": 0, "edges": 1}


def test_cli_replays_and_writes_json(tmp_path):
    """A held grasp replays within tolerance: exit 0, the summary line, the JSON figures."""
    path = tmp_path / "grasp.npz"
    arr = _grasp_arrays(0.5)
    arr["meta"] = np.array(json.dumps({**arr["meta"], **_counts()}))
    write_plan(path, arr)
    out = tmp_path / "r.json"
    r = run_cli(["replay", path, "--json", out])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "replay: within tolerance" in r.stdout
    rep = json.loads(out.read_text())
    assert rep["within"] and len(rep["edges"]) == 1
    r = run_cli(["replay", path, "--perturb", "mass=3"])
    assert r.returncode == 1 and "OUTSIDE tolerance" in r.stdout, r.stdout + r.stderr
    # --robustness: N draws, one progress line each, the fraction within and the worst case
    rob = tmp_path / "rob.json"
    r = run_cli(["replay", path, "--robustness", "3", "--seed", "4", "--json", rob])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "robustness: 3/3 replays within 3 mm / 1.5 deg" in r.stdout
    assert r.stderr.count("  run ") == 3
    runs = json.loads(rob.read_text())["robustness"]["runs"]
    lo, hi = SETTINGS.robust_friction
    assert len(runs) == 3 and all(lo <= x["perturbation"]["friction"] <= hi for x in runs)


@pytest.mark.slow
def test_sweep_replays_each_plan(tmp_path):
    """``sweep --replay``: each successful seed's record carries its replay; the table a column."""
    cfg = write_config(tmp_path)
    out = tmp_path / "r.jsonl"
    r = run_cli(["sweep", "--config", cfg, "--seeds", "0:2", "--out", out, "--replay"], timeout=900)
    assert r.returncode == 0, r.stderr
    recs = [json.loads(x) for x in out.read_text().splitlines() if x.strip()]
    assert len(recs) == 2
    for rec in recs:
        if rec["success"]:
            rep = rec["replay"]
            assert rep["within"] is True and rep["pos_err_final"] < SETTINGS.pos_tol
        else:
            assert "replay" not in rec
    assert "replay" in r.stdout.splitlines()[0]
    assert "plans within tolerance" in r.stdout
