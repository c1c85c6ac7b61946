"""REACHABLE and OPTIMAL_CM: the batched local planner (paper Fig. 5, section III.B).

For an edge X_A -> X_B (object poses) and the hand state q_A at X_A, GENERATE_TRAJ gives the
object trajectory of eqs. (13)-(16); then for every admissible contact mode at once (vmap) the
joint trajectory is integrated from q_A (eq. 5 per step, lax.scan: rolling is non-holonomic)
and every step is checked (vmap over steps): rank conditions (8)-(9), the contact inside the
plate, joint limits, contact kept, no link in the object and no two fingers too close, the
force distribution (eqs. 6, 7, 10, 11), torque limits. A mode reaches X_B only if every step
passes; OPTIMAL_CM picks the feasible mode of least cost J (eq. 20).

The axes, in one place (:func:`reachable`): edges (E) -> modes (N) -> steps (T).

Joint velocities (one instant, one mode; DESIGN section 2): the active rows of eq. (5),
``J_A qd = G_A^T V_O`` with Baumgarte feedback ``+ k_b gap`` on every normal row, solved for the
minimum-norm ``qd``; a sliding finger's remaining freedom (null space of the active rows) tracks
the object tangentially and moves its contact toward the plate centre,
``J_t qd ~ G_t^T V_O + k(t) uv`` (damped least squares, gain ``k(t)`` scaled with the
trajectory's speed profile d'(t) so that it vanishes at both ends). Integration: explicit
midpoint (second order); accelerations by forward-mode differentiation of the velocity field.
"""

from __future__ import annotations

import enum

import jax
import jax.numpy as jnp
import numpy as np

from . import dynamics, ellipsoid, friction
from ._pytree import pytree_dataclass, static
from .contact import (
    SLIDING,
    admissible_modes,
    contact_state,
    grasp_map,
    hand_jacobian,
    rank_margins,
    row_mask,
)
from .geometry import ObjectState, edge_times, edge_trajectory, smoothstep
from .hand import HandModel
from .linalg import cho_solve, cholesky, spd_solve


class Reason(enum.IntEnum):
    """Why a step fails, in the order checked (the first that applies is reported)."""

    OK = 0
    NONFINITE = 1  # a NaN or infinity in the state, forces or torques
    RANK = 2  # G_A not of rank 6 (eq. 8) or J_A not of full row rank (eq. 9)
    OFF_PLATE = 3  # the contact point left the plate rectangle
    JOINT_LIMIT = 4  # a joint angle outside its URDF limits
    CONTACT_LOST = 5  # |plate-object distance| above gap_tol (integration drift)
    COLLISION = 6  # a link inside the object, or two fingers closer than the clearance
    FORCE = 7  # no contact forces in the cones/rays balance the object (eqs. 6, 7, 10)
    TORQUE = 8  # |tau| above a URDF effort limit


REASON_NAMES = {r.value: r.name.lower().replace("_", " ") for r in Reason}


@pytree_dataclass
class LocalPlannerParams:
    """Numbers of the local planner; floats are traced (a change never recompiles).

    Attributes (shape):
      radii (3,), mass (), inertia (3, 3): the ellipsoid; gravity (3,) in {U}
      W (J,) torque weights of the cost (eq. 20)
      gap_tol, plate_margin, clearance, rank_tol: check tolerances [m, m, m, -]
      baumgarte [1/s], recentre_gain [1/s], recentre_damping [m^2]
      solver: friction.SolverSettings
      body_points (P, 3): sample points on the links, in their link frames
    Static:
      steps: samples per edge T; modes: (N, F) admissible modes (eq. 19)
      body_link (P,): link of each body point; object_pairs: indices of points checked against
      the object; finger_pairs (K, 2): point pairs on different fingers checked for clearance
    """

    radii: jnp.ndarray
    mass: jnp.ndarray
    inertia: jnp.ndarray
    gravity: jnp.ndarray
    W: jnp.ndarray
    gap_tol: jnp.ndarray
    plate_margin: jnp.ndarray
    clearance: jnp.ndarray
    rank_tol: jnp.ndarray
    baumgarte: jnp.ndarray
    recentre_gain: jnp.ndarray
    recentre_damping: jnp.ndarray
    solver: friction.SolverSettings
    body_points: jnp.ndarray
    steps: int = static()
    modes: tuple = static()
    body_link: tuple = static()
    object_points: tuple = static()
    finger_pairs: tuple = static()


