"""Finger gaiting's regrasp edge (jaxmanip.planning.regrasp, issue 23) against independent oracles.

- the holding statics with one finger lifted against cvxpy + Clarabel on the problem with that
  finger's variables removed (a second formulation: the kernel zeroes its columns instead);
- the path's analytic velocities and accelerations against autodiff of its positions;
- the separating-axis plate-object gap against sampled point pairs (a lower bound of the
  distance, by its definition);
- a regrasp edge's samples: the object still, the holding fingers' joints fixed, the lifted
  finger at rest at both ends, its plate outside the object at every sample (dense points on
  the box), the touchdown on the surface inside the plate, the lifted finger's force zero, the
  holding forces in their cones balancing the object (Newton-Euler), eq. (11) against
  Pinocchio's RNEA at every sample.

The tree nodes of tests/data/gait_nodes.npz are hand states a planner run of the four-finger
config reached (the first sample of every edge of one plan, and its end): valid grasps to start
regrasps from, inputs only.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import cvxpy as cp
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _oracles import PinOracle
from hypothesis import given
from hypothesis import strategies as st

from jaxmanip import task_from_config
from jaxmanip.config import (
    PAPER_SEARCH,
    SEARCH_KEYS,
    SHAPE_KEYS,
    load_config,
    load_model,
)
from jaxmanip.errors import JaxmanipError
from jaxmanip.kernels import dynamics, ellipsoid
from jaxmanip.kernels.collision import plate_distances, plate_object_gap
from jaxmanip.kernels.contact import LIFTED, contact_state, mode_from_name, mode_name
from jaxmanip.kernels.geometry import so3_exp
from jaxmanip.kernels.hand import forward_kinematics, plate_boxes
from jaxmanip.planning import regrasp
from jaxmanip.planning.instant import static_instant

ROOT = Path(__file__).resolve().parents[1]
NODES = Path(__file__).parent / "data" / "gait_nodes.npz"
# The regrasp edge's duration dT as the planner passes it (jaxmanip/planning/tree.py: np.float64, not a
# weakly typed Python float): the kernel's calls here are then the program the four-finger
# planner compiled (tests/test_check_lifted.py, test_hands.py), loaded from the persistent
# compilation cache, not a second compilation of the same kernel (~30 s on 2 cores).
DT = np.float64(1.0)


@pytest.fixture(scope="module")
def four():
    cfg = load_config(ROOT / "configs" / "yashima4f.toml")
    model = load_model(cfg)
    task = task_from_config(cfg, model)
    return cfg, model, task


@pytest.fixture(scope="module")
def nodes():
    with np.load(NODES) as z:
        return {k: z[k] for k in z.files}


def test_mode_names_know_the_lifted_finger():
    assert mode_name([0, 0, LIFTED, 0]) == "RRFR"
    assert mode_from_name("rrfr").tolist() == [0, 0, 2, 0]
    assert mode_name(regrasp.lifted_mode(4, 1)) == "RFRR"
    with pytest.raises(ValueError, match="X"):
        mode_from_name("RXR")


def test_gaiting_is_a_capability_not_a_search_key():
    assert "planner.gaiting" not in SEARCH_KEYS and "planner.regrasp_margin" not in SEARCH_KEYS
    assert set(PAPER_SEARCH) == set(SEARCH_KEYS)
    assert "planner.gaiting" in SHAPE_KEYS  # a planner with gaiting compiles the regrasp kernel


def test_three_fingers_report_that_gaiting_admits_no_regrasp(tmp_path):
    from jaxmanip.planning.tree import Planner
    from jaxmanip.study.tasks import with_overrides

    cfg = with_overrides(
        load_config(ROOT / "configs" / "yashima2004.toml"), {"planner.gaiting": True}
    )
    with pytest.raises(JaxmanipError, match="gaiting admits no regrasp"):
        Planner(cfg, load_model(cfg))


def test_own_joints_are_each_fingers_chain(four):
    _, model, _ = four
    own = regrasp.own_joints(model)
    for f, joints in enumerate(model.finger_joints):
        assert set(np.nonzero(own[f])[0]) == set(joints)  # the four fingers share no joint


# ------------------------------------------------------------------------------ the path


@jax.jit
def _path_and_autodiff(P, dT):
    """candidate_path at 17 times over [0, dT], and d/dt, d2/dt2 of its q by autodiff."""
    t = jnp.linspace(0.0, 1.0, 17) * dT

    def q_at(tt):
        return regrasp.candidate_path(P, tt[None], dT)[0][0]

    q, qd, qdd = regrasp.candidate_path(P, t, dT)
    return q, qd, qdd, jax.vmap(jax.jacfwd(q_at))(t), jax.vmap(jax.jacfwd(jax.jacfwd(q_at)))(t)


@given(
    seed=st.integers(0, 2**31 - 1),
    dT=st.floats(0.3, 3.0),
)
def test_path_derivatives_are_those_of_its_positions(seed, dT):
    """qd and qdd of candidate_path equal d/dt and d2/dt2 of its q (autodiff, a second
    formulation); q starts and ends at the end control points, at rest, leaving along P1 - P0."""
    rng = np.random.default_rng(seed)
    P = jnp.asarray(rng.normal(size=(4, 5)))
    q, qd, qdd, qd_ad, qdd_ad = _path_and_autodiff(P, jnp.asarray(dT))
    scale = float(jnp.max(jnp.abs(P)))
    np.testing.assert_allclose(qd, qd_ad, atol=1e-12 * scale / dT)
    np.testing.assert_allclose(qdd, qdd_ad, atol=1e-11 * scale / dT**2)
    np.testing.assert_allclose(q[0], P[0], atol=1e-14 * scale)
    np.testing.assert_allclose(q[-1], P[3], atol=1e-13 * scale)
    for k in (0, -1):  # at rest: velocity and acceleration zero at both ends
        # the rounding of s = t / dT at the end, through u's derivatives (1 / dT, 1 / dT^2)
        np.testing.assert_allclose(qd[k], 0.0, atol=1e-13 * scale / dT)
        np.testing.assert_allclose(qdd[k], 0.0, atol=1e-12 * scale / dT**2)
    # the start: q(t) - P0 = 3 u(t) (P1 - P0) + O(u^2), u(t) ~ 10 (t / dT)^3
    small = regrasp.candidate_path(P, jnp.asarray([1e-3 * dT]), dT)[0][0] - P[0]
    direction = (P[1] - P[0]) / jnp.linalg.norm(P[1] - P[0])
    assert float(jnp.dot(small, direction)) / float(jnp.linalg.norm(small)) > 1 - 1e-6


# ------------------------------------------------------------------------------ clearance


@jax.jit
def _gap_and_boxes(model, radii, q, x, R):
    Rl, pl = forward_kinematics(model, q)
    return (plate_object_gap(model, radii, x, R, Rl, pl), *plate_boxes(model, Rl, pl))


@given(seed=st.integers(0, 2**31 - 1))
def test_plate_object_gap_is_a_lower_bound_of_the_distance(seed, four):
    """For every box point x and ellipsoid point y (inside or on), |x - y| >= the gap: what a
    separating axis proves. Random hand postures near the grasp, the object at random poses."""
    cfg, model, task = four
    rng = np.random.default_rng(seed)
    radii = np.asarray(cfg.object.radii)
    q = np.asarray(task.grasp.q) + rng.normal(scale=0.3, size=model.n_joints)
    R = np.asarray(so3_exp(jnp.asarray(rng.normal(scale=0.5, size=3))))
    x = np.asarray(task.x0) + rng.normal(scale=0.05, size=3)
    gap, Rb, centre = (np.asarray(a) for a in _gap_and_boxes(model, radii, q, x, R))
    half = np.asarray(model.plate_size) / 2
    # ellipsoid points: on the surface and inside
    d = rng.normal(size=(400, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    y = x + (R @ (radii * d * rng.uniform(0.0, 1.0, size=(400, 1)) ** (1 / 3)).T).T
    ys = x + (R @ (radii * d).T).T
    y = np.concatenate([y, ys])
    for f in range(model.n_fingers):
        if gap[f] <= 0:
            continue  # nothing proved: the bound claims nothing
        u = rng.uniform(-1, 1, size=(300, 3))
        u[:100] = np.sign(u[:100])  # corners and edges too
        xs = centre[f] + (Rb[f] @ (u * half[f]).T).T
        dist = np.linalg.norm(xs[:, None, :] - y[None, :, :], axis=-1)
        assert dist.min() >= gap[f] - 1e-12


def test_plate_object_gap_is_zero_at_a_touching_grasp(four, nodes):
    cfg, model, _ = four
    radii = jnp.asarray(cfg.object.radii)
    for q, x, R in zip(nodes["q"], nodes["pos"], nodes["rot"], strict=True):
        cs = contact_state(model, radii, jnp.asarray(q), jnp.asarray(x), jnp.asarray(R))
        gap = plate_object_gap(model, radii, jnp.asarray(x), jnp.asarray(R), cs.link_R, cs.link_p)
        # the face normal is a separating axis with gap = the plate's signed gap (touching: ~0)
        np.testing.assert_allclose(gap, cs.gap, atol=1e-9)


# ------------------------------------------------------------------------------ statics


def _clarabel_holding(G, w, Jc, tau0, W, lifted, mu, f_min, f_max, eps):
    """(status, objective) of the holding problem with the lifted finger's variables removed."""
    F = G.shape[1] // 3
    keep = np.concatenate([np.arange(3 * i, 3 * i + 3) for i in range(F) if i != lifted])
    f = cp.Variable(keep.size)
    tau = tau0 + Jc[keep].T @ f
    obj = 0.5 * cp.sum_squares(cp.multiply(np.sqrt(W), tau)) + 0.5 * eps * cp.sum_squares(f)
    cons = [G[:, keep] @ f == w]
    for i in range(F - 1):
        fi = f[3 * i : 3 * i + 3]
        cons += [cp.norm(fi[:2]) <= mu * fi[2], fi[2] >= f_min, fi[2] <= f_max]
    prob = cp.Problem(cp.Minimize(obj), cons)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        prob.solve(solver=cp.CLARABEL)
    return prob.status, prob.value


