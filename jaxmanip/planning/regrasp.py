"""Finger gaiting: the regrasp edge (docs/local_planner.md, "Finger gaiting").

A regrasp edge relocates one finger (lifted, mode code 2, letter "F") at a tree node: the
object at rest, the other fingers rolling (code 0) with their joints still, holding it; the
lifted finger leaves its contact, moves through free space and touches down at a new contact
point. :func:`regrasp` checks C = F S H candidates at once: every finger f as the lifted one,
S touchdown start postures, H lift heights, in named stages (as REACHABLE's): ``holding``
(:func:`holding` per lifted finger: eqs. 6, 10, 11, every holding contact sticking),
``touchdowns`` (:func:`touchdowns`: the touchdown IK, its checks at rest and the
relocation test, :func:`relocations`), ``paths`` (:func:`candidate_paths`: the best
:data:`PATHS` touchdowns, each at every lift height, a Bezier path in joint space checked at
every sample, :func:`sample_checks`) and ``verdicts`` (:func:`path_verdicts`: first failing
sample, cost J of eq. (20), the candidate kept). Checks at every sample, the first failing in
:class:`~jaxmanip.planning.instant.Reason` order: finite; the judged contacts on their plates,
joint limits, touching, clearance (:func:`jaxmanip.planning.instant.geometric_checks`, the
lifted plate against the object by :func:`jaxmanip.kernels.collision.plate_object_gap`);
holding forces feasible; torques within the efforts.

Jitted at the boundary (:func:`regrasp`); the stages, :func:`touchdown`,
:func:`holding_forces` and :func:`candidate_path` are pure functions for jitted callers;
:func:`touchdown_starts` and :func:`lifted_mode` are host-side.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..kernels import dynamics, friction
from ..kernels._pytree import pytree_dataclass
from ..kernels.collision import plate_object_gap, plates_clear
from ..kernels.contact import (
    LIFTED,
    ROLLING,
    ContactState,
    contact_state,
)
from ..kernels.geometry import edge_times
from ..kernels.hand import HandModel, plate_half_size, point_jacobian_from_frames
from ..kernels.linalg import spd_solve
from .ik import damped_gauss_newton, touch_residual
from .instant import LocalPlannerParams, Reason, geometric_checks, static_instant

LIFTS_M = (0.02, 0.05)  # lift heights h of the candidates [m]
# the touchdown starts besides the node's own posture: the initial grasp's posture of the
# lifted finger with its first and second joints turned by these offsets [deg]
START_OFFSETS_DEG = ((0.0, 0.0), (-20.0, 0.0), (20.0, 0.0), (0.0, -12.0), (0.0, 12.0))
IK_ITERATIONS = 40
MIN_MOVE_M = 0.01  # a touchdown moving its contact less (on object and plate) relocates nothing [m]
PATHS = 8  # touchdowns whose paths are checked (the valid ones of largest margin), per call
# LIFTS_M and MIN_MOVE_M are the paper's object's (largest semi-axis 0.2 m); an object scales
# them by its own largest semi-axis (the Allegro's 3.5 cm: lifts of 3.5 and 8.8 mm)
REFERENCE_RADIUS_M = 0.2


def lift_heights(radii) -> np.ndarray:
    """(H,) the lift heights [m] for an object of semi-axes ``radii`` (3,): LIFTS_M scaled by
    its largest semi-axis against REFERENCE_RADIUS_M (exactly LIFTS_M for the paper's)."""
    return np.asarray(LIFTS_M) * (float(np.max(np.asarray(radii))) / REFERENCE_RADIUS_M)


@pytree_dataclass
class RegraspResult:
    """:func:`regrasp`'s answer: F S touchdowns (finger-major), C = min(PATHS, F S) H candidate
    paths (the touchdowns of largest margin, each at every lift height), T samples, F fingers,
    J joints.

    Per touchdown: touchdown_finger (F S,) int; touchdown_reason (F S,) int (the checks at
    rest; NOT_ALLOWED for a finger not allowed, a touchdown relocating nothing or one another
    of the same finger's does better, :func:`relocations`); touchdown_margin (F S,);
    touchdown_q (F S, J) the IK's posture.
    Per candidate: touchdown (C,) int its touchdown's index; finger (C,) int the lifted finger;
    feasible (C,) bool; first_fail (C,) int (T when none); reason (C,) int (:class:`Reason` at
    first_fail); cost (C,) J of eq. (20) (inf when infeasible); margin (C,) the touchdown hand
    state's least margin (:func:`hand_margins`).
    Per lifted finger: holds (F,) bool: the other fingers hold the object still (statics).
    Overall: reachable () bool; best () int candidate (0 when none is feasible).
    The best candidate's trajectories, T samples including both ends (the plan file's; the
    lifted finger's force 0, its contact NaN between the ends): t (T,); q, qd, qdd, tau (T, J);
    force, contact_point, contact_normal (T, F, 3) in {U}; object_pos (T, 3); object_rot
    (T, 3, 3); q_B (J,); mode (F,) int (code 2 at the lifted finger, else 0).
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


class Node(NamedTuple):
    """The tree node a regrasp starts from: q_A (J,), pos (3,), rot (3, 3) (the object at
    rest), its contacts ``cs`` (ContactState), and own (F, J) bool (:func:`own_joints`)."""

    q_A: jnp.ndarray
    pos: jnp.ndarray
    rot: jnp.ndarray
    cs: ContactState
    own: jnp.ndarray


class Holding(NamedTuple):
    """The ``holding`` stage, per lifted finger f (leading axis F; none for one finger,
    :func:`holding_forces`): force (F, 3F) the other fingers' forces in their contact frames
    (zero at f); holds (F,) bool (feasible)."""

    force: jnp.ndarray
    holds: jnp.ndarray


class SampleChecks(NamedTuple):
    """:func:`sample_checks`' answer for samples with leading axes ``...``: reason (...) int32
    (without the plate-to-plate check), L (...) the cost integrand of eq. (20), tau (..., J),
    contact_point, contact_normal (..., F, 3) in {U}, margin (...) the hand state's least
    margin, link_R (..., J, 3, 3), link_p (..., J, 3)."""

    reason: jnp.ndarray
    L: jnp.ndarray
    tau: jnp.ndarray
    contact_point: jnp.ndarray
    contact_normal: jnp.ndarray
    margin: jnp.ndarray
    link_R: jnp.ndarray
    link_p: jnp.ndarray


class Touchdowns(NamedTuple):
    """The ``touchdowns`` stage over F S (finger-major): finger (F S,) int; q (F S, J);
    reason (F S,) int32 (:func:`relocations`' verdict); margin (F S,); score (F S,) the order
    of the paths' choice (the valid first, by margin)."""

    finger: jnp.ndarray
    q: jnp.ndarray
    reason: jnp.ndarray
    margin: jnp.ndarray
    score: jnp.ndarray


class Paths(NamedTuple):
    """The ``paths`` stage over C candidates: touchdown, finger, lift (C,) int; q, qd, qdd
    (C, T, J); checks :class:`SampleChecks` (C, T, ...), its reason with the plate-to-plate
    check and the touchdown's own verdict."""

    touchdown: jnp.ndarray
    finger: jnp.ndarray
    lift: jnp.ndarray
    q: jnp.ndarray
    qd: jnp.ndarray
    qdd: jnp.ndarray
    checks: SampleChecks


class PathVerdicts(NamedTuple):
    """The ``verdicts`` stage over C candidates: feasible (C,) bool; first_fail (C,) int32
    (T when none); reason (C,) int32; cost (C,) (inf when infeasible); margin (C,); reachable
    () bool; best () int (0 when none is feasible)."""

    feasible: jnp.ndarray
    first_fail: jnp.ndarray
    reason: jnp.ndarray
    cost: jnp.ndarray
    margin: jnp.ndarray
    reachable: jnp.ndarray
    best: jnp.ndarray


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


def holding_forces(model: HandModel, params: LocalPlannerParams, q, pos, rot, finger) -> Holding:
    """The other fingers' least-torque forces holding the object still at (pos (3,), rot
    (3, 3)) with the hand at q (J,) and ``finger`` () int lifted (eqs. 6, 10, 11: every holding
    contact sticking, the lifted finger carrying nothing). Returns :class:`Holding` of one
    lifted finger: force (3F,) in the contact frames, zero at the lifted finger; holds ()
    bool. Pure; for jitted callers."""
    dt = q.dtype
    inst = static_instant(model, params, q, pos, rot)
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
    return Holding(sol.f * keep, sol.feasible)


def holding(model: HandModel, params: LocalPlannerParams, node: Node) -> Holding:
    """The ``holding`` stage: :func:`holding_forces` with each finger lifted in turn."""
    fingers = jnp.arange(len(model.leaf))
    hold = lambda f: holding_forces(model, params, node.q_A, node.pos, node.rot, f)  # noqa: E731
    return jax.vmap(hold)(fingers)


def touchdown(model: HandModel, params: LocalPlannerParams, q_A, q_start, pos, rot, finger, own):
    """Finger ``finger``'s touchdown posture: q_A (J,) with that finger's own joints (``own``
    (J,) bool) moved, from their values in q_start (J,), until its plate touches the object at
    (pos, rot) with the contact at the plate's centre:
    :func:`jaxmanip.planning.ik.damped_gauss_newton` on the finger's
    :func:`jaxmanip.planning.ik.touch_residual`, its own joints alone, projected onto the joint
    limits. Returns q_B (J,). Pure; for jitted callers."""
    dt = q_A.dtype
    lower, upper = jnp.asarray(model.lower, dt), jnp.asarray(model.upper, dt)
    m = own.astype(dt)
    q0 = jnp.where(own, q_start, q_A)
    residual = touch_residual(model, params.shape, q0, pos, rot, finger, m)
    return damped_gauss_newton(residual, q0, IK_ITERATIONS, mask=m, lower=lower, upper=upper)


def _lift_step(model, params, q, pos, rot, finger, own, h):
    """The least-norm step of the finger's own joints moving its contact's material point by
    ``-h n`` (off the object along the plate normal), damped; (J,)."""
    dt = q.dtype
    cs = contact_state(model, params.shape, q, pos, rot)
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


class HandMargins(NamedTuple):
    """:func:`hand_margins`' answer: joints (), plates () in [0, 1]."""

    joints: jnp.ndarray
    plates: jnp.ndarray


def hand_margins(model: HandModel, params, q, cs) -> HandMargins:
    """How far a hand state is from the checks that end edges: :class:`HandMargins`, each
    in [0, 1] (:func:`jaxmanip.planning.tree.node_margins`' definition): ``joints`` the least of
    ``2 min(q - lower, upper - q) / (upper - lower)`` over the joints with finite limits,
    ``plates`` the least of ``1 - |u| / h_u``, ``1 - |v| / h_v`` over the contacts ``cs`` (h the
    plate's half size less ``contact.plate_margin``). Pure; for jitted callers."""
    dt = q.dtype
    lo, hi = jnp.asarray(model.lower, dt), jnp.asarray(model.upper, dt)
    finite = jnp.isfinite(lo) & jnp.isfinite(hi) & (hi > lo)
    span = jnp.where(finite, hi - lo, 1.0)
    mq = jnp.where(finite, 2.0 * jnp.minimum(q - lo, hi - q) / span, 1.0)
    mp = 1.0 - jnp.abs(cs.uv) / plate_half_size(model, params.plate_margin, dt)
    return HandMargins(jnp.clip(jnp.min(mq), 0.0, 1.0), jnp.clip(jnp.min(mp), 0.0, 1.0))


def _margin(model, params, q, cs):
    """The least of :func:`hand_margins`' two."""
    return jnp.minimum(*hand_margins(model, params, q, cs))


def sample_checks(model, params, node: Node, finger, q, qd, qdd, f_hold, holds, last, need):
    """The checks of one candidate's samples, leading axis T': q, qd, qdd (T', J); ``finger``
    () int lifted, ``f_hold`` (3F,) and ``holds`` () its :class:`Holding`; ``last`` (T',) bool
    the touchdown sample, where the lifted finger's contact is judged; ``need`` (T',) the
    least plate-object gap the lifted plate keeps there [m]. Returns :class:`SampleChecks`
    (T', ...): each sample's checks one by one (:func:`geometric_checks` on a batch of one)."""
    dt = q.dtype
    F = len(model.leaf)
    lifted = jnp.arange(F) == finger
    mode = jnp.zeros(F, jnp.int32)
    pos, rot = node.pos, node.rot

    def one(qk, qdk, qddk, is_last, need_k):
        inst = static_instant(model, params, qk, pos, rot)
        cs = inst.cs
        judged = ~lifted | is_last  # the lifted finger's contact counts at touchdown only
        geo = geometric_checks(model, params, mode, qk, inst, plates=False, judged=judged)
        gap = plate_object_gap(model, params.shape, pos, rot, cs.link_R, cs.link_p)
        clear = geo.clear & (gap[finger] >= need_k)
        tau = dynamics.inverse_dynamics(model, qk, qdk, qddk, params.gravity) + inst.J.T @ f_hold
        torque_ok = jnp.all(jnp.abs(tau) <= params.effort_scale * jnp.asarray(model.effort, dt))
        finite = jnp.all(jnp.isfinite(qk)) & jnp.all(jnp.isfinite(qdk)) & jnp.all(jnp.isfinite(tau))
        checks = [
            (finite, Reason.NONFINITE),
            (geo.on_plate, Reason.OFF_PLATE),
            (geo.in_limits, Reason.JOINT_LIMIT),
            (geo.touching, Reason.CONTACT_LOST),
            (clear, Reason.COLLISION),
            (holds, Reason.FORCE),
            (torque_ok, Reason.TORQUE),
        ]
        reason = jnp.int32(0)
        for ok, code in reversed(checks):
            reason = jnp.where(ok, reason, jnp.int32(code))
        L = tau @ (params.W * tau)
        margin = _margin(model, params, qk, cs)
        return SampleChecks(
            reason, L, tau, cs.point, cs.frame[:, :, 2], margin, cs.link_R, cs.link_p
        )

    return jax.vmap(one)(q, qd, qdd, last, need)


def with_plates(model, params, c: SampleChecks):
    """``c.reason`` (...) with the plate-to-plate clearance of its link frames added (COLLISION
    where it fails and no earlier check did): all samples in one batch,
    :func:`jaxmanip.kernels.collision.plates_clear`."""
    reason, link_R, link_p = c.reason, c.link_R, c.link_p
    shape = reason.shape
    J = link_p.shape[-2]
    ok = plates_clear(
        model, params.clearance, link_R.reshape(-1, J, 3, 3), link_p.reshape(-1, J, 3)
    ).reshape(shape)
    later = (reason == 0) | (reason > Reason.COLLISION)
    return jnp.where(~ok & later, jnp.int32(Reason.COLLISION), reason)


def touchdowns(model, params, node: Node, starts, allowed, hold: Holding) -> Touchdowns:
    """The ``touchdowns`` stage: every touchdown (f, s) of F S (finger-major) from the starts
    (S, J) (:func:`touchdown`), checked at rest as the last sample of its edge
    (:func:`sample_checks`, :func:`with_plates`), judged by :func:`relocations`."""
    F, S = len(model.leaf), starts.shape[0]
    tf, ts = jnp.repeat(jnp.arange(F), S), jnp.tile(jnp.arange(S), F)
    q_B = jax.vmap(
        lambda f, s: touchdown(model, params, node.q_A, starts[s], node.pos, node.rot, f,
                               node.own[f])
    )(tf, ts)  # fmt: skip
    zero = jnp.zeros_like(q_B[:, None])
    at_rest = jax.vmap(
        lambda f, q: sample_checks(model, params, node, f, q, zero[0], zero[0], hold.force[f],
                                   hold.holds[f], jnp.ones(1, bool), -params.gap_tol[None])
    )(tf, q_B[:, None])  # fmt: skip
    reason = with_plates(model, params, at_rest._replace(reason=at_rest.reason[:, 0]))
    margin = at_rest.margin[:, 0]
    new_point = at_rest.contact_point[:, 0][jnp.arange(F * S), tf]
    new_uv = jax.vmap(lambda q: contact_state(model, params.shape, q, node.pos, node.rot).uv)(q_B)
    new_uv = new_uv[jnp.arange(F * S), tf]
    td = Touchdowns(finger=tf, q=q_B, reason=reason, margin=margin, score=margin)
    min_move = MIN_MOVE_M * (jnp.max(params.radii) / REFERENCE_RADIUS_M)  # 0.01 for the paper's
    return relocations(node, td, new_point, new_uv, allowed, min_move)


def relocations(node: Node, td: Touchdowns, point, uv, allowed, min_move=MIN_MOVE_M) -> Touchdowns:
    """``td`` with its verdicts and scores (F S,) set: NOT_ALLOWED for a finger not
    ``allowed`` (F,) bool or a touchdown whose contact (point (F S, 3) on the object, uv
    (F S, 2) on the plate) moves less than ``min_move`` (MIN_MOVE_M scaled to the object) on
    both from the node's, and for a valid one within ``min_move`` on both of a better one of the same finger (a better score,
    or as good and first); score: the margin of the valid ones, ``-1 - reason`` else."""
    tf, reason, margin = td.finger, td.reason, td.margin
    dt = margin.dtype
    old = node.cs
    moved = jnp.maximum(
        jnp.linalg.norm(point - old.point[tf], axis=-1),
        jnp.linalg.norm(uv - old.uv[tf], axis=-1),
    )
    relocates = jnp.asarray(allowed, bool)[tf] & (moved >= min_move)
    reason = jnp.where(relocates, reason, Reason.NOT_ALLOWED)
    score = jnp.where(reason == 0, margin, -1.0 - reason.astype(dt))  # the valid first
    near = (
        (tf[:, None] == tf[None, :])
        & (jnp.linalg.norm(point[:, None] - point[None], axis=-1) < min_move)
        & (jnp.linalg.norm(uv[:, None] - uv[None], axis=-1) < min_move)
    )
    idx = jnp.arange(tf.shape[0])
    better = (score[None, :] > score[:, None]) | (
        (score[None, :] == score[:, None]) & (idx[None, :] < idx[:, None])
    )
    copy = jnp.any(near & better, axis=1) & (reason == 0)
    reason = jnp.where(copy, Reason.NOT_ALLOWED, reason)  # no relocation beyond that one
    return td._replace(reason=reason, score=jnp.where(copy, -1.0 - Reason.NOT_ALLOWED, score))


def candidate_paths(model, params, node: Node, t, dT, lifts, td: Touchdowns, hold) -> Paths:
    """The ``paths`` stage: the best min(PATHS, F S) touchdowns by score, each at every lift
    height (C candidates), their paths (:func:`candidate_path` of the control points ``q_A,
    q_A + dq_A, q_B + dq_B, q_B``, dq the lift step) checked at every sample of t (T,)."""
    T, H = t.shape[0], lifts.shape[0]
    K = min(PATHS, td.finger.shape[0])
    pick = jnp.argsort(-td.score)[:K]
    ck, ch = jnp.repeat(pick, H), jnp.tile(jnp.arange(H), K)
    cf = td.finger[ck]
    q_A, own = node.q_A, node.own
    unit = jnp.asarray([[0.0], [0.0], [1.0], [1.0]], t.dtype)  # the curve's timing u(t) alone

    def candidate(k, f, h):
        qb = td.q[k]
        dq_A = _lift_step(model, params, q_A, node.pos, node.rot, f, own[f], lifts[h])
        dq_B = _lift_step(model, params, qb, node.pos, node.rot, f, own[f], lifts[h])
        q, qd, qdd = candidate_path(jnp.stack([q_A, q_A + dq_A, qb + dq_B, qb]), t, dT)
        # the other joints exactly still (the curve's arithmetic would leave rounding there)
        mine = own[f][None, :]
        q, qd, qdd = jnp.where(mine, q, q_A), jnp.where(mine, qd, 0.0), jnp.where(mine, qdd, 0.0)
        # the lifted plate's clearance: none at the ends, the full contact.clearance once half
        # the lift height off (docs/local_planner.md, "Finger gaiting")
        u = candidate_path(unit, t, dT)[0][:, 0]
        need = jnp.minimum(params.clearance, 1.5 * u * (1.0 - u) * lifts[h]) - params.gap_tol
        last = jnp.arange(T) == T - 1
        c = sample_checks(
            model, params, node, f, q, qd, qdd, hold.force[f], hold.holds[f], last, need
        )
        return Paths(touchdown=k, finger=f, lift=h, q=q, qd=qd, qdd=qdd, checks=c)

    paths = jax.vmap(candidate)(ck, cf, ch)
    reason = with_plates(model, params, paths.checks)  # (C, T)
    ok = (td.reason[ck] == 0)[:, None]
    checks = paths.checks._replace(reason=jnp.where(ok, reason, td.reason[ck][:, None]))
    return paths._replace(touchdown=ck, finger=cf, lift=ch, checks=checks)


def path_verdicts(t, td: Touchdowns, paths: Paths) -> PathVerdicts:
    """The ``verdicts`` stage: per candidate its first failing sample and reason, its cost J
    of eq. (20) over t (T,); the kept one, among the feasible the largest touchdown margin,
    then the least cost."""
    reason, L = paths.checks.reason, paths.checks.L
    T = t.shape[0]
    fails = reason != 0
    first_fail = jnp.where(jnp.any(fails, 1), jnp.argmax(fails, 1), T).astype(jnp.int32)
    reason_c = jnp.take_along_axis(reason, jnp.minimum(first_fail, T - 1)[:, None], 1)[:, 0]
    reason_c = jnp.where(first_fail < T, reason_c, 0)
    cost = jnp.sum(0.5 * (L[:, 1:] + L[:, :-1]) * (t[1:] - t[:-1]), axis=1)  # eq. (20)
    feasible = (first_fail == T) & jnp.isfinite(cost)
    cost = jnp.where(feasible, cost, jnp.inf)
    margin = td.margin[paths.touchdown]
    reachable_ = jnp.any(feasible)
    top = feasible & (
        jnp.where(feasible, margin, -jnp.inf) >= jnp.max(jnp.where(feasible, margin, -jnp.inf))
    )
    best = jnp.where(reachable_, jnp.argmin(jnp.where(top, cost, jnp.inf)), 0)
    return PathVerdicts(feasible, first_fail, reason_c, cost, margin, reachable_, best)


@jax.jit
def regrasp(
    model: HandModel,
    params: LocalPlannerParams,
    q_A,
    pos,
    rot,
    dT,
    starts,
    lifts,
    allowed,
    choose=-1,
) -> RegraspResult:
    """The regrasp edges of one tree node (module docstring): every finger lifted in turn,
    touching down from each start posture; the touchdowns that pass every check at rest, the
    best :data:`PATHS` of them by margin, each at every lift height; the best feasible kept.

    Args:
      model, params: the hand and the local planner's parameters (T = params.steps samples);
      q_A (J,): the hand at the node; pos (3,), rot (3, 3): the object's pose there (at rest);
      dT (): the edge's duration [s]; starts (S, J): the touchdown IK's start postures
      (:func:`touchdown_starts`); lifts (H,): lift heights [m] (:func:`lift_heights`); allowed (F,)
      bool: the fingers that may be lifted (the others' touchdowns are NOT_ALLOWED); choose
      () int: the candidate whose trajectories to return when it is feasible (a search that
      picks a relocation by what follows it), -1: the kernel's own (largest margin, then cost).
    Returns:
      :class:`RegraspResult`: touchdowns over F S (finger-major), candidates (paths) over
      C = min(PATHS, F S) H.

    Jitted at its own boundary (compiles once per (S, H), T and model structure).
    """
    node = Node(q_A, pos, rot, contact_state(model, params.shape, q_A, pos, rot),
                jnp.asarray(own_joints(model)))  # fmt: skip
    t = edge_times(params.steps, dT, dtype=q_A.dtype)
    with jax.named_scope("holding"):
        hold = holding(model, params, node)
    with jax.named_scope("touchdowns"):
        td = touchdowns(model, params, node, starts, allowed, hold)
    with jax.named_scope("paths"):
        paths = candidate_paths(model, params, node, t, dT, lifts, td, hold)
    with jax.named_scope("verdicts"):
        v = path_verdicts(t, td, paths)
        chosen = jnp.asarray(choose).astype(v.best.dtype)
        pick = (chosen >= 0) & v.feasible[jnp.clip(chosen, 0, v.feasible.shape[0] - 1)]
        v = v._replace(best=jnp.where(pick, chosen, v.best))
    return regrasp_result(node, t, hold, td, paths, v)


def compile_regrasp(model: HandModel, params: LocalPlannerParams, q, pos, rot):
    """:func:`regrasp` compiled for ``model`` and ``params`` at the shapes a search calls it
    with (one node: q (J,), pos (3,), rot (3, 3); :func:`touchdown_starts`; :data:`LIFTS_M`;
    a choice): the compiled program. Host-side."""
    starts = touchdown_starts(model, q, q)
    return regrasp.lower(
        model, params, q, pos, rot, np.float64(1.0), starts, lift_heights(params.radii),
        np.ones(model.n_fingers, bool), np.int32(-1),
    ).compile()  # fmt: skip


def regrasp_result(node: Node, t, hold: Holding, td: Touchdowns, paths: Paths, v: PathVerdicts):
    """The :class:`RegraspResult` of the stages' answers: the best candidate's trajectories
    (the holding forces in {U}: the holding contacts do not move; the lifted finger's force 0,
    its contact NaN between the ends)."""
    F, T = node.cs.point.shape[0], t.shape[0]
    dt = node.q_A.dtype
    best, c = v.best, paths.checks
    lifted = jnp.arange(F) == paths.finger[best]
    inner = (jnp.arange(T) > 0) & (jnp.arange(T) < T - 1)
    hide = (inner[:, None] & lifted[None, :])[..., None]
    nan = jnp.asarray(jnp.nan, dt)
    f_local = hold.force[paths.finger[best]].reshape(F, 3)
    f_world = jnp.einsum("fab,fb->fa", node.cs.frame, f_local)
    q = paths.q[best]
    return RegraspResult(
        touchdown_finger=td.finger, touchdown_reason=td.reason, touchdown_margin=td.margin,
        touchdown_q=td.q, touchdown=paths.touchdown, finger=paths.finger, feasible=v.feasible,
        first_fail=v.first_fail, reason=v.reason, cost=v.cost, margin=v.margin,
        holds=hold.holds, reachable=v.reachable, best=best, t=t, q=q, qd=paths.qd[best],
        qdd=paths.qdd[best], tau=c.tau[best], force=jnp.broadcast_to(f_world, (T, F, 3)),
        contact_point=jnp.where(hide, nan, c.contact_point[best]),
        contact_normal=jnp.where(hide, nan, c.contact_normal[best]),
        object_pos=jnp.broadcast_to(node.pos, (T, 3)),
        object_rot=jnp.broadcast_to(node.rot, (T, 3, 3)), q_B=q[-1],
        mode=jnp.where(lifted, LIFTED, ROLLING).astype(jnp.int32),
    )  # fmt: skip