def body_points(model: HandModel, per_segment: int = 5):
    """Host: sample points on each finger for the clearance checks.

    Non-leaf links: ``per_segment`` points on the segment from the link origin to each child
    joint (checked against the object, and between fingers unless the link hangs off the palm:
    the first links of the paper's hand share their base point by design). Plates: the face's
    corners, edge midpoints and centre (between fingers only: a plate touching a convex object
    at a face point lies on the far side of the tangent plane).
    Returns (link (P,), local (P, 3), finger (P,), on_object (P,) bool, between (P,) bool).
    """
    finger_of = {}
    for f, joints in enumerate(model.finger_joints):
        for j in joints:
            finger_of.setdefault(j, f)
    links, local, finger, on_obj, between = [], [], [], [], []
    leaf_index = {leaf: i for i, leaf in enumerate(model.leaf)}
    for l in range(model.n_joints):
        children = [c for c in range(model.n_joints) if model.parent[c] == l]
        if l in leaf_index:
            i = leaf_index[l]
            hx, hy, hz = np.asarray(model.plate_size[i]) / 2
            Rb, pb = np.asarray(model.plate_R[i]), np.asarray(model.plate_p[i])
            for u in (-hx, 0.0, hx):
                for v in (-hy, 0.0, hy):
                    links.append(l)
                    local.append(pb + Rb @ np.array([u, v, hz]))
                    finger.append(finger_of.get(l, -1))
                    on_obj.append(False)
                    between.append(True)
            continue
        for c in children:
            end = np.asarray(model.origin_p[c])
            for s in np.linspace(0.0, 1.0, per_segment):
                links.append(l)
                local.append(s * end)
                finger.append(finger_of.get(l, -1))
                on_obj.append(True)
                between.append(model.parent[l] >= 0)
    return (np.array(links), np.array(local), np.array(finger), np.array(on_obj), np.array(between))


def params_from_config(cfg, model: HandModel, dtype=jnp.float64) -> LocalPlannerParams:
    """The local planner's parameters from a validated config and its hand."""
    c = cfg.contact
    links, local, finger, on_obj, between = body_points(model)
    pairs = [
        (a, b)
        for a in range(len(links))
        for b in range(a + 1, len(links))
        if between[a] and between[b] and finger[a] != finger[b]
    ]
    modes = admissible_modes(model.n_fingers, model.n_joints)
    radii = jnp.asarray(cfg.object.radii, dtype)
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return LocalPlannerParams(
        radii=radii,
        mass=f(cfg.object.mass),
        inertia=ellipsoid.inertia(radii, f(cfg.object.mass)),
        gravity=f(cfg.world.gravity),
        W=f(cfg.cost.torque_weights),
        gap_tol=f(c.gap_tol),
        plate_margin=f(c.plate_margin),
        clearance=f(c.clearance),
        rank_tol=f(c.rank_tol),
        baumgarte=f(20.0),
        recentre_gain=f(cfg.planner.recentre_gain),
        recentre_damping=f(1e-3),
        solver=solver_settings(cfg, dtype),
        body_points=f(local),
        steps=cfg.trajectory.steps,
        modes=tuple(tuple(int(x) for x in m) for m in modes),
        body_link=tuple(int(x) for x in links),
        object_points=tuple(int(i) for i in np.nonzero(on_obj)[0]),
        finger_pairs=tuple(pairs),
    )


def solver_settings(cfg, dtype=jnp.float64) -> friction.SolverSettings:
    """friction.SolverSettings from the config's ``contact`` and ``solver`` sections."""
    c, s = cfg.contact, cfg.solver
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return friction.SolverSettings(
        outer_iterations=s.outer_iterations,
        inner_iterations=s.inner_iterations,
        eps=f(s.eps),
        rho=f(s.rho),
        alpha=f(s.relaxation),
        mu=f(c.friction),
        f_min=f(c.f_min),
        f_max=f(c.f_max),
        res_tol=f(s.tol_residual),
        step_tol=f(s.tol_step),
        slip_tol=f(c.slip_tol),
    )