def _holding_problem(model, params, q, x, R):
    inst = static_instant(model, params, jnp.asarray(q), jnp.asarray(x), jnp.asarray(R))
    z = jnp.zeros(3)
    w = dynamics.object_wrench(params.mass, params.inertia, jnp.asarray(R), z, z, z, params.gravity)
    zq = jnp.zeros(model.n_joints)
    tau0 = dynamics.inverse_dynamics(model, jnp.asarray(q), zq, zq, params.gravity)
    return (np.asarray(a) for a in (inst.G, w, inst.J, tau0, params.W))


def test_holding_forces_match_clarabel(four, nodes):
    """Per tree node and lifted finger: the same verdict as Clarabel (the kernel never holds
    what cannot be held; it may call a borderline instance infeasible, none here), and where
    both hold the same optimum within the solver's tolerances."""
    cfg, model, task = four
    p = task.params
    s = p.solver
    # the holding contacts do not slip: their cone is mu (1 - contact.friction_margin)
    eps, mu = float(s.eps), float(s.mu) * (1.0 - float(s.friction_margin))
    hold = jax.jit(
        jax.vmap(
            lambda q, x, R, f: regrasp.holding_forces(model, p, q, x, R, f), (None,) * 3 + (0,)
        )
    )
    verdicts = []
    for q, x, R in zip(nodes["q"], nodes["pos"], nodes["rot"], strict=True):
        G, w, Jc, tau0, W = _holding_problem(model, p, q, x, R)
        f, ok = hold(jnp.asarray(q), jnp.asarray(x), jnp.asarray(R), jnp.arange(model.n_fingers))
        for lifted in range(model.n_fingers):
            status, value = _clarabel_holding(
                G, w, Jc, tau0, W, lifted, mu, float(s.f_min), float(s.f_max), eps
            )
            ref_ok = status == "optimal"
            assert bool(ok[lifted]) == ref_ok, (lifted, status)
            verdicts.append(ref_ok)
            fl = np.asarray(f[lifted])
            np.testing.assert_array_equal(fl[3 * lifted : 3 * lifted + 3], 0.0)  # carries nothing
            if ref_ok:
                tau = tau0 + Jc.T @ fl
                ours = 0.5 * tau @ (W * tau) + 0.5 * eps * fl @ fl
                # the solver's stopping rule (SolverSettings: residual and step within 1e-4
                # relative) bounds its optimum's error; test_friction measures 8e-4 at worst
                assert abs(ours - value) <= 1e-3 * abs(value) + 1e-6, (ours, value)
    assert any(verdicts) and not all(verdicts)  # both classes occur among the nodes


