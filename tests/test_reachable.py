"""REACHABLE / OPTIMAL_CM (paper Fig. 5): physics of returned edges, reason codes, batching.

Every check of a returned trajectory is made without the integrator: velocities and
accelerations come from finite differences of the returned samples; kinematics, Jacobians and
inverse dynamics from Pinocchio (joints mapped by name); the object's inertia from the closed
form of a solid ellipsoid. Compilation is the cost, so every call here uses one batch size
(E = 4) and one parameter structure: the module compiles ``reachable`` once, and every call
asserts that it compiled nothing more (numeric fields of the params and of the hand are traced).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest
from _oracles import PinOracle

from jaxmanip import goal_pose, initial_grasp, initial_pose, params_from_config
from jaxmanip.config import load_config, load_model, with_search
from jaxmanip.kernels import geometry
from jaxmanip.kernels._pytree import replace
from jaxmanip.kernels.contact import mode_name
from jaxmanip.planning import local_planner as R
from jaxmanip.planning.instant import _field_solve, _field_solve_batch, _FieldTask

E = 4  # the one batch size of this module
Reason = R.Reason

# Edges from the initial grasp, object poses relative to the initial pose: (rotation vector
# [rad] in the object frame, translation [m]). "small" (5 deg about the goal axis, +1 cm on each
# axis) is reachable in every mode, RRR the cheapest. "slide" came from a random search over
# 5-30 deg / 2 cm edges: RRR fails the clearance check late (step 43) and SRR is the only
# mode reported feasible (RRS and RSR: FORCE, see test_force_verdicts_agree_with_clarabel), so
# reachable() returns a sliding trajectory. (The edge used before, found when the plates'
# clearance was checked at 9 points per plate only, had plates 1 and 2 pass through each other
# under SRR; the exact plate distance now rejects it.) "small_b" is another small edge;
# "direct" is the paper task's init -> goal.
SLIDE = (
    np.array([-0.1699610180276345, -0.07847169308820443, 0.3756959711477625]),
    np.array([0.019592566325898366, -0.013079598816818772, -0.01097805275712691]),
)
SMALL_B = (np.deg2rad(4.0) * np.array([1.0, 0.0, 0.0]), np.array([-0.01, 0.0, 0.005]))
MAIN = ("small", "slide", "small_b", "direct")  # rows of the main batch


# ----------------------------------------------------------------------------- oracle


def plate_coords(P, q, points):
    """(u, v, gap) (F,) each: points in the plate faces' frames at q (Pinocchio kinematics)."""
    Rb, face = P.plates(q)
    d = points - face
    return tuple(np.sum(d * Rb[:, :, a], -1) for a in range(3))


def support_points(P, q, radii, x, Rot):
    """Plate frames (F, 3, 3), face centres and the ellipsoid points (F, 3) whose outward
    normal is minus the plate normal (closed form), independently of jaxmanip."""
    Rb, face = P.plates(q)
    m = -Rb[:, :, 2] @ Rot  # the object's outward normal there, object frame (F, 3)
    A2 = radii**2
    c = x + (A2 * m / np.sqrt(np.sum(A2 * m * m, -1))[:, None]) @ Rot.T
    return Rb, face, c


def support_gap(P, q, radii, x, Rot):
    """Signed plate-to-ellipsoid distance (F,) (> 0 apart)."""
    Rb, face, c = support_points(P, q, radii, x, Rot)
    return np.sum((c - face) * Rb[:, :, 2], -1)


def motion(edge, t):
    """The object's nominal motion (eqs. 13-16) at time t, in numpy: pos, rot, vel, omega,
    acc, alpha (palm frame)."""
    s = t / edge.dT
    d, d1_, d2_ = 3 * s**2 - 2 * s**3, (6 * s - 6 * s**2) / edge.dT, (6 - 12 * s) / edge.dT**2
    xi = pin.log3(edge.R_A.T @ edge.R_B)
    axis = edge.R_A @ xi
    dp = edge.p_B - edge.p_A
    rot = edge.R_A @ pin.exp3(d * xi)
    return edge.p_A + d * dp, rot, d1_ * dp, d1_ * axis, d2_ * dp, d2_ * axis


def force_instance(S, edge, mode, q, qd, t):
    """The force problem of one instant from Pinocchio and numpy only: G (6, 3F) in the plate
    frames, the wrench w (6,) (eq. 10) and the tangential slip (F, 2) (object minus finger)."""
    x, Rot, v, om, acc, al = motion(edge, t)
    Rb, _, c = support_points(S["pin"], q, S["radii"], x, Rot)
    G = np.concatenate(
        [np.concatenate([Rb[i], np.cross(c[i] - x, Rb[i].T).T]) for i in range(len(mode))], 1
    )
    m = S["cfg"].object.mass
    Iw = Rot @ ellipsoid_inertia(S["radii"], m) @ Rot.T
    w = np.concatenate(
        [m * (acc - np.asarray(S["cfg"].world.gravity)), Iw @ al + np.cross(om, Iw @ om)]
    )
    v_fin = np.einsum("faj,j->fa", S["pin"].point_jacobians(q, c), qd)
    v_rel = v + np.cross(om, c - x) - v_fin
    slip = np.einsum("fab,fa->fb", Rb, v_rel)[:, :2]
    return G, w, slip


def min_residual(S, G, w, mode, slip, mu=None, f_max=None):
    """Clarabel: the least scaled wrench residual |S (G f - w)| over the contact sets (cones;
    for a slipping sliding contact the ray opposite the slip), and the planner's acceptance
    threshold res_tol (|S w| + F f_min) (friction.solve_forces)."""
    import cvxpy as cp

    sv = S["params"].solver
    mu = float(sv.mu) if mu is None else mu
    f_max = float(sv.f_max) if f_max is None else f_max
    f_min, slip_tol = float(sv.f_min), float(sv.slip_tol)
    F = len(mode)
    f = cp.Variable(3 * F)
    cons = []
    for i in range(F):
        fi = f[3 * i : 3 * i + 3]
        speed = np.linalg.norm(slip[i])
        if mode[i] == 1 and speed >= slip_tol:
            d = slip[i] / speed
            cons += [fi[0] == -mu * d[0] * fi[2], fi[1] == -mu * d[1] * fi[2]]
        else:
            cons += [cp.norm(fi[:2]) <= mu * fi[2]]
        cons += [fi[2] >= f_min, fi[2] <= f_max]
    length = np.sqrt(np.sum(G[3:] ** 2) / np.sum(G[:3] ** 2))
    Sd = np.r_[1.0, 1.0, 1.0, [1 / length] * 3]
    prob = cp.Problem(cp.Minimize(cp.norm(Sd[:, None] * G @ f - Sd * w)), cons)
    prob.solve(solver=cp.CLARABEL)
    return float(prob.value), float(sv.res_tol) * (np.linalg.norm(Sd * w) + F * f_min)


# ----------------------------------------------------------------------------- fixtures


def _np(tree):
    return jax.tree.map(np.asarray, tree)


def row(tree, e):
    return jax.tree.map(lambda a: a[e], tree)