@pytree_dataclass
class Edge:
    """One local-planning problem (batched by a leading axis E).

    p_A, p_B (3,), R_A, R_B (3, 3): object poses in {U}; q_A (J,): hand at X_A; dT (): duration.
    """

    p_A: jnp.ndarray
    R_A: jnp.ndarray
    p_B: jnp.ndarray
    R_B: jnp.ndarray
    q_A: jnp.ndarray
    dT: jnp.ndarray


@pytree_dataclass
class ReachResult:
    """REACHABLE's answer for a batch of E edges, N modes, T steps, F fingers, J joints.

    Per mode:  feasible (E, N) bool; first_fail (E, N) int (T when none); reason (E, N) int
               (:class:`Reason` at first_fail); cost (E, N) (J of eq. 20, inf when infeasible)
    Overall:   reachable (E,) bool; best (E,) int mode index (OPTIMAL_CM; 0 when unreachable)
    Chosen mode's trajectories (of mode ``best``), T samples including both ends:
               t (E, T); q, qd, tau (E, T, J); force (E, T, F, 3) finger-on-object forces in {U};
               contact_point, contact_normal (E, T, F, 3) (normal into the object);
               object_pos (E, T, 3); object_rot (E, T, 3, 3); q_B (E, J) = q[:, -1]
    """

    feasible: jnp.ndarray
    first_fail: jnp.ndarray
    reason: jnp.ndarray
    cost: jnp.ndarray
    reachable: jnp.ndarray
    best: jnp.ndarray
    t: jnp.ndarray
    q: jnp.ndarray
    qd: jnp.ndarray
    tau: jnp.ndarray
    force: jnp.ndarray
    contact_point: jnp.ndarray
    contact_normal: jnp.ndarray
    object_pos: jnp.ndarray
    object_rot: jnp.ndarray
    q_B: jnp.ndarray


# ----------------------------------------------------------------------------- one instant


def _instant_kinematics(model, params, mode, q, X: ObjectState):
    cs = contact_state(model, params.radii, q, X.pos, X.rot)
    G = grasp_map(cs.point, cs.frame, X.pos)
    J = hand_jacobian(model, cs)
    return cs, G, J


def joint_velocity(model: HandModel, params: LocalPlannerParams, edge: Edge, mode, q, t):
    """qd (J,) at time t of the edge, one mode (eqs. 3-5 with Baumgarte and re-centring)."""
    X = edge_trajectory(edge.p_A, edge.R_A, edge.p_B, edge.R_B, t, edge.dT)
    cs, G, J = _instant_kinematics(model, params, mode, q, X)
    dt = q.dtype
    n = G.shape[1]
    F = n // 3
    mask = row_mask(mode).astype(dt)
    V = jnp.concatenate([X.vel, X.omega])
    normal_rows = jnp.tile(jnp.array([0.0, 0.0, 1.0], dt), F)
    _, d_s, _ = smoothstep(t / edge.dT)
    profile = d_s / 1.5  # the trajectory's speed profile, peak 1 at mid-edge, 0 at the ends
    # Baumgarte feedback on the normal rows keeps the contacts at the position level; scaled by
    # the speed profile so the hand is at rest at both ends of the edge, as the object is
    b = G.T @ V + params.baumgarte * profile * normal_rows * jnp.repeat(cs.gap, 3)
    A = J * mask[:, None]
    eye_n = jnp.eye(n, dtype=dt)
    K = A @ A.T + jnp.diag(1.0 - mask) + 1e-12 * eye_n
    Lk = cholesky(K)
    qd0 = A.T @ cho_solve(Lk, mask * b)
    P = jnp.eye(q.shape[0], dtype=dt) - A.T @ cho_solve(Lk, A)  # null-space projector
    # secondary task, sliding fingers only: move the contact on the plate toward its centre,
    # d(uv)/dt = -k(t) uv, with the exact plate-coordinate kinematics (the contact also moves
    # across the plate as the object turns relative to it: feed that forward)
    sliding = (jnp.asarray(mode) == SLIDING).astype(dt)
    s2 = jnp.repeat(sliding, 2)

    def uv_of(qq, tt):
        Xt = edge_trajectory(edge.p_A, edge.R_A, edge.p_B, edge.R_B, tt, edge.dT)
        return contact_state(model, params.radii, qq, Xt.pos, Xt.rot).uv.reshape(-1)

    J_uv = jax.jacfwd(uv_of)(q, t)  # (2F, J)
    _, duv_dt = jax.jvp(lambda tt: uv_of(q, tt), (t,), (jnp.ones_like(t),))
    gain = params.recentre_gain * profile
    b2 = s2 * (-gain * cs.uv.reshape(-1) - duv_dt - J_uv @ qd0)
    JN = (J_uv * s2[:, None]) @ P
    K2 = JN @ JN.T + params.recentre_damping * jnp.eye(2 * F, dtype=dt)
    return qd0 + JN.T @ spd_solve(K2, b2)