# ------------------------------------------------------------------------------ the edge


@pytest.fixture(scope="module")
def edges(four, nodes):
    """The best regrasp edge of each node where one is feasible."""
    cfg, model, task = four
    out = []
    lifts = jnp.asarray(regrasp.LIFTS_M)
    for q, x, R in list(zip(nodes["q"], nodes["pos"], nodes["rot"], strict=True))[1:9]:
        starts = jnp.asarray(regrasp.touchdown_starts(model, q, task.grasp.q))
        res = regrasp.regrasp(
            model, task.params, jnp.asarray(q), jnp.asarray(x), jnp.asarray(R), DT, starts, lifts,
            jnp.ones(model.n_fingers, bool),
        )  # fmt: skip
        if bool(res.reachable):
            out.append((q, x, R, jax.tree.map(np.asarray, res)))
    assert len(out) >= 4, "regrasps feasible at too few of the nodes to test"
    return out


@jax.jit
def _plates_along(model, q):
    """At every sample of q (T, J): the plate boxes ((T, F, 3, 3), (T, F, 3)) and the exact
    plate-to-plate distances (T, pairs)."""

    def one(qk):
        Rl, pl = forward_kinematics(model, qk)
        return (*plate_boxes(model, Rl, pl), plate_distances(model, Rl, pl))

    return jax.vmap(one)(q)