def f64(x):
    """A traced float64 leaf. (A Python float, or jnp.asarray of one, is weakly typed: as a
    params field it changes the jit cache key and recompiles.)"""
    return jnp.asarray(x, jnp.float64)


def setup():
    # the tests run under strict promotion (conftest), which is part of the jit cache key
    with jax.numpy_dtype_promotion("strict"):
        return _setup()


def _setup():
    cfg = with_search(load_config(), "paper")  # one slip target: the paper's re-centring
    model = load_model(cfg)
    g = initial_grasp(cfg, model)
    params = params_from_config(cfg, model)
    x0, R0 = (np.asarray(a) for a in initial_pose(cfg))
    xg, Rg = (np.asarray(a) for a in goal_pose(cfg))
    k = np.asarray(cfg.task.goal_axis) / np.linalg.norm(cfg.task.goal_axis)

    def pose(rotvec, dp):
        return x0 + dp, R0 @ np.asarray(geometry.so3_exp(jnp.asarray(rotvec)))

    poses = {
        "small": pose(np.deg2rad(5.0) * k, np.full(3, 0.01)),
        "slide": pose(*SLIDE),
        "small_b": pose(*SMALL_B),
        "direct": (xg, Rg),
        # small_b's translation with small's rotation: RRS is rejected (FORCE at step 1)
        # although forces exist at every step (see test_force_verdicts_agree_with_clarabel)
        "mixed": pose(np.deg2rad(5.0) * k, SMALL_B[1]),
    }

    def edges(rows, **over):
        """An E-row Edge batch (numpy) from the initial grasp to the named poses; ``over``
        replaces whole fields ((E, ...) arrays)."""
        assert len(rows) == E
        fields = dict(
            p_A=np.stack([x0] * E),
            R_A=np.stack([R0] * E),
            p_B=np.stack([poses[r][0] for r in rows]),
            R_B=np.stack([poses[r][1] for r in rows]),
            q_A=np.stack([g.q] * E),
            dT=np.ones(E),
        )
        fields.update(over)
        return R.Edge(**fields)

    def _vel(edge, mode, q, t):
        return R.joint_velocity(model, params, edge, mode, q, t)

    # the planner's velocity field at T points at once (a small extra compile; its time
    # derivative along the flow by central differences, not jvp: jvp compiles 3x longer)
    vel = jax.jit(jax.vmap(_vel, in_axes=(None, None, 0, 0)))

    main_edges = edges(MAIN)
    main = _np(R.reachable(model, params, jax.tree.map(jnp.asarray, main_edges)))
    return dict(
        cfg=cfg,
        model=model,
        g=g,
        params=params,
        modes=[mode_name(m) for m in params.modes],
        pin=PinOracle(model, gravity=cfg.world.gravity),
        radii=np.asarray(cfg.object.radii),
        edges=edges,
        main_edges=main_edges,
        main=main,
        vel=lambda edge, mode, q, t: np.asarray(
            vel(
                jax.tree.map(jnp.asarray, edge),
                jnp.asarray(mode, jnp.int32),
                jnp.asarray(q),
                jnp.asarray(t),
            )
        ),
        cache=R.reachable._cache_size(),
    )


@pytest.fixture(scope="module")
def S():
    """Config, hand, grasp, params, the Pinocchio oracle and the main batch's result."""
    return setup()


def run(S, edges, params=None, model=None):
    """reachable() on an E-row batch (numpy in and out); asserts it compiled nothing new."""
    out = R.reachable(
        S["model"] if model is None else model,
        S["params"] if params is None else params,
        jax.tree.map(jnp.asarray, edges),
    )
    out = _np(out)
    assert R.reachable._cache_size() == S["cache"], "a traced change recompiled reachable()"
    return out


QDD_STEP = 1e-5  # s: central-difference step of the velocity field's derivative along its flow


def planner_rates(S, edge, mode, q, t):
    """The planner's qd (T, J) at samples (q (T, J), t (T,)) and qdd_flow = d/dt of its
    velocity field along the flow, (vel(q + d qd, t + d) - vel(q - d qd, t - d)) / 2d: the
    acceleration that the planner's sample differences approximate."""
    qd = S["vel"](edge, mode, q, t)
    d = QDD_STEP
    qdd = (S["vel"](edge, mode, q + d * qd, t + d) - S["vel"](edge, mode, q - d * qd, t - d)) / (
        2 * d
    )
    return qd, qdd


def planner_qdd(qd, h):
    """The planner's qdd (T, J) from its qd samples (T, J): at each sample the derivative of the
    quartic through the five samples nearest to it inside the edge (centred inside, the window
    shifted at the first and last two samples). Written here independently of
    ``local_planner.sample_accelerations``: the weights come from the interpolating polynomial
    (a Vandermonde solve), not from a table of stencils."""
    T = qd.shape[0]
    V = np.vander(np.arange(5.0), 5, increasing=True)  # p(x) = sum_i c_i x^i at x = 0..4
    out = np.empty_like(qd)
    for s in range(T):
        s0 = min(max(s - 2, 0), T - 5)
        x = float(s - s0)
        dp = np.array([i * x ** (i - 1) if i else 0.0 for i in range(5)])  # d/dx x^i at x
        w = np.linalg.solve(V.T, dp)  # p'(x) = dp . V^-1 qd[window] = w . qd[window]
        out[s] = w @ qd[s0 : s0 + 5] / h
    return out


def planner_vel(S, edge, mode, q, t):
    """qd (J,) at one (q, t) (the compiled batch of T rows, padded)."""
    T = S["params"].steps
    return S["vel"](edge, mode, np.broadcast_to(q, (T, q.shape[0])), np.full(T, t))[0]


def reconstruct(S, edge, mode, k):
    """q at samples 0..k of ``mode`` on ``edge``, by the planner's scheme (explicit midpoint
    on its velocity field) -- for modes whose trajectory reachable() does not return."""
    T = S["params"].steps
    t = float(edge.dT) * np.arange(T) / (T - 1)
    h = t[1] - t[0]
    qs = [np.asarray(edge.q_A)]
    for j in range(k):
        q = qs[-1]
        k1 = planner_vel(S, edge, mode, q, t[j])
        qs.append(q + h * planner_vel(S, edge, mode, q + 0.5 * h * k1, t[j] + 0.5 * h))
    return np.array(qs), t


def verdicts(S, res, e):
    """One line per mode: the verdict, the reason's name and the first failing step."""
    return "; ".join(
        f"{m}: feasible={bool(res.feasible[e, i])} reason={R.reason_name(res.reason[e, i])} "
        f"first_fail={int(res.first_fail[e, i])}"
        for i, m in enumerate(S["modes"])
    )


def assert_all_modes(S, res, e, reason, first_fail=None):
    msg = verdicts(S, res, e)
    assert not bool(res.reachable[e]), msg
    assert np.all(~res.feasible[e]), msg
    assert np.all(res.reason[e] == reason), msg
    if first_fail is not None:
        assert np.all(res.first_fail[e] == first_fail), msg
    assert np.all(np.isinf(res.cost[e])), msg
    assert int(res.best[e]) == 0, msg


# ----------------------------------------------------------------------------- numerics


