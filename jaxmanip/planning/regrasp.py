"""Finger gaiting: the regrasp edge (issue 23; DESIGN section 6, "Lifted fingers").

Rolling and sliding keep every finger on the object, so how far the object turns is bounded by
the plates and the joints' ranges. A regrasp edge relocates one finger: the object at rest at a
tree node, one finger (lifted, mode code 2, letter "F") leaves its contact, moves through free
space and touches down at a new contact point, while the others hold the object still (rolling,
code 0, their joints at rest).

One call of :func:`regrasp` checks C = F S H candidates at once (vmap): every finger f as the
lifted one, S touchdown start postures (the IK of the plate onto the object starts from each)
and H lift heights. For each candidate:

- touchdown: damped Gauss-Newton on finger f's own joints (those that move its leaf and no
  other) for ``(1e3 gap_f, uv_f, 1e-2 (q_f - q_start))``: its plate touches the ellipsoid with
  the contact at the plate's centre, near the start posture, projected onto the joint limits
  (as :func:`jaxmanip.planning.goal.touch_ik`, one finger). Several starts may land on one posture: of
  touchdowns within MIN_MOVE_M of each other only the best gets a path;
- path: a cubic Bezier curve in joint space, control points ``q_A, q_A + dq_A, q_B + dq_B,
  q_B``, ``dq`` the least-norm joint step that moves the contact's material point by ``-h n``
  (``n`` the plate normal into the object): the plate leaves along its normal and approaches
  along the new one, and passes at about ``3 h / 4`` off the straight line between; timed by
  the quintic smoothstep over ``dT``, so the finger is at rest (velocity and acceleration 0)
  at both ends. Velocities and accelerations are the curve's analytic derivatives;
- statics: the object at rest, the holding fingers' forces from one force solve per lifted
  finger (:func:`jaxmanip.kernels.friction.solve_forces`, eqs. 6, 10, 11, every holding contact
  sticking, the lifted finger's columns of G and rows of J_c zeroed: it carries nothing).
  Only the lifted finger's own joints move, so the holding contacts stay where they are and the
  same forces balance the object at every sample; the torques ``tau = M qdd + C qd + g +
  J_c^T f`` are exact at every sample (for a hand whose fingers share joints the forces are
  then feasible, not re-optimised per sample);
- checks at every sample, the first failing one in :class:`~jaxmanip.planning.instant.Reason` order:
  finite state; the holding contacts touching and inside their plates, the touchdown (last
  sample) touching and inside the plate; joint limits; clearance: link points against the object
  and between fingers, plate against plate (the checks REACHABLE has,
  :func:`jaxmanip.planning.instant.geometric_checks`), and the lifted plate against the object
  (:func:`jaxmanip.kernels.collision.plate_object_gap`, a lower bound of the signed distance, so a pass
  is a proof: at least ``-gap_tol`` at the ends, where it touches, rising with the lift to the
  full ``contact.clearance``); the holding forces feasible; torques within the efforts.

A candidate is feasible when every sample passes. The one kept (``best``) is, among the
feasible, the one whose hand state at touchdown has the largest least margin
(:func:`jaxmanip.planning.tree.node_margins`' joint and plate margins: what a regrasp is for), then the
least cost J of eq. (20). Jitted at the boundary (:func:`regrasp`); :func:`touchdown`,
:func:`holding_forces` and :func:`candidate_path` are pure functions for jitted callers;
:func:`touchdown_starts` and :func:`lifted_mode` are host-side.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..kernels import dynamics, friction
from ..kernels._pytree import pytree_dataclass
from ..kernels.collision import plate_object_gap, plates_clear
from ..kernels.contact import LIFTED, ROLLING, contact_state, grasp_map, hand_jacobian
from ..kernels.geometry import ObjectState, edge_times
from ..kernels.hand import HandModel, point_jacobian_from_frames
from ..kernels.linalg import spd_solve
from .instant import Instant, LocalPlannerParams, Reason, geometric_checks

LIFTS_M = (0.02, 0.05)  # lift heights h of the candidates [m]
# the touchdown starts besides the node's own posture: the initial grasp's posture of the
# lifted finger with its first and second joints turned by these offsets [deg]
START_OFFSETS_DEG = ((0.0, 0.0), (-20.0, 0.0), (20.0, 0.0), (0.0, -12.0), (0.0, 12.0))
IK_ITERATIONS = 40
MIN_MOVE_M = 0.01  # a touchdown moving its contact less (on object and plate) relocates nothing [m]
PATHS = 8  # touchdowns whose paths are checked (the valid ones of largest margin), per call


@pytree_dataclass
class RegraspResult:
    """:func:`regrasp`'s answer: F S touchdowns (finger-major), C = min(PATHS, F S) H candidate
    paths (the touchdowns of largest margin, each at every lift height), T samples, F fingers,
    J joints.

    Per touchdown: touchdown_finger (F S,) int; touchdown_reason (F S,) int (the checks at rest
    at the touchdown; NOT_ALLOWED for a finger not allowed or a touchdown whose contact moves by
    less than MIN_MOVE_M on the object and on the plate, or as little from a better touchdown
    of the same finger); touchdown_margin (F S,); touchdown_q
    (F S, J) the IK's posture.
    Per candidate: touchdown (C,) int its touchdown's index; finger (C,) int the lifted finger;
    feasible (C,) bool; first_fail (C,) int
    (T when none); reason (C,) int (:class:`~jaxmanip.planning.instant.Reason` at first_fail); cost
    (C,) J of eq. (20) (inf when infeasible); margin (C,) the touchdown hand state's least
    margin (joints, plates; 1 best, 0 at a limit or plate edge).
    Per lifted finger: holds (F,) bool: the other fingers hold the object still (statics).
    Overall: reachable () bool; best () int candidate (0 when none is feasible).
    The best candidate's trajectories, T samples including both ends (the plan file's, DESIGN
    section 6; the lifted finger's force 0, its contact NaN between the ends): t (T,); q, qd,
    qdd (the path's analytic acceleration), tau (T, J); force, contact_point, contact_normal (T, F, 3) in {U}; object_pos (T, 3);
    object_rot (T, 3, 3); q_B (J,); mode (F,) int (code 2 at the lifted finger, else 0).
    """

    touchdown_finger: jnp.ndarray
    touchdown_reason: jnp.ndarray
    touchdown_margin: jnp.ndarray
    touchdown_q: jnp.ndarray
    touchdown: jnp.ndarray
    finger: jnp.ndarray
    feasible: jnp.ndarray
    first_fail: jnp.ndarray
    reason: jnp.ndarray
    cost: jnp.ndarray
    margin: jnp.ndarray
    holds: jnp.ndarray
    reachable: jnp.ndarray
    best: jnp.ndarray
    t: jnp.ndarray
    q: jnp.ndarray
    qd: jnp.ndarray
    qdd: jnp.ndarray
    tau: jnp.ndarray
    force: jnp.ndarray
    contact_point: jnp.ndarray
    contact_normal: jnp.ndarray
    object_pos: jnp.ndarray
    object_rot: jnp.ndarray
    q_B: jnp.ndarray
    mode: jnp.ndarray


def own_joints(model: HandModel) -> np.ndarray:
    """(F, J) bool: joint j is finger f's own (it moves f's plate and no other finger's).
    Host-side (static)."""
    moves = np.asarray(model.ancestors())[np.asarray(model.leaf)]  # (F, J)
    shared = moves.sum(axis=0) > 1
    return moves & ~shared[None, :]


def lifted_mode(n_fingers: int, finger: int) -> np.ndarray:
    """(F,) int: the mode of a regrasp edge lifting ``finger`` (2 there, 0 elsewhere)."""
    mode = np.full(n_fingers, ROLLING, np.int32)
    mode[finger] = LIFTED
    return mode


def touchdown_starts(model: HandModel, q_node, q_home) -> np.ndarray:
    """(S, J) the touchdown IK's start postures (host-side, numpy): the node's own posture, then
    the initial grasp's posture ``q_home`` with every finger's first and second joints turned by
    :data:`START_OFFSETS_DEG` (each finger's row is read for that finger only), clipped to the
    limits."""
    rows = [np.asarray(q_node, np.float64)]
    first = [f[0] for f in model.finger_joints]
    second = [f[1] for f in model.finger_joints if len(f) > 1]
    for d1, d2 in START_OFFSETS_DEG:
        q = np.array(q_home, dtype=np.float64)
        q[first] += np.radians(d1)
        q[second] += np.radians(d2)
        rows.append(np.clip(q, model.lower, model.upper))
    return np.stack(rows)


def _static_instant(model, params, q, pos, rot) -> Instant:
    cs = contact_state(model, params.radii, q, pos, rot)
    z = jnp.zeros(3, q.dtype)
    X = ObjectState(pos=pos, rot=rot, vel=z, omega=z, acc=z, alpha=z)
    return Instant(cs=cs, G=grasp_map(cs.point, cs.frame, pos), J=hand_jacobian(model, cs), X=X)


def holding_forces(model: HandModel, params: LocalPlannerParams, q, pos, rot, finger):
    """The other fingers' least-torque forces holding the object still at (pos (3,), rot
    (3, 3)) with the hand at q (J,) and ``finger`` () int lifted (eqs. 6, 10, 11: every holding
    contact sticking, the lifted finger carrying nothing). Returns (f (3F,) in the contact
    frames, zero at the lifted finger; feasible () bool). Pure; for jitted callers."""
    dt = q.dtype
    inst = _static_instant(model, params, q, pos, rot)
    F = inst.cs.point.shape[0]
    keep = jnp.repeat(jnp.arange(F) != finger, 3).astype(dt)  # (3F,)
    w = dynamics.object_wrench(
        params.mass, params.inertia, rot, jnp.zeros(3, dt), jnp.zeros(3, dt), jnp.zeros(3, dt),
        params.gravity,
    )  # fmt: skip
    zq = jnp.zeros_like(q)
    tau0 = dynamics.inverse_dynamics(model, q, zq, zq, params.gravity)
    sol = friction.solve_forces(
        inst.G * keep[None, :], w, inst.J * keep[:, None], tau0, params.W,
        jnp.zeros(F, bool), jnp.zeros((F, 2), dt), params.solver,
    )  # fmt: skip
    return sol.f * keep, sol.feasible


def touchdown(model: HandModel, params: LocalPlannerParams, q_A, q_start, pos, rot, finger, own):
    """Finger ``finger``'s touchdown posture: q_A (J,) with that finger's own joints (``own``
    (J,) bool) moved, from their values in q_start (J,), until its plate touches the object at
    (pos, rot) with the contact at the plate's centre (module docstring). Returns q_B (J,).
    Pure; for jitted callers."""
    dt = q_A.dtype
    lower, upper = jnp.asarray(model.lower, dt), jnp.asarray(model.upper, dt)
    m = own.astype(dt)
    q0 = jnp.where(own, q_start, q_A)

    def residual(q):
        cs = contact_state(model, params.radii, q, pos, rot)
        return jnp.concatenate([1e3 * cs.gap[finger][None], cs.uv[finger], 1e-2 * m * (q - q0)])

    def step(_, q):
        r = residual(q)
        Jr = jax.jacfwd(residual)(q) * m[None, :]
        H = Jr.T @ Jr
        lam = 1e-9 + 1e-3 * jnp.trace(H) / jnp.maximum(jnp.sum(m), 1.0) * jnp.minimum(1.0, r @ r)
        dq = spd_solve(H + (lam + (1 - m)) * jnp.eye(H.shape[0], dtype=dt), Jr.T @ r)
        return jnp.clip(q - m * dq, lower, upper)

    return jax.lax.fori_loop(0, IK_ITERATIONS, step, q0)


def _lift_step(model, params, q, pos, rot, finger, own, h):
    """The least-norm step of the finger's own joints moving its contact's material point by
    ``-h n`` (off the object along the plate normal), damped; (J,)."""
    dt = q.dtype
    cs = contact_state(model, params.radii, q, pos, rot)
    leaf = jnp.asarray(np.asarray(model.leaf))[finger]
    Jp = point_jacobian_from_frames(model, cs.link_R, cs.link_p, leaf, cs.point[finger])
    Jp = Jp * own.astype(dt)[None, :]
    target = -h * cs.frame[finger, :, 2]
    y = spd_solve(Jp @ Jp.T + 1e-6 * jnp.eye(3, dtype=dt), target[:, None])[:, 0]
    return Jp.T @ y


def candidate_path(P, t, dT):
    """The cubic Bezier of control points P (4, J) timed by the quintic smoothstep over [0, dT]
    at times t (T,): (q, qd, qdd) (T, J) each, analytic. Pure."""
    s = t / dT
    u = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
    u_t = 30.0 * s * s * (1.0 - s) ** 2 / dT
    u_tt = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / dT**2
    a, b = (1.0 - u)[:, None], u[:, None]
    q = a**3 * P[0] + 3 * a * a * b * P[1] + 3 * a * b * b * P[2] + b**3 * P[3]
    dB = 3 * a * a * (P[1] - P[0]) + 6 * a * b * (P[2] - P[1]) + 3 * b * b * (P[3] - P[2])
    d2B = 6 * a * (P[2] - 2 * P[1] + P[0]) + 6 * b * (P[3] - 2 * P[2] + P[1])
    return q, dB * u_t[:, None], d2B * u_t[:, None] ** 2 + dB * u_tt[:, None]


def hand_margins(model: HandModel, params, q, cs):
    """How far a hand state is from the checks that end edges: ``(joints (), plates ())``, each
    in [0, 1] (:func:`jaxmanip.planning.tree.node_margins`' definition): ``joints`` the least of
    ``2 min(q - lower, upper - q) / (upper - lower)`` over the joints with finite limits,
    ``plates`` the least of ``1 - |u| / h_u``, ``1 - |v| / h_v`` over the contacts ``cs`` (h the
    plate's half size less ``contact.plate_margin``). Pure; for jitted callers."""
    dt = q.dtype
    lo, hi = jnp.asarray(model.lower, dt), jnp.asarray(model.upper, dt)
    finite = jnp.isfinite(lo) & jnp.isfinite(hi) & (hi > lo)
    span = jnp.where(finite, hi - lo, 1.0)
    mq = jnp.where(finite, 2.0 * jnp.minimum(q - lo, hi - q) / span, 1.0)
    half = jnp.asarray(model.plate_size, dt)[:, :2] / 2 - params.plate_margin
    mp = 1.0 - jnp.abs(cs.uv) / half
    return jnp.clip(jnp.min(mq), 0.0, 1.0), jnp.clip(jnp.min(mp), 0.0, 1.0)


def _margin(model, params, q, cs):
    """The least of :func:`hand_margins`' two."""
    return jnp.minimum(*hand_margins(model, params, q, cs))


def _sample_reasons(model, params, finger, q, qd, qdd, pos, rot, f_hold, holds, last, need):
    """The checks of one candidate's samples (leading axis T', ``last`` (T',) bool: the
    touchdown sample, where the lifted finger's contact is checked; ``need`` (T',) the least
    plate-object gap the lifted plate must keep there [m]): (reason (T',) int32
    without the plate-to-plate check, L (T',), tau (T', J), contact point and normal
    (T', F, 3), the hand state's margin (T',), link frames ((T', J, 3, 3), (T', J, 3)))."""
    dt = q.dtype
    F = len(model.leaf)
    lifted = jnp.arange(F) == finger
    mode = jnp.zeros(F, jnp.int32)
    half = jnp.asarray(model.plate_size, dt)[:, :2] / 2 - params.plate_margin

    def one(qk, qdk, qddk, is_last, need_k):
        inst = _static_instant(model, params, qk, pos, rot)
        cs = inst.cs
        geo = geometric_checks(model, params, mode, qk, inst, plates=False)
        judged = ~lifted | is_last  # the lifted finger's contact counts at touchdown only
        on_plate = jnp.all(jnp.where(judged[:, None], jnp.abs(cs.uv) <= half, True))
        touching = jnp.all(jnp.where(judged, jnp.abs(cs.gap) <= params.gap_tol, True))
        gap = plate_object_gap(model, params.radii, pos, rot, cs.link_R, cs.link_p)
        clear = geo.clear & (gap[finger] >= need_k)
        tau = dynamics.inverse_dynamics(model, qk, qdk, qddk, params.gravity) + inst.J.T @ f_hold
        torque_ok = jnp.all(jnp.abs(tau) <= params.effort_scale * jnp.asarray(model.effort, dt))
        finite = jnp.all(jnp.isfinite(qk)) & jnp.all(jnp.isfinite(qdk)) & jnp.all(jnp.isfinite(tau))
        checks = [
            (finite, Reason.NONFINITE),
            (on_plate, Reason.OFF_PLATE),
            (geo.in_limits, Reason.JOINT_LIMIT),
            (touching, Reason.CONTACT_LOST),
            (clear, Reason.COLLISION),
            (holds, Reason.FORCE),
            (torque_ok, Reason.TORQUE),
        ]
        reason = jnp.int32(0)
        for ok, code in reversed(checks):
            reason = jnp.where(ok, reason, jnp.int32(code))
        L = tau @ (params.W * tau)
        margin = _margin(model, params, qk, cs)
        return reason, L, tau, cs.point, cs.frame[:, :, 2], margin, (cs.link_R, cs.link_p)

    return jax.vmap(one)(q, qd, qdd, last, need)


def _with_plates(model, params, reason, link_R, link_p):
    """``reason`` (..., ) with the plate-to-plate clearance of the link frames (..., J, 3, 3),
    (..., J, 3) added (COLLISION where it fails and no earlier check did): all samples in one
    batch, :func:`jaxmanip.kernels.collision.plates_clear`."""
    shape = reason.shape
    J = link_p.shape[-2]
    ok = plates_clear(
        model, params.clearance, link_R.reshape(-1, J, 3, 3), link_p.reshape(-1, J, 3)
    ).reshape(shape)
    later = (reason == 0) | (reason > Reason.COLLISION)
    return jnp.where(~ok & later, jnp.int32(Reason.COLLISION), reason)


@jax.jit
def regrasp(
    model: HandModel, params: LocalPlannerParams, q_A, pos, rot, dT, starts, lifts, allowed
):
    """The regrasp edges of one tree node (module docstring): every finger lifted in turn,
    touching down from each start posture; the touchdowns that pass every check at rest, the
    best :data:`PATHS` of them by margin, each at every lift height; the best feasible kept.

    Args:
      model, params: the hand and the local planner's parameters (T = params.steps samples);
      q_A (J,): the hand at the node; pos (3,), rot (3, 3): the object's pose there (at rest);
      dT (): the edge's duration [s]; starts (S, J): the touchdown IK's start postures
      (:func:`touchdown_starts`); lifts (H,): lift heights [m] (:data:`LIFTS_M`); allowed (F,)
      bool: the fingers that may be lifted (the others' touchdowns are reported NOT_ALLOWED, as
      are touchdowns whose contact moves by less than :data:`MIN_MOVE_M` on the object and on
      the plate: no relocation).
    Returns:
      :class:`RegraspResult`: touchdowns over F S (finger-major), candidates (paths) over
      C = min(PATHS, F S) H.

    Jitted at its own boundary (compiles once per (S, H), T and model structure).
    """
    dt = q_A.dtype
    F, T = len(model.leaf), params.steps
    S, H = starts.shape[0], lifts.shape[0]
    own = jnp.asarray(own_joints(model))  # (F, J)
    fingers = jnp.arange(F)
    f_hold, holds = jax.vmap(lambda f: holding_forces(model, params, q_A, pos, rot, f))(fingers)
    node = _static_instant(model, params, q_A, pos, rot)  # the node's contacts
    t = edge_times(T, dT, dtype=dt)

    # stage 1: every touchdown (f, s), checked at rest as the last sample of its edge
    tf, ts = jnp.repeat(fingers, S), jnp.tile(jnp.arange(S), F)
    q_B = jax.vmap(lambda f, s: touchdown(model, params, q_A, starts[s], pos, rot, f, own[f]))(
        tf, ts
    )
    zero = jnp.zeros_like(q_B[:, None])
    at_rest = jax.vmap(
        lambda f, q: _sample_reasons(model, params, f, q, zero[0], zero[0], pos, rot, f_hold[f],
                                     holds[f], jnp.ones(1, bool), -params.gap_tol[None])
    )(tf, q_B[:, None])  # fmt: skip
    td_reason = _with_plates(model, params, at_rest[0][:, 0], at_rest[6][0], at_rest[6][1])
    # a relocation: the finger allowed, its contact moved by at least MIN_MOVE_M on the object
    # or on the plate (a plate re-centred under the same object point is one too)
    old = node.cs
    new_point = at_rest[3][:, 0][jnp.arange(F * S), tf]
    new_uv = jax.vmap(lambda q: contact_state(model, params.radii, q, pos, rot).uv)(q_B)
    moved = jnp.maximum(
        jnp.linalg.norm(new_point - old.point[tf], axis=-1),
        jnp.linalg.norm(new_uv[jnp.arange(F * S), tf] - old.uv[tf], axis=-1),
    )
    relocates = jnp.asarray(allowed, bool)[tf] & (moved >= MIN_MOVE_M)
    td_reason = jnp.where(relocates, td_reason, Reason.NOT_ALLOWED)
    td_margin = at_rest[5][:, 0]
    score = jnp.where(
        td_reason == 0, td_margin, -1.0 - td_reason.astype(dt)
    )  # the valid first, by margin
    # one path per distinct touchdown: one whose contact lies within MIN_MOVE_M (on the object
    # and on the plate) of a better one of the same finger yields its slot (IK from several
    # starts often lands on the same posture)
    pt = new_point
    uv = new_uv[jnp.arange(F * S), tf]
    near = (
        (tf[:, None] == tf[None, :])
        & (jnp.linalg.norm(pt[:, None] - pt[None], axis=-1) < MIN_MOVE_M)
        & (jnp.linalg.norm(uv[:, None] - uv[None], axis=-1) < MIN_MOVE_M)
    )
    idx = jnp.arange(F * S)
    better = (score[None, :] > score[:, None]) | (
        (score[None, :] == score[:, None]) & (idx[None, :] < idx[:, None])
    )
    copy = jnp.any(near & better, axis=1) & (td_reason == 0)
    td_reason = jnp.where(copy, Reason.NOT_ALLOWED, td_reason)  # no relocation beyond that one
    score = jnp.where(copy, -1.0 - Reason.NOT_ALLOWED, score)

    # stage 2: the best PATHS touchdowns, each at every lift height
    K = min(PATHS, F * S)
    pick = jnp.argsort(-score)[:K]
    ck = jnp.repeat(pick, H)  # touchdown index of each candidate
    ch = jnp.tile(jnp.arange(H), K)
    cf = tf[ck]

    unit = jnp.asarray([[0.0], [0.0], [1.0], [1.0]], dt)  # the curve's timing u(t) alone

    def candidate(k, f, h):
        qb = q_B[k]
        dq_A = _lift_step(model, params, q_A, pos, rot, f, own[f], lifts[h])
        dq_B = _lift_step(model, params, qb, pos, rot, f, own[f], lifts[h])
        P = jnp.stack([q_A, q_A + dq_A, qb + dq_B, qb])
        q, qd, qdd = candidate_path(P, t, dT)
        # the other joints exactly still (the curve's arithmetic would leave rounding there)
        mine = own[f][None, :]
        q, qd, qdd = jnp.where(mine, q, q_A), jnp.where(mine, qd, 0.0), jnp.where(mine, qdd, 0.0)
        last = jnp.arange(T) == T - 1
        # the lifted plate's clearance: none needed at the ends (it touches there), the full
        # contact.clearance once it is half its lift height off along the normal (the path's
        # first-order lift 3 u (1 - u) h), no penetration beyond gap_tol anywhere
        u = candidate_path(unit, t, dT)[0][:, 0]
        need = jnp.minimum(params.clearance, 1.5 * u * (1.0 - u) * lifts[h]) - params.gap_tol
        out = _sample_reasons(
            model, params, f, q, qd, qdd, pos, rot, f_hold[f], holds[f], last, need
        )
        return out, q, qd, qdd

    (reason, L, tau, point, normal, _, (link_R, link_p)), q, qd, qdd = jax.vmap(candidate)(
        ck, cf, ch
    )
    reason = _with_plates(model, params, reason, link_R, link_p)  # (C, T)
    reason = jnp.where((td_reason[ck] == 0)[:, None], reason, td_reason[ck][:, None])
    fails = reason != 0
    first_fail = jnp.where(jnp.any(fails, 1), jnp.argmax(fails, 1), T).astype(jnp.int32)
    reason_c = jnp.take_along_axis(reason, jnp.minimum(first_fail, T - 1)[:, None], 1)[:, 0]
    reason_c = jnp.where(first_fail < T, reason_c, 0)
    cost = jnp.sum(0.5 * (L[:, 1:] + L[:, :-1]) * (t[1:] - t[:-1]), axis=1)  # eq. (20)
    feasible = (first_fail == T) & jnp.isfinite(cost)
    cost = jnp.where(feasible, cost, jnp.inf)
    margin = td_margin[ck]
    reachable_ = jnp.any(feasible)
    # the best: the largest touchdown margin among the feasible, then the least cost
    top = feasible & (
        jnp.where(feasible, margin, -jnp.inf) >= jnp.max(jnp.where(feasible, margin, -jnp.inf))
    )
    best = jnp.where(reachable_, jnp.argmin(jnp.where(top, cost, jnp.inf)), 0)
    fb = cf[best]
    lifted = jnp.arange(F) == fb
    inner = (jnp.arange(T) > 0) & (jnp.arange(T) < T - 1)
    hide = (inner[:, None] & lifted[None, :])[..., None]
    nan = jnp.asarray(jnp.nan, dt)
    # the holding forces in {U} (the holding contacts do not move; the lifted finger's are 0)
    f_local = f_hold[fb].reshape(F, 3)
    frames = node.cs.frame
    f_world = jnp.einsum("fab,fb->fa", frames, f_local)
    mode = jnp.where(lifted, LIFTED, ROLLING).astype(jnp.int32)
    return RegraspResult(
        touchdown_finger=tf,
        touchdown_reason=td_reason,
        touchdown_margin=td_margin,
        touchdown_q=q_B,
        touchdown=ck,
        finger=cf,
        feasible=feasible,
        first_fail=first_fail,
        reason=reason_c,
        cost=cost,
        margin=margin,
        holds=holds,
        reachable=reachable_,
        best=best,
        t=t,
        q=q[best],
        qd=qd[best],
        qdd=qdd[best],
        tau=tau[best],
        force=jnp.broadcast_to(f_world, (T, F, 3)),
        contact_point=jnp.where(hide, nan, point[best]),
        contact_normal=jnp.where(hide, nan, normal[best]),
        object_pos=jnp.broadcast_to(pos, (T, 3)),
        object_rot=jnp.broadcast_to(rot, (T, 3, 3)),
        q_B=q[best][-1],
        mode=mode,
    )