@pytest.mark.slow
def test_regrasp_edge_moves_one_finger_through_free_space(four, edges):
    cfg, model, task = four
    radii = np.asarray(cfg.object.radii)
    half = np.asarray(model.plate_size) / 2
    own = regrasp.own_joints(model)
    for q0, x, R, res in edges:
        f = int(res.finger[res.best])
        assert res.mode.tolist() == regrasp.lifted_mode(model.n_fingers, f).tolist()
        T = res.q.shape[0]
        # the object still, the holding fingers' joints fixed, the lifted one at rest at the ends
        np.testing.assert_array_equal(res.object_pos, np.broadcast_to(x, (T, 3)))
        np.testing.assert_array_equal(
            res.q[:, ~own[f]], np.broadcast_to(q0[~own[f]], (T, (~own[f]).sum()))
        )
        np.testing.assert_array_equal(res.q[0], q0)
        for k in (0, -1):
            np.testing.assert_allclose(res.qd[k], 0.0, atol=1e-12)
        assert np.abs(res.q[-1] - q0).max() > 1e-3  # it went somewhere
        # the lifted plate outside the object at every interior sample (dense box points)
        u = np.stack(np.meshgrid(*[np.linspace(-1, 1, 7)] * 3, indexing="ij"), -1).reshape(-1, 3)
        Rb_all, centre_all, d_all = (
            np.asarray(a) for a in _plates_along(model, jnp.asarray(res.q))
        )
        for k in range(1, T - 1):
            Rb, centre = Rb_all[k, f], centre_all[k, f]
            pts = centre + (Rb @ (u * half[f]).T).T
            local = (pts - x) @ R
            # outside, up to the kernel's gap_tol (a level below 1 by 2 d / a is a depth ~d)
            depth_tol = 2 * cfg.contact.gap_tol / radii.min()
            assert np.all(np.asarray(ellipsoid.level(radii, local)) >= 1.0 - depth_tol), k
            # exact, every plate pair
            assert np.all(d_all[k] >= cfg.contact.clearance - 1e-12), k
        # the touchdown: on the surface, the plate touching, inside the plate
        cs = contact_state(
            model, jnp.asarray(radii), jnp.asarray(res.q[-1]), jnp.asarray(x), jnp.asarray(R)
        )
        assert abs(float(cs.gap[f])) <= cfg.contact.gap_tol
        assert np.all(np.abs(np.asarray(cs.uv[f])) <= half[f, :2] - cfg.contact.plate_margin)
        c = res.contact_point[-1, f]
        np.testing.assert_allclose(ellipsoid.level(radii, (c - x) @ R), 1.0, atol=1e-9)
        # the plan file's convention: the lifted contact NaN between the ends, its force zero
        assert (
            np.isnan(res.contact_point[1:-1, f]).all()
            and np.isfinite(res.contact_point[[0, -1], f]).all()
        )
        np.testing.assert_array_equal(res.force[:, f], 0.0)


@pytest.mark.slow
def test_regrasp_edge_statics_and_dynamics(four, edges):
    """The holding forces balance the object (eq. 10 at rest) inside their cones, and the
    torques are eq. (11) at every sample: Pinocchio's RNEA of the path's q, qd, qdd plus the
    contact forces through Pinocchio's Jacobians."""
    cfg, model, task = four
    p = task.params
    s = p.solver
    pin = PinOracle(model, gravity=cfg.world.gravity)
    mass, g = cfg.object.mass, np.asarray(cfg.world.gravity)
    for _, x, _, res in edges:
        f = int(res.finger[res.best])
        force = res.force[0]
        # the solver's certificate (SolverSettings.res_tol): |S (G f - w)| <= res_tol (|S w| +
        # F f_min), moment rows scaled by the grasp's length l (< the object's largest radius)
        tol = float(s.res_tol) * (mass * np.linalg.norm(g) + model.n_fingers * float(s.f_min))
        np.testing.assert_allclose(force.sum(0), -mass * g, atol=tol)
        holding = [i for i in range(model.n_fingers) if i != f]
        c = res.contact_point[0]
        moment = sum(np.cross(c[i] - x, force[i]) for i in holding)
        np.testing.assert_allclose(moment, 0.0, atol=tol * max(cfg.object.radii))
        for i in holding:
            n = res.contact_normal[0, i]
            fn = force[i] @ n
            ft = np.linalg.norm(force[i] - fn * n)
            assert fn >= float(s.f_min) * (1 - 1e-6) and ft <= float(s.mu) * fn * (1 + 1e-6) + 1e-9
        for k in range(res.q.shape[0]):
            pts = np.where(np.isnan(res.contact_point[k]), 0.0, res.contact_point[k])
            tau = pin.rnea(res.q[k], res.qd[k], res.qdd[k]) + pin.contact_torque(
                res.q[k], pts, res.force[k]
            )
            np.testing.assert_allclose(res.tau[k], tau, atol=1e-9 * (1 + np.abs(tau).max()))