def _check_instant(model, params, edge, mode, q, qd, qdd, X: ObjectState):
    """One step, one mode: (reason code (), cost integrand (), f contact-frame (F,3), tau (J,),
    contact point (F,3), normal (F,3), force in {U} (F,3))."""
    dt = q.dtype
    cs, G, J = _instant_kinematics(model, params, mode, q, X)
    F = cs.point.shape[0]
    mask = row_mask(mode)
    sigma_G, sigma_J = rank_margins(G, J, mask)
    rank_ok = (sigma_G > params.rank_tol) & (sigma_J > params.rank_tol)
    half = jnp.asarray(model.plate_size, dt)[:, :2] / 2 - params.plate_margin
    on_plate = jnp.all(jnp.abs(cs.uv) <= half)
    in_limits = jnp.all((q >= jnp.asarray(model.lower, dt)) & (q <= jnp.asarray(model.upper, dt)))
    touching = jnp.all(jnp.abs(cs.gap) <= params.gap_tol)
    # clearance: link points vs the object, and points of different fingers
    links = np.asarray(params.body_link)
    pts = cs.link_p[links] + jnp.einsum("pab,pb->pa", cs.link_R[links], params.body_points)
    obj = np.asarray(params.object_points)
    local = jnp.einsum("ba,pb->pa", X.rot, pts[obj] - X.pos)
    lvl = ellipsoid.level(params.radii, local)
    clear_obj = jnp.all(lvl >= 1.0 + params.clearance / jnp.max(params.radii))
    pairs = np.asarray(params.finger_pairs).reshape(-1, 2)
    dist = jnp.linalg.norm(pts[pairs[:, 0]] - pts[pairs[:, 1]], axis=-1)
    clear_fingers = jnp.all(dist >= params.clearance)
    # forces (eqs. 6, 7, 10, 11)
    V = jnp.concatenate([X.vel, X.omega])
    v_rel = (G.T @ V - J @ qd).reshape(F, 3)
    sliding = jnp.asarray(mode) == SLIDING
    w = dynamics.object_wrench(
        params.mass, params.inertia, X.rot, X.acc, X.omega, X.alpha, params.gravity
    )
    tau0 = dynamics.inverse_dynamics(model, q, qd, qdd, params.gravity)
    # a sliding contact's rows: only z is constrained, so its tangential force follows eq. (7)
    sol = friction.solve_forces(G, w, J, tau0, params.W, sliding, v_rel[:, :2], params.solver)
    torque_ok = jnp.all(jnp.abs(sol.tau) <= jnp.asarray(model.effort, dt))
    f = sol.f.reshape(F, 3)
    f_world = jnp.einsum("fab,fb->fa", cs.frame, f)
    finite = (
        jnp.all(jnp.isfinite(q))
        & jnp.all(jnp.isfinite(qd))
        & jnp.all(jnp.isfinite(qdd))
        & jnp.all(jnp.isfinite(sol.tau))
        & jnp.all(jnp.isfinite(f))
    )
    checks = [
        finite,
        rank_ok,
        on_plate,
        in_limits,
        touching,
        clear_obj & clear_fingers,
        sol.feasible,
        torque_ok,
    ]
    reason = jnp.int32(0)
    for code, ok in reversed(list(enumerate(checks, start=1))):
        reason = jnp.where(ok, reason, jnp.int32(code))
    return reason, sol.cost, sol.tau, cs.point, cs.frame[:, :, 2], f_world