def d1(x, h):
    """First derivative at samples 2..T-3, 5-point central stencil (O(h^4))."""
    return (-x[4:] + 8 * x[3:-1] - 8 * x[1:-3] + x[:-4]) / (12 * h)


def d2(x, h):
    """Second derivative at samples 2..T-3, 3-point stencil (exact for cubics)."""
    return (x[3:-1] - 2 * x[2:-2] + x[1:-3]) / (h * h)


def object_rates(Rs, h):
    """omega, alpha (T-4, 3) of the object at samples 2..T-3, palm frame, from its rotations.

    theta_j = log(R_{k+j} R_k^T), j = -2..2, is the rotation vector from sample k (theta_0 = 0);
    the stencils of :func:`d1` and :func:`d2` on it.
    """
    om, al = [], []
    for k in range(2, Rs.shape[0] - 2):
        th = {j: pin.log3(Rs[k + j] @ Rs[k].T) for j in (-2, -1, 1, 2)}
        om.append((-th[2] + 8 * th[1] - 8 * th[-1] + th[-2]) / (12 * h))
        al.append((th[1] + th[-1]) / (h * h))
    return np.array(om), np.array(al)


def ellipsoid_inertia(radii, m):
    a, b, c = radii
    return m / 5 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def material_velocities(P, r, h):
    """Velocity of the object's material point minus the finger's at each contact, palm frame,
    samples 2..T-3 (T-4, F, 3): 5-point finite differences of poses, the object's from its
    samples, the finger's by Pinocchio's forward kinematics of the q samples; the material
    points are those at the contact at sample k."""
    leaf = [P.leaf_poses(q) for q in r.q]
    out = []
    for k in range(2, r.q.shape[0] - 2):
        c = r.contact_point[k]  # (F, 3)
        b = (c - r.object_pos[k]) @ r.object_rot[k]  # object material coordinates
        Rl, pl = leaf[k]
        l = np.einsum("fba,fb->fa", Rl, c - pl)  # finger material coordinates

        def obj(j, b=b, k=k):
            return r.object_pos[k + j] + b @ r.object_rot[k + j].T

        def fin(j, l=l, k=k):
            Rj, pj = leaf[k + j]
            return pj + np.einsum("fab,fb->fa", Rj, l)

        v_o = (-obj(2) + 8 * obj(1) - 8 * obj(-1) + obj(-2)) / (12 * h)
        v_f = (-fin(2) + 8 * fin(1) - 8 * fin(-1) + fin(-2)) / (12 * h)
        out.append(v_o - v_f)
    return np.array(out)


# ----------------------------------------------------------------------------- 1. physics

# Tolerances (float64, dT = 1 s, 51 samples, h = 0.02 s); in brackets the worst values measured
# on "small" (RRR) and "slide" (SRR) when this was written.
TOL_VREL = 2e-4  # m/s: rolling relative velocity, all components; sliding normal component
# [2.1e-5; 1.6e-5 sliding normal] (peak contact speeds ~0.03-0.13 m/s)
TOL_QD = 1e-2  # relative to max |qd|: FD of q vs qd [1.7e-3]. The midpoint scheme is second
# order, but the Baumgarte feedback (k_b = 20/s, k_b h = 0.4) turns its O(h^2) position error
# (gap up to 4e-6 m) into a velocity error ~ k_b x that; an earlier planner gave 4.2e-3.
TOL_NE_F = 1e-2  # N: sum f + m g - m a [1.0e-6]; the solver accepts
# |S (G f - w)| <= res_tol (|S w| + F f_min) ~ 1e-2 N, so no tighter bound is promised
TOL_NE_M = 2e-3  # N m: moments about the centre [1.4e-7]; that bound's moment rows x l ~ 0.16 m
TOL_TAU_FD = 1.5e-3  # N m: tau vs rnea(q, qd, FD(qd)) + sum J^T f [1.1e-4] (FD error of qdd,
# up to 0.011 rad/s^2 against the planner's own qdd, times M_H)
TOL_TAU = 1e-8  # N m: the same with the planner's own qdd (differences of its qd samples:
# the five-sample quartic's derivative, planner_qdd)
TOL_QDD = 2e-2  # relative to max |qdd|: the planner's qdd (differences over h = dT / 50) vs
# the time derivative of its velocity field along the flow (step 1e-5 s): O(h^2) [5e-3]
SLIP_CHECK = 2e-3  # m/s: FD slip speed above which a sliding contact certainly slips