@pytest.mark.slow
def test_not_allowed_fingers_are_never_lifted(four, nodes):
    cfg, model, task = four
    q, x, R = nodes["q"][5], nodes["pos"][5], nodes["rot"][5]
    starts = jnp.asarray(regrasp.touchdown_starts(model, q, task.grasp.q))
    allowed = np.ones(model.n_fingers, bool)
    lifts = jnp.asarray(regrasp.LIFTS_M)
    args = (model, task.params, jnp.asarray(q), jnp.asarray(x), jnp.asarray(R), DT, starts, lifts)
    first = regrasp.regrasp(*args, jnp.ones(model.n_fingers, bool))
    assert bool(first.reachable)
    allowed[int(first.finger[first.best])] = False
    second = regrasp.regrasp(*args, jnp.asarray(allowed))
    fingers = np.asarray(second.finger)[np.asarray(second.feasible)]
    assert allowed[fingers].all()
    td = np.asarray(second.touchdown_finger)
    assert (np.asarray(second.touchdown_reason)[~allowed[td]] == 9).all()  # Reason.NOT_ALLOWED


@pytest.mark.slow
def test_touchdowns_relocate_and_paths_go_to_distinct_ones(four, nodes):
    """A valid touchdown moves its contact by MIN_MOVE_M at least (on the object or the plate);
    of the valid touchdowns given a path, no two of one finger lie within MIN_MOVE_M of each
    other on both; the kept regrasp is the feasible candidate of largest margin, then least cost."""
    cfg, model, task = four
    radii = jnp.asarray(cfg.object.radii)
    lifts = jnp.asarray(regrasp.LIFTS_M)
    checked = 0
    for q, x, R in list(zip(nodes["q"], nodes["pos"], nodes["rot"], strict=True))[1:5]:
        starts = jnp.asarray(regrasp.touchdown_starts(model, q, task.grasp.q))
        res = jax.tree.map(np.asarray, regrasp.regrasp(
            model, task.params, jnp.asarray(q), jnp.asarray(x), jnp.asarray(R), DT, starts,
            lifts, jnp.ones(model.n_fingers, bool),
        ))  # fmt: skip
        old = contact_state(model, radii, jnp.asarray(q), jnp.asarray(x), jnp.asarray(R))
        pts, uvs = [], []
        for qb in res.touchdown_q:
            cs = contact_state(model, radii, jnp.asarray(qb), jnp.asarray(x), jnp.asarray(R))
            pts.append(np.asarray(cs.point))
            uvs.append(np.asarray(cs.uv))
        for k, f in enumerate(res.touchdown_finger):
            moved = max(
                np.linalg.norm(pts[k][f] - np.asarray(old.point[f])),
                np.linalg.norm(uvs[k][f] - np.asarray(old.uv[f])),
            )
            if res.touchdown_reason[k] == 0:
                assert moved >= regrasp.MIN_MOVE_M
        given = sorted({int(k) for k in res.touchdown if res.touchdown_reason[k] == 0})
        for a in given:
            for b in given:
                fa, fb = res.touchdown_finger[a], res.touchdown_finger[b]
                if a < b and fa == fb:
                    d_pt = np.linalg.norm(pts[a][fa] - pts[b][fb])
                    d_uv = np.linalg.norm(uvs[a][fa] - uvs[b][fb])
                    assert max(d_pt, d_uv) >= regrasp.MIN_MOVE_M, (a, b)
                    checked += 1
        if res.reachable:
            ok = res.feasible
            top = np.max(res.margin[ok])
            want = np.argmin(np.where(ok & (res.margin == top), res.cost, np.inf))
            assert res.best == want
    assert checked > 0  # some finger had two distinct touchdowns with paths