# ----------------------------------------------------------------------------- one edge, one mode


def _edge_mode(model, params, edge: Edge, mode):
    T = params.steps
    t = edge_times(T, edge.dT, dtype=edge.q_A.dtype)
    h = t[1] - t[0]

    def vel(q, tt):
        return joint_velocity(model, params, edge, mode, q, tt)

    def step(q, tt):
        k1 = vel(q, tt)
        q_next = q + h * vel(q + 0.5 * h * k1, tt + 0.5 * h)
        return q_next, q

    q_last, qs = jax.lax.scan(step, edge.q_A, t[:-1])
    qs = jnp.concatenate([qs, q_last[None]], axis=0)  # (T, J)

    def derivs(q, tt):
        qd, qdd = jax.jvp(vel, (q, tt), (vel(q, tt), jnp.ones_like(tt)))
        return qd, qdd

    qd, qdd = jax.vmap(derivs)(qs, t)
    X = edge_trajectory(edge.p_A, edge.R_A, edge.p_B, edge.R_B, t, edge.dT)
    reason, L, tau, point, normal, force = jax.vmap(
        lambda q_, qd_, qdd_, X_: _check_instant(model, params, edge, mode, q_, qd_, qdd_, X_)
    )(qs, qd, qdd, X)
    ok = reason == 0
    feasible = jnp.all(ok)
    first_fail = jnp.where(feasible, T, jnp.argmax(~ok))
    code = jnp.where(feasible, 0, reason[jnp.clip(first_fail, 0, T - 1)])
    cost = jnp.sum(0.5 * (L[1:] + L[:-1]) * (t[1:] - t[:-1]))  # trapezoid of eq. (20)
    cost = jnp.where(feasible & jnp.isfinite(cost), cost, jnp.inf)
    feasible = feasible & jnp.isfinite(cost)
    return dict(
        feasible=feasible,
        first_fail=first_fail,
        reason=code,
        cost=cost,
        t=t,
        q=qs,
        qd=qd,
        tau=tau,
        force=force,
        contact_point=point,
        contact_normal=normal,
        object_pos=X.pos,
        object_rot=X.rot,
    )


def _edge(model, params, edge: Edge):
    modes = jnp.asarray(np.array(params.modes, dtype=np.int32))
    per = jax.vmap(lambda m: _edge_mode(model, params, edge, m))(modes)  # axis 0: modes
    reachable_ = jnp.any(per["feasible"])
    best = jnp.argmin(per["cost"])
    best = jnp.where(reachable_, best, 0)
    pick = lambda x: x[best]  # noqa: E731
    return ReachResult(
        feasible=per["feasible"],
        first_fail=per["first_fail"],
        reason=per["reason"],
        cost=per["cost"],
        reachable=reachable_,
        best=best,
        t=pick(per["t"]),
        q=pick(per["q"]),
        qd=pick(per["qd"]),
        tau=pick(per["tau"]),
        force=pick(per["force"]),
        contact_point=pick(per["contact_point"]),
        contact_normal=pick(per["contact_normal"]),
        object_pos=pick(per["object_pos"]),
        object_rot=pick(per["object_rot"]),
        q_B=pick(per["q"])[-1],
    )


@jax.jit
def reachable(model: HandModel, params: LocalPlannerParams, edges: Edge) -> ReachResult:
    """REACHABLE + OPTIMAL_CM for a batch of edges (paper Fig. 5).

    Axes: ``edges`` has a leading axis E; inside, modes N (all admissible, eq. 19) are vmapped,
    and within a mode the T steps are integrated by ``lax.scan`` then checked by vmap. Returns a
    :class:`ReachResult` with leading axis E. Compiles once per (E, T, N) and model structure.
    """
    return jax.vmap(lambda e: _edge(model, params, e))(edges)


def reason_name(code: int) -> str:
    return REASON_NAMES.get(int(code), f"unknown({int(code)})")


def make_edges(p_A, R_A, p_B, R_B, q_A, dT) -> Edge:
    """Stack per-edge arrays (each with leading axis E) into an :class:`Edge` batch."""
    return Edge(p_A=p_A, R_A=R_A, p_B=p_B, R_B=R_B, q_A=q_A, dT=dT)