def check_physics(S, r, edge, mode):
    """Every physical condition of a feasible trajectory (ReachResult row ``r`` of ``edge`` in
    ``mode``), independently of the integrator. Returns the worst errors."""
    params, model, cfg, P = S["params"], S["model"], S["cfg"], S["pin"]
    T = params.steps
    t = r.t
    h = t[1] - t[0]
    F = len(mode)
    mu, f_min, f_max = cfg.contact.friction, cfg.contact.f_min, cfg.contact.f_max
    radii = S["radii"]
    rep = {}

    # ends: pose A at t = 0, pose B at t = dT, q_A, q_B
    np.testing.assert_allclose(t, np.linspace(0.0, float(edge.dT), T), rtol=0, atol=1e-15)
    np.testing.assert_allclose(r.object_pos[0], edge.p_A, rtol=0, atol=1e-14)
    np.testing.assert_allclose(r.object_pos[-1], edge.p_B, rtol=0, atol=1e-14)
    np.testing.assert_allclose(r.object_rot[0], edge.R_A, rtol=0, atol=1e-14)
    np.testing.assert_allclose(r.object_rot[-1], edge.R_B, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(r.q[0], edge.q_A)
    np.testing.assert_array_equal(r.q_B, r.q[-1])

    # contact geometry: the point is on the ellipsoid, the normal is minus its outward normal
    # and the plate's face normal, the point lies on the plate face (gap) inside the rectangle
    half = P.half[:, :2] - float(params.plate_margin)
    worst = dict(level=0.0, normal=0.0, gap=0.0, uv=-np.inf)
    for k in range(T):
        Rb, _ = P.plates(r.q[k])
        b = (r.contact_point[k] - r.object_pos[k]) @ r.object_rot[k]
        worst["level"] = max(worst["level"], np.abs(np.sum((b / radii) ** 2, -1) - 1).max())
        n_out = (b / radii**2) @ r.object_rot[k].T
        n_out /= np.linalg.norm(n_out, axis=-1, keepdims=True)
        n = r.contact_normal[k]
        worst["normal"] = max(
            worst["normal"], np.abs(n + n_out).max(), np.abs(n - Rb[:, :, 2]).max()
        )
        u, v, gap = plate_coords(P, r.q[k], r.contact_point[k])
        worst["gap"] = max(worst["gap"], np.abs(gap).max())
        worst["uv"] = max(worst["uv"], (np.abs(np.stack([u, v], -1)) - half).max())
    rep.update(worst)
    assert worst["level"] < 1e-12, rep
    assert worst["normal"] < 1e-9, rep
    assert worst["gap"] <= float(params.gap_tol), rep
    assert worst["uv"] <= 1e-12, rep  # contacts inside the plates (max |uv| - half <= 0)

    # joint limits, torque limits, forces in the cones, f_min <= f_n <= f_max (every sample)
    assert np.all((r.q >= model.lower) & (r.q <= model.upper))
    assert np.all(np.abs(r.tau) <= model.effort), np.abs(r.tau).max(0)
    fn = np.sum(r.force * r.contact_normal, -1)  # (T, F)
    ft = r.force - fn[..., None] * r.contact_normal
    ftn = np.linalg.norm(ft, axis=-1)
    assert np.all(fn >= f_min - 1e-9), fn.min()
    assert np.all(fn <= f_max + 1e-9), fn.max()
    assert np.all(ftn <= mu * fn + 1e-9), (ftn - mu * fn).max()
    rep["cone_margin_min"] = (mu * fn - ftn).min()

    # q: finite differences agree with qd
    rep["qd_rel"] = np.abs(d1(r.q, h) - r.qd[2:-2]).max() / np.abs(r.qd).max()
    assert rep["qd_rel"] < TOL_QD, rep

    # contact kinematics, from finite differences of poses
    vrel = material_velocities(P, r, h)  # (T-4, F, 3)
    n_in = r.contact_normal[2:-2]
    vn = np.sum(vrel * n_in, -1)
    vt = vrel - vn[..., None] * n_in
    for i in range(F):
        if mode[i] == 0:  # rolling: v = 0, all three components
            rep[f"v_roll{i}"] = np.abs(vrel[:, i]).max()
            assert rep[f"v_roll{i}"] < TOL_VREL, rep
            continue
        # sliding: v_n = 0; f on the cone boundary, its tangential part opposing the slip
        rep[f"vn_slide{i}"] = np.abs(vn[:, i]).max()
        assert rep[f"vn_slide{i}"] < TOL_VREL, rep
        speed = np.linalg.norm(vt[:, i], axis=-1)
        slipping = speed > SLIP_CHECK
        assert slipping.sum() >= 10, f"finger {i} hardly slips: max {speed.max():.2e} m/s"
        f_t, f_n, v_t = ft[2:-2, i][slipping], fn[2:-2, i][slipping], vt[:, i][slipping]
        cos = np.sum(f_t * v_t, -1) / (np.linalg.norm(f_t, axis=-1) * speed[slipping])
        rep[f"slip{i}"] = dict(samples=int(slipping.sum()), speed=speed.max(), cos_max=cos.max())
        rep[f"slip{i}"]["mu_rel"] = np.abs(np.linalg.norm(f_t, axis=-1) / (mu * f_n) - 1).max()
        assert np.all(np.sum(f_t * v_t, -1) <= 0), rep
        assert np.all(cos < -0.999), rep
        assert rep[f"slip{i}"]["mu_rel"] < 1e-9, rep

    # the object's Newton-Euler balance with the returned forces; a, omega, alpha by FD
    m = cfg.object.mass
    gvec = np.asarray(cfg.world.gravity)
    a = d2(r.object_pos, h)
    om, al = object_rates(r.object_rot, h)
    rep["ne_force"] = np.abs(r.force[2:-2].sum(1) + m * gvec - m * a).max()
    Rk = r.object_rot[2:-2]
    Iw = Rk @ ellipsoid_inertia(radii, m) @ np.swapaxes(Rk, 1, 2)
    lever = r.contact_point[2:-2] - r.object_pos[2:-2, None]
    moment = np.cross(lever, r.force[2:-2]).sum(1)
    Iw_om = np.einsum("kab,kb->ka", Iw, om)
    rhs = np.einsum("kab,kb->ka", Iw, al) + np.cross(om, Iw_om)
    rep["ne_moment"] = np.abs(moment - rhs).max()
    assert rep["ne_force"] < TOL_NE_F, rep
    assert rep["ne_moment"] < TOL_NE_M, rep

    # eq. 11: tau = rnea(q, qd, qdd) + sum_i J_i(c_i)^T f_i, first with qdd = FD of qd ...
    qdd = d1(r.qd, h)
    err = 0.0
    for j, k in enumerate(range(2, T - 2)):
        ref = P.rnea(r.q[k], r.qd[k], qdd[j])
        ref = ref + P.contact_torque(r.q[k], r.contact_point[k], r.force[k])
        err = max(err, np.abs(ref - r.tau[k]).max())
    rep["tau_fd"] = err
    assert err < TOL_TAU_FD, rep
    # ... then with the planner's own qdd, at every sample: exact
    qd_p, qdd_flow = planner_rates(S, edge, mode, r.q, t)
    qdd_p = planner_qdd(r.qd, h)
    rep["qd_planner"] = np.abs(qd_p - r.qd).max()
    rep["qdd_fd_vs_planner"] = np.abs(qdd - qdd_p[2:-2]).max()
    rep["qdd_rel"] = np.abs(qdd_p - qdd_flow).max() / np.abs(qdd_flow).max()
    assert rep["qd_planner"] < 1e-12, rep
    assert rep["qdd_rel"] < TOL_QDD, rep
    err = 0.0
    for k in range(T):
        ref = P.rnea(r.q[k], r.qd[k], qdd_p[k])
        ref = ref + P.contact_torque(r.q[k], r.contact_point[k], r.force[k])
        err = max(err, np.abs(ref - r.tau[k]).max())
    rep["tau_exact"] = err
    assert err < TOL_TAU, rep
    return rep


@pytest.mark.parametrize("name", ["small", "slide"])
def test_feasible_edge_physics(S, name):
    """A returned feasible trajectory obeys the contact kinematics, the integration, the
    object's Newton-Euler balance, eq. 11 and every limit (checked with Pinocchio and finite
    differences). "small" returns RRR (the cheapest of its feasible modes); "slide" returns
    SRR, its only feasible mode (RRR collides, RRS and RSR fail FORCE: see
    test_reason_collision_natural and test_force_verdicts_agree_with_clarabel), so the
    sliding checks run on it."""
    e = MAIN.index(name)
    res = S["main"]
    msg = verdicts(S, res, e)
    assert bool(res.reachable[e]), msg
    best = int(res.best[e])
    mode = np.asarray(S["params"].modes[best])
    if name == "small":
        assert S["modes"][best] == "RRR", msg
    else:
        feasible = [m for i, m in enumerate(S["modes"]) if res.feasible[e, i]]
        assert feasible == ["SRR"] and S["modes"][best] == "SRR", msg
        assert np.count_nonzero(mode == 1) == 1
    rep = check_physics(S, row(res, e), row(S["main_edges"], e), mode)
    print(f"\n{name} ({S['modes'][best]}):", rep)
    if name == "slide":  # the sliding contact's checks ran (check_physics: >= 10 slipping samples)
        assert f"slip{int(np.argmax(mode))}" in rep, rep


# ----------------------------------------------------------------------------- 2. reasons


def test_reason_off_plate(S):
    """Direct edge under RRR: a contact rolls off its plate; the returned (RRR) trajectory shows
    the contact inside every plate before first_fail and outside one at it."""
    e = MAIN.index("direct")
    res = S["main"]
    assert S["modes"][0] == "RRR" and int(res.best[e]) == 0
    assert int(res.reason[e, 0]) == Reason.OFF_PLATE, verdicts(S, res, e)
    k = int(res.first_fail[e, 0])
    r = row(res, e)
    P = S["pin"]
    half = P.half[:, :2] - float(S["params"].plate_margin)
    out = []
    for j in range(k + 1):
        u, v, _ = plate_coords(P, r.q[j], r.contact_point[j])
        out.append(np.abs(np.stack([u, v], -1)) - half)  # (F, 2), > 0 off the plate
    out = np.array(out)
    assert np.all(out[:k] <= 1e-12), out[:k].max()
    assert np.any(out[k] > 0), out[k]
    finger, axis = np.unravel_index(np.argmax(out[k]), out[k].shape)
    # docs/design.md, "The system": finger 2's contact leaves across the plate's width at about t = 0.64 s
    assert (finger, axis) == (1, 1), (finger, axis, out[k])
    assert 0.5 <= r.t[k] <= 0.8, r.t[k]


def test_reason_torque(S):
    """Tiny effort limits fail at once; limits between the early and the later torques fail
    exactly where the (unchanged) RRR torques first exceed them."""
    model = S["model"]
    res = run(S, S["main_edges"], model=replace(model, effort=model.effort * 0.01))
    e = MAIN.index("small")
    assert_all_modes(S, res, e, Reason.TORQUE, first_fail=0)
    assert np.any(np.abs(res.tau[e, 0]) > 0.01 * model.effort)
    # exact prediction from the torques of the unconstrained run (the checks do not change the
    # trajectory or the forces): effort = the largest |tau_j| over the first 20 samples
    tau = S["main"].tau[e]  # RRR, the best mode of "small"
    effort = np.abs(tau[:21]).max(0) * (1 + 1e-9) + 1e-12
    over = np.any(np.abs(tau) > effort, axis=1)
    expect = int(np.argmax(over)) if over.any() else S["params"].steps
    res = run(S, S["main_edges"], model=replace(model, effort=effort))
    assert int(res.first_fail[e, 0]) == expect, verdicts(S, res, e)
    assert int(res.reason[e, 0]) == (Reason.TORQUE if over.any() else Reason.OK)
    print(f"\ntorque: RRR first_fail {expect} (t = {S['main'].t[e, min(expect, 50)]:.2f} s)")


def test_reason_force(S):
    """f_max = 1 N: three fingers cannot carry the 9.81 N weight; mu = 1e-3: the object's yaw
    acceleration at t = 0 needs a moment about the vertical that normal forces (whose lines
    cross the ellipsoid's axis of revolution) cannot give. Every mode fails at step 0, and
    Clarabel agrees that no forces in the contact sets meet the wrench there."""
    params = S["params"]
    e = MAIN.index("small")
    r0 = row(S["main"], e)  # RRR at t = 0: the same state whatever the force settings
    edge = row(S["main_edges"], e)
    mode = np.zeros(3, int)
    G, w, slip = force_instance(S, edge, mode, r0.q[0], r0.qd[0], 0.0)
    r, tol = min_residual(S, G, w, mode, slip)
    assert r < 1e-6 * tol  # the nominal settings: feasible
    for field, value in (("f_max", 1.0), ("mu", 1e-3)):
        p = replace(params, solver=replace(params.solver, **{field: f64(value)}))
        res = run(S, S["main_edges"], params=p)
        for e2 in range(E):
            if MAIN[e2] != "direct":  # (the direct edge may fail a kinematic check first)
                assert_all_modes(S, res, e2, Reason.FORCE, first_fail=0)
        r, tol = min_residual(S, G, w, mode, slip, **{field: value})
        assert r > tol, (field, r, tol)
        print(f"\n{field} = {value}: Clarabel's least residual at t = 0: {r:.3e} N (tol {tol:.1e})")


def test_reason_joint_limit(S):
    """Limits of +-0.02 rad around q_A: RRR fails exactly where its (unchanged) joint
    trajectory first leaves them."""
    model, g = S["model"], S["g"]
    d = 0.02
    res = run(S, S["main_edges"], model=replace(model, lower=g.q - d, upper=g.q + d))
    e = MAIN.index("small")
    q = S["main"].q[e]  # RRR
    outside = np.any(np.abs(q - g.q) > d, axis=1)
    assert outside.any()
    expect = int(np.argmax(outside))
    assert expect > 0
    assert int(res.reason[e, 0]) == Reason.JOINT_LIMIT, verdicts(S, res, e)
    assert int(res.first_fail[e, 0]) == expect, verdicts(S, res, e)
    assert np.all(res.reason[e] == Reason.JOINT_LIMIT), verdicts(S, res, e)


def test_reason_collision(S):
    """A clearance larger than the fingers' spacing (0.5 m): every mode fails at step 0."""
    params = S["params"]
    res = run(S, S["main_edges"], params=replace(params, clearance=f64(0.5)))
    e = MAIN.index("small")
    assert_all_modes(S, res, e, Reason.COLLISION, first_fail=0)
    _, face = S["pin"].plates(S["g"].q)
    assert np.linalg.norm(face[0] - face[1]) < 0.5


def test_reason_collision_natural(S):
    """A natural collision: on "slide" RRR fails the clearance check late (step 43 when
    written), a link point of a finger coming within the clearance of the object. Checked
    without the planner's checks: the RRR trajectory rebuilt by the planner's scheme up to
    first_fail (test_force_oracle_tools), the link frames by Pinocchio, the object's pose by
    eqs. 13-16 in numpy, the points of the hand's clearance model (params.body_points): every
    point clear of the object, and the fingers' points of each other, before first_fail, and a
    point within the clearance of the object at it."""
    e = MAIN.index("slide")
    res, params, P = S["main"], S["params"], S["pin"]
    msg = verdicts(S, res, e)
    assert S["modes"][0] == "RRR"
    assert int(res.reason[e, 0]) == Reason.COLLISION, msg
    k = int(res.first_fail[e, 0])
    assert 0 < k < params.steps, msg
    edge = row(S["main_edges"], e)
    qs, t = reconstruct(S, edge, np.zeros(3, int), k)
    clearance = float(params.clearance)
    radii = S["radii"]
    links = np.asarray(params.body_link)
    obj = np.asarray(params.object_points)
    pairs = np.asarray(params.finger_pairs).reshape(-1, 2)
    level_min, pair_min = [], []
    for j in range(k + 1):
        Rl, pl = P.link_poses(qs[j])
        pts = pl[links] + np.einsum("pab,pb->pa", Rl[links], np.asarray(params.body_points))
        x, Rot, *_ = motion(edge, t[j])
        # |A^-1 p| of the points in the object frame: 1 on the surface; the planner's bound
        # 1 + clearance / max(radii) keeps a point at least the clearance off the surface
        level_min.append(np.linalg.norm(((pts[obj] - x) @ Rot) / radii, axis=-1).min())
        pair_min.append(np.linalg.norm(pts[pairs[:, 0]] - pts[pairs[:, 1]], axis=-1).min())
    level_min, pair_min = np.array(level_min), np.array(pair_min)
    bound = 1.0 + clearance / radii.max()
    assert np.all(level_min[:k] >= bound), (msg, level_min[:k].min(), bound)
    assert np.all(pair_min[:k] >= clearance), (msg, pair_min[:k].min())
    assert level_min[k] < bound, (msg, level_min[k], bound)


def test_reason_rank(S):
    """rank_tol = 1e6: no grasp map or hand Jacobian has such a singular value."""
    res = run(S, S["main_edges"], params=replace(S["params"], rank_tol=f64(1e6)))
    for e in range(E):
        assert_all_modes(S, res, e, Reason.RANK, first_fail=0)


def test_reason_contact_lost(S):
    """gap_tol = 1e-15 (below the integration drift), and a start q_A whose plate is 1 mm off."""
    res = run(S, S["main_edges"], params=replace(S["params"], gap_tol=f64(1e-15)))
    e = MAIN.index("small")
    assert_all_modes(S, res, e, Reason.CONTACT_LOST)
    print("\ngap_tol 1e-15:", verdicts(S, res, e))
    assert np.all(res.first_fail[e] <= 2), verdicts(S, res, e)
    # finger 1 joint 2 turned so that its plate leaves the object by about 1 mm
    P, g, model = S["pin"], S["g"], S["model"]
    x0, R0 = S["main_edges"].p_A[0], S["main_edges"].R_A[0]
    j = model.finger_joints[0][1]
    gaps = {}
    for s in (+1, -1):
        q = g.q.copy()
        q[j] += s * 0.005
        gaps[s] = (q, support_gap(P, q, S["radii"], x0, R0))
    q_off, gap = max(gaps.values(), key=lambda x: x[1][0])
    assert gap[0] > 5e-4 and np.all(np.abs(gap[1:]) < 1e-8), gap
    res = run(S, S["edges"](MAIN, q_A=np.stack([q_off] * E)))
    for e in range(E):
        assert_all_modes(S, res, e, Reason.CONTACT_LOST, first_fail=0)


def test_reason_nonfinite(S):
    """NaN / inf in an edge: NONFINITE at step 0, a False verdict (never NaN, no exception),
    and the other rows of the batch unaffected."""
    base = S["edges"](["small"] * E)
    p_B, q_A, dT = base.p_B.copy(), base.q_A.copy(), base.dT.copy()
    p_B[0, 1] = np.nan
    q_A[1, 4] = np.nan
    dT[3] = np.nan
    batches = [
        (S["edges"](["small", "small", "small", "small"], p_B=p_B, q_A=q_A, dT=dT), (0, 1, 3)),
    ]
    base = S["main_edges"]
    R_A, p_A, q_A2 = base.R_A.copy(), base.p_A.copy(), base.q_A.copy()
    R_A[0, 0, 0] = np.nan
    q_A2[2, 0] = np.inf
    p_A[3, 2] = np.nan
    batches.append((S["edges"](MAIN, R_A=R_A, p_A=p_A, q_A=q_A2), (0, 2, 3)))
    for edges, bad in batches:
        res = run(S, edges)
        for e in range(E):
            if e in bad:
                assert_all_modes(S, res, e, Reason.NONFINITE, first_fail=0)
                assert res.feasible.dtype == bool and res.reachable.dtype == bool
        good = [e for e in range(E) if e not in bad][0]
        ref = MAIN.index("small") if edges is batches[0][0] else MAIN.index("slide")
        assert_rows_equal(row(res, good), row(S["main"], ref))


# ----------------------------------------------------------------------------- 3. direct edge


def test_direct_edge_fails_every_mode(S):
    """The paper's tree had to grow: init -> goal is unreachable in every mode; RRR rolls a
    contact off its plate."""
    e = MAIN.index("direct")
    res = S["main"]
    msg = verdicts(S, res, e)
    print("\ndirect edge:", msg)
    assert not bool(res.reachable[e]), msg
    assert np.all(~res.feasible[e]), msg
    assert np.all(res.reason[e] != Reason.OK) and np.all(res.first_fail[e] < S["params"].steps), msg
    assert int(res.reason[e, 0]) == Reason.OFF_PLATE, msg


# ----------------------------------------------------------------------------- 4. batching


def assert_rows_equal(a, b, atol=1e-12):
    for name in (
        "feasible",
        "first_fail",
        "reason",
        "reachable",
        "best",
    ):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("cost", *R.EDGE_KEYS, "q_B"):
        np.testing.assert_allclose(
            getattr(a, name), getattr(b, name), rtol=atol, atol=atol, err_msg=name
        )


def test_batch_rows_independent_of_position(S):
    """The same edges at other positions of another E = 4 batch give the same answers (to
    1e-12), and a new batch of the same size compiles nothing."""
    perm = [3, 2, 0, 1]
    edges = jax.tree.map(lambda a: a[np.array(perm)], S["main_edges"])
    res = run(S, edges)
    worst = 0.0
    for i, e in enumerate(perm):
        assert_rows_equal(row(res, i), row(S["main"], e))
        for name in ("q", "qd", "tau", "force"):
            worst = max(worst, np.abs(getattr(res, name)[i] - getattr(S["main"], name)[e]).max())
    print(f"\nbatch position: worst trajectory difference {worst:.1e}")


def test_optimal_cm(S):
    """OPTIMAL_CM: best = argmin of cost over feasible modes; cost = the trapezoid integral of
    tau^T W tau over t (recomputed from res.tau); infeasible modes cost inf; W is traced."""
    res = S["main"]
    T = S["params"].steps
    W = np.asarray(S["params"].W)
    for e in range(E):
        msg = verdicts(S, res, e)
        feas = res.feasible[e]
        assert bool(res.reachable[e]) == bool(feas.any()), msg
        np.testing.assert_array_equal(res.first_fail[e] == T, feas)
        np.testing.assert_array_equal(res.reason[e] == 0, feas)
        assert np.all(np.isinf(res.cost[e][~feas])), msg
        assert np.all(np.isfinite(res.cost[e][feas]) & (res.cost[e][feas] > 0)), msg
        if not feas.any():
            assert int(res.best[e]) == 0
            continue
        best = int(res.best[e])
        assert feas[best] and best == int(np.argmin(np.where(feas, res.cost[e], np.inf))), msg
        L = np.sum(W * res.tau[e] ** 2, -1)
        cost = np.sum(0.5 * (L[1:] + L[:-1]) * np.diff(res.t[e]))
        np.testing.assert_allclose(res.cost[e, best], cost, rtol=1e-12)
    # W is traced: doubling it doubles every cost (the optimal forces do not change but for
    # the relative weight of the solver's eps |f|^2), and recompiles nothing
    p = replace(S["params"], W=S["params"].W * 2.0)
    res2 = run(S, S["main_edges"], params=p)
    np.testing.assert_array_equal(res2.feasible, res.feasible)
    feas = res.feasible
    np.testing.assert_allclose(res2.cost[feas], 2 * res.cost[feas], rtol=1e-4)


# ----------------------------------------------------------------------------- FORCE oracle


def test_force_oracle_tools(S):
    """The tools of the FORCE oracle: the reconstruction of a mode's trajectory reproduces the
    returned RRR trajectory of the direct edge, and the Pinocchio-built force problem is met by
    the returned forces within the solver's acceptance threshold at every sample before the
    failure."""
    e = MAIN.index("direct")
    res = S["main"]
    k = int(res.first_fail[e, 0])
    edge = row(S["main_edges"], e)
    mode = np.asarray(S["params"].modes[0])
    qs, t = reconstruct(S, edge, mode, k)
    np.testing.assert_allclose(qs, res.q[e, : k + 1], rtol=0, atol=1e-10)
    for j in range(0, k, 4):
        G, w, _ = force_instance(S, edge, mode, res.q[e, j], res.qd[e, j], t[j])
        f_world = res.force[e, j]
        x = res.object_pos[e, j]
        wf = np.concatenate([f_world.sum(0), np.cross(res.contact_point[e, j] - x, f_world).sum(0)])
        length = np.sqrt(np.sum(G[3:] ** 2) / np.sum(G[:3] ** 2))
        Sd = np.r_[1.0, 1.0, 1.0, [1 / length] * 3]
        tol = float(S["params"].solver.res_tol) * (np.linalg.norm(Sd * w) + 3 * 0.1)
        assert np.linalg.norm(Sd * (wf - w)) <= tol, j


# With 10 x 20 ADMM steps the solver reported FORCE on sliding modes where Clarabel met the
# wrench to 1e-10 (residuals 1.2-7x the threshold, not converged); 20 x 20 (the config now)
# agrees with Clarabel on every FORCE verdict below.


def test_force_verdicts_agree_with_clarabel(S):
    """Wherever reachable() reports FORCE, no forces in the contact sets meet the object's
    wrench at that step: the mode's trajectory is reconstructed up to first_fail, the force
    problem built with Pinocchio, and Clarabel's least residual must not be far below the
    planner's acceptance threshold (below 1 % of it counts as a false FORCE verdict)."""
    batches = [("main", S["main_edges"], S["main"])]
    edges2 = S["edges"](["mixed", "small", "small_b", "small"])
    batches.append(("second", edges2, run(S, edges2)))
    checked, false = [], []
    for tag, edges, res in batches:
        for e in range(E):
            for i, mode in enumerate(S["params"].modes):
                if int(res.reason[e, i]) != Reason.FORCE:
                    continue
                k = int(res.first_fail[e, i])
                edge, mode = row(edges, e), np.asarray(mode)
                qs, t = reconstruct(S, edge, mode, k)
                qd = planner_vel(S, edge, mode, qs[k], t[k])
                G, w, slip = force_instance(S, edge, mode, qs[k], qd, t[k])
                r, tol = min_residual(S, G, w, mode, slip)
                line = (
                    f"{tag}[{e}] {S['modes'][i]} step {k}: least residual {r:.2e} N, tol {tol:.2e}"
                )
                checked.append(line)
                if r < 0.01 * tol:
                    false.append(line)
    print("\nFORCE verdicts checked:\n" + "\n".join(checked))
    assert checked
    assert not false, "FORCE reported where Clarabel finds forces:\n" + "\n".join(false)


def test_grouped_chunks_equal_one_pass(S):
    """From 17 instances on, a chunk runs only its live instances, gathered into groups
    (local_planner.grouped_chunk): every instance's verdict, first failing step, reason, cost
    and samples are those of the one pass over all instances (the main batch's). Groups of 12
    of 32 instances: three groups in the first chunk, the last overlapping the one before (its
    repeated instances masked), fewer later as instances fail."""
    perm = np.array([2, 0, 3, 1])
    main = jax.tree.map(jnp.asarray, S["main_edges"])
    edges = jax.tree.map(lambda a: jnp.concatenate([a, a[perm]]), main)  # E = 8, B = 32
    model, params = S["model"], S["params"]
    N = len(params.modes)

    @jax.jit
    def grouped(edges):
        edge_b, mode_b, _ = R._choices(params, edges)
        b = R.instances(params, edge_b, mode_b)
        K = R._chunks(params)[1]
        s = jax.lax.while_loop(
            lambda s: jnp.any(s.alive) & (s.k < K),
            lambda s: R.grouped_chunk(model, params, b, s, 12),
            R.initial_state(model, params, b),
        )
        return R.instance_result(params, edge_b, s)

    got = _np(grouped(edges))
    want = S["main"]
    rows = np.concatenate([np.arange(E), perm])
    shape = lambda a: a.reshape(2 * E, N, *a.shape[1:])  # noqa: E731
    for name in ("feasible", "first_fail", "reason"):
        np.testing.assert_array_equal(shape(getattr(got, name)), getattr(want, name)[rows], name)
    np.testing.assert_allclose(shape(got.cost), want.cost[rows], rtol=1e-12)
    assert 0 < want.feasible.sum() < want.feasible.size  # modes that fail and modes that pass
    for e in range(2 * E):
        if want.reachable[rows[e]]:
            m = int(want.best[rows[e]])
            for name in ("q", "qd", "tau", "force"):
                np.testing.assert_allclose(
                    shape(getattr(got.samples, name))[e, m],
                    getattr(want, name)[rows[e]],
                    rtol=1e-12,
                    atol=1e-12,
                    err_msg=name,
                )


def test_geometric_checks_batch_equals_vmap(S):
    """The geometric checks are one body for any batch shape: on a batch (B,) (what REACHABLE
    runs: the rank margins and clearances in the batch-minor layout) they give, lane by lane,
    their answers on single steps (a batch of one, vmapped), ``plates=False``: 64 random
    states around the main edges' samples (joint angles and object poses perturbed, every
    mode), under tolerances drawn per call so that each check fails at some lanes and passes
    at others. The margins themselves are tested against numpy's singular values
    (tests/test_contact.py)."""
    model, params = S["model"], S["params"]
    modes = np.asarray(params.modes)
    rng = np.random.default_rng(7)
    B = 64
    edges = jax.tree.map(lambda a: jnp.asarray(a[rng.integers(0, E, size=B)]), S["main_edges"])
    mode = jnp.asarray(modes[rng.integers(0, len(modes), size=B)], jnp.int32)
    q = edges.q_A + 0.15 * jnp.asarray(rng.normal(size=edges.q_A.shape))
    t = edges.dT * jnp.asarray(rng.uniform(0, 1, size=B))

    @jax.jit
    def both(params, mode, q, t):
        inst = jax.vmap(lambda e, m, q, t: R.velocity_field(model, params, e, m, q, t)[1])(
            edges, mode, q, t
        )
        one = lambda m, q, i: R.geometric_checks(model, params, m, q, i, False)  # noqa: E731
        return one(mode, q, inst), jax.vmap(one)(mode, q, inst)

    # tolerances at which every check fails at some of these lanes and passes at others
    loose = replace(params, gap_tol=f64(0.03), rank_tol=f64(0.05), clearance=f64(0.01))
    got, want = _np(both(loose, mode, q, t))
    split = 0
    for name, g, w in zip(got._fields, got, want, strict=True):
        assert g.shape == (B,), name
        np.testing.assert_array_equal(g, w, err_msg=name)
        split += 0 < w.sum() < B
    assert split == 5, [int(w.sum()) for w in want]
    for p in (params, replace(params, clearance=f64(0.0), plate_margin=f64(-1.0))):
        got, want = _np(both(p, mode, q, t))
        for name, g, w in zip(got._fields, got, want, strict=True):
            np.testing.assert_array_equal(g, w, err_msg=name)

    # batch shape (8, 8) against (64,), the plates included, some contacts not judged (a
    # judged contact alone decides on_plate and touching: all unjudged pass them)
    judged = jnp.asarray(rng.uniform(size=(B, mode.shape[1])) < 0.6)

    @jax.jit
    def shapes(params, mode, q, t, judged):
        inst = jax.vmap(lambda e, m, q, t: R.velocity_field(model, params, e, m, q, t)[1])(
            edges, mode, q, t
        )
        sq = lambda a: a.reshape(8, 8, *a.shape[1:])  # noqa: E731
        flat = R.geometric_checks(model, params, mode, q, inst, judged=judged)
        square = R.geometric_checks(
            model, params, sq(mode), sq(q), jax.tree.map(sq, inst), judged=sq(judged)
        )
        none = R.geometric_checks(model, params, mode, q, inst, judged=jnp.zeros_like(judged))
        return flat, square, none

    flat, square, none = _np(shapes(loose, mode, q, t, judged))
    for name, f, g in zip(flat._fields, flat, square, strict=True):
        assert g.shape == (8, 8), name
        np.testing.assert_array_equal(g.reshape(B), f, err_msg=name)
    assert none.on_plate.all() and none.touching.all()
    assert not flat.on_plate.all() and not flat.touching.all()


@pytest.mark.parametrize("targets", [False, True])
def test_velocity_field_batch_equals_vmap(S, targets):
    """REACHABLE's batched velocity field (the kinematics vmapped, the linear algebra
    batch-minor) gives, lane by lane, ``velocity_field``'s qd and kinematics to rounding (the
    same linear algebra on a batch of one, vmapped; its own oracle is numpy's, in
    test_field_solve_against_numpy): 64 random states around the main edges' grasps, every
    mode, at random times, with the plate centres or random slip targets as the re-centring's
    goal."""
    model, params = S["model"], S["params"]
    modes = np.asarray(params.modes)
    rng = np.random.default_rng(11 + targets)
    B = 64
    edges = jax.tree.map(lambda a: jnp.asarray(a[rng.integers(0, E, size=B)]), S["main_edges"])
    mode = jnp.asarray(modes[rng.integers(0, len(modes), size=B)], jnp.int32)
    q = edges.q_A + 0.1 * jnp.asarray(rng.normal(size=edges.q_A.shape))
    t = edges.dT * jnp.asarray(rng.uniform(0, 1, size=B))
    xi = jax.vmap(geometry.edge_rotation)(edges.R_A, edges.R_B)
    F = mode.shape[1]
    target = jnp.asarray(rng.uniform(-0.01, 0.01, size=(B, F, 2))) if targets else None

    @jax.jit
    def both(mode, q, t, target):
        one = lambda e, m, q, t, xi, g: R.velocity_field(model, params, e, m, q, t, xi, g)  # noqa: E731
        axes = (0, 0, 0, 0, 0, None if target is None else 0)
        want = jax.vmap(one, in_axes=axes)(edges, mode, q, t, xi, target)
        return R.velocity_field_batch(model, params, edges, mode, q, t, xi, target), want

    (qd, inst), (qd_ref, inst_ref) = _np(both(mode, q, t, target))
    assert qd.shape == (B, q.shape[1])
    scale = np.max(np.abs(qd_ref), axis=1, keepdims=True)
    # one program compiled for B lanes and for one (vmapped): rounding of a few 9x9
    # eliminations (condition ~1e3), far below 1e-10
    np.testing.assert_array_less(np.abs(qd - qd_ref), np.broadcast_to(1e-10 * scale, qd.shape))
    for a, b in zip(jax.tree.leaves(inst), jax.tree.leaves(inst_ref), strict=True):
        np.testing.assert_array_equal(a, b)  # the same vmapped kinematics
    assert np.mean(scale > 1e-6) > 0.9  # the hand moves (t = 0 or dT alone would be at rest)
    assert np.any(np.asarray(mode) == 1) and np.any(np.asarray(mode) == 0)


def _np_field(A, mask, b, J_uv, s2, uv_rate, damping):
    """The velocity field's linear algebra in numpy (LAPACK solves): the minimum-norm qd0 of
    the active rows, then the re-centring in their null space."""
    n = A.shape[0]
    K = A @ A.T + np.diag(1.0 - mask) + 1e-12 * np.eye(n)
    qd0 = A.T @ np.linalg.solve(K, mask * b)
    P = np.eye(A.shape[1]) - A.T @ np.linalg.solve(K, A)
    JN = (J_uv * s2[:, None]) @ P
    K2 = JN @ JN.T + damping * np.eye(JN.shape[0])
    return qd0 + JN.T @ np.linalg.solve(K2, s2 * (uv_rate - J_uv @ qd0)), qd0, P


def test_field_solve_against_numpy():
    """``_field_solve_batch`` (REACHABLE's) and ``_field_solve`` (one instant: the same on a
    batch of one) against the formula in numpy, on random tasks of every mode (rolling rows
    x, y, z; sliding rows z alone): qd to 1e-9 of its scale; the minimum-norm part meets the
    active rows (A qd0 = b there) and the null-space projector annihilates them (A P = 0)."""
    rng = np.random.default_rng(5)
    B, F, J = 12, 3, 9
    n = 3 * F
    sliding = rng.integers(0, 2, size=(B, F)).astype(float)
    mask = np.stack([np.stack([1 - sl, 1 - sl, np.ones(F)], axis=-1).reshape(n) for sl in sliding])
    A = rng.normal(size=(B, n, J)) * mask[:, :, None]
    task = _FieldTask(
        A=jnp.asarray(A), mask=jnp.asarray(mask), b=jnp.asarray(rng.normal(size=(B, n))),
        J_uv=jnp.asarray(rng.normal(size=(B, 2 * F, J))),
        s2=jnp.asarray(np.repeat(sliding, 2, axis=1)),
        uv_rate=jnp.asarray(rng.normal(size=(B, 2 * F))), damping=jnp.full((B,), 1e-3),
    )  # fmt: skip
    got = np.asarray(jax.jit(_field_solve_batch)(task))
    one = jax.jit(_field_solve)
    for i in range(B):
        lane = [np.asarray(x[i]) for x in task]
        want, qd0, P = _np_field(*lane)
        scale = 1 + np.abs(want).max()
        np.testing.assert_allclose(got[i], want, atol=1e-9 * scale, rtol=0)
        single = np.asarray(one(_FieldTask(*(x[i] for x in task))))
        np.testing.assert_allclose(single, want, atol=1e-9 * scale, rtol=0)
        act = lane[1] > 0
        np.testing.assert_allclose((lane[0] @ qd0)[act], lane[2][act], atol=1e-9 * scale)
        np.testing.assert_allclose((lane[0] @ P)[act], 0.0, atol=1e-9)
    assert sliding.any() and (~sliding.astype(bool)).any()
