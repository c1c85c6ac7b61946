"""REACHABLE and OPTIMAL_CM: the batched local planner (paper Fig. 5, section III.B).

For an edge X_A -> X_B (object poses) and the hand state q_A at X_A, GENERATE_TRAJ gives the
object trajectory of eqs. (13)-(16); then for every admissible contact mode at once (vmap) the
joint trajectory is integrated from q_A (eq. 5 per step, lax.scan: rolling is non-holonomic)
and every step is checked (vmap over steps): rank conditions (8)-(9), the contact inside the
plate, joint limits, contact kept, no link in the object and no two fingers too close, the
force distribution (eqs. 6, 7, 10, 11), torque limits. A mode reaches X_B only if every step
passes; OPTIMAL_CM picks the feasible mode of least cost J (eq. 20).

The axes, in one place (:func:`reachable`): every (edge, mode) pair of E edges and N modes is
one instance of a flat batch B = E N; the T steps of all instances advance together, chunk by
chunk (C steps: integrate, then check), and the loop ends after the first chunk in which every
instance has met a failing step. The velocity field's kinematics at each sample (contacts,
grasp map, hand Jacobian) serve the checks too, and the force solves run only where the
geometric checks passed and stop once their verdict is decided, each lane for itself
(friction.solve_forces_batch: the undecided lanes set apart after a few blocks, so one hard
solve no longer paces the whole batch).

Joint velocities (one instant, one mode; DESIGN section 2): the active rows of eq. (5),
``J_A qd = G_A^T V_O`` with Baumgarte feedback ``+ k_b gap`` on every normal row, solved for the
minimum-norm ``qd``; a sliding finger's remaining freedom (null space of the active rows) tracks
the object tangentially and moves its contact toward the plate centre,
``J_t qd ~ G_t^T V_O + k(t) uv`` (damped least squares, gain ``k(t)`` scaled with the
trajectory's speed profile d'(t) so that it vanishes at both ends). Integration: explicit
midpoint (second order); accelerations by fourth-order differences of the sampled velocities
(the five samples nearest inside the edge; see :func:`sample_accelerations`).

The parameters (:class:`LocalPlannerParams`) come from a config on the host,
:func:`jaxmanip.params.params_from_config`. Jitted at their boundary (inlined when called from
jitted code): :func:`reachable`, and the kernels for one instant and one mode it is made of,
:func:`velocity_field` (:func:`joint_velocity`), :func:`geometric_checks` and
:func:`check_instant`. :func:`integrate_and_check` and :func:`sample_accelerations` are pure
functions for jitted callers; :func:`reason_name` and :func:`make_edges` are host-side. The
clearance check's distances are :mod:`jaxmanip.collision`'s.
"""

from __future__ import annotations

import enum
import functools

import jax
import jax.numpy as jnp
import numpy as np

from . import dynamics, ellipsoid, friction
from ._pytree import pytree_dataclass, static
from .collision import plate_distances, plates_clear
from .contact import (
    SLIDING,
    ContactState,
    contact_state,
    grasp_map,
    hand_jacobian,
    plate_coordinate_rates,
    rank_margins,
    row_mask,
)
from .geometry import ObjectState, edge_rotation, edge_times, edge_trajectory, smoothstep
from .hand import HandModel
from .linalg import spd_solve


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
    """Numbers of the local planner; floats are traced (a change never recompiles). Built on
    the host by :func:`jaxmanip.params.params_from_config`.

    Attributes (shape):
      radii (3,), mass (), inertia (3, 3): the ellipsoid; gravity (3,) in {U}
      W (J,) torque weights of the cost (eq. 20)
      gap_tol, plate_margin, clearance, rank_tol: check tolerances [m, m, m, -]
      effort_scale: the torque check's limit, ``(1 - hand.effort_margin)`` times the efforts
      baumgarte [1/s], recentre_gain [1/s], recentre_damping [m^2]
      solver: friction.SolverSettings
      body_points (P, 3): sample points on the links, in their link frames
    Static:
      steps: samples per edge T; chunk: samples checked per chunk C (>= 3; REACHABLE stops
      after the first chunk in which every (edge, mode) of the batch has failed); modes:
      (N, F) admissible modes (eq. 19)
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
    effort_scale: jnp.ndarray
    baumgarte: jnp.ndarray
    recentre_gain: jnp.ndarray
    recentre_damping: jnp.ndarray
    solver: friction.SolverSettings
    body_points: jnp.ndarray
    steps: int = static()
    chunk: int = static()
    modes: tuple = static()
    body_link: tuple = static()
    object_points: tuple = static()
    finger_pairs: tuple = static()


@pytree_dataclass
class Edge:
    """One local-planning problem (batched by a leading axis E).

    p_A, p_B (3,), R_A, R_B (3, 3): object poses in {U}; q_A (J,): hand at X_A; dT (): duration.
    jax arrays, or numpy ones straight into a compiled REACHABLE (the planner's loop).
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


# ReachResult's fields holding the chosen mode's trajectories (T samples per edge): what a path
# keeps of each edge (tree.PlanResult.path, refine, plan files)
EDGE_KEYS = (
    "t",
    "q",
    "qd",
    "tau",
    "force",
    "contact_point",
    "contact_normal",
    "object_pos",
    "object_rot",
)


# ----------------------------------------------------------------------------- one instant


@pytree_dataclass
class Instant:
    """What the velocity field computes at one (q, t) and the step's checks reuse.

    cs: ContactState; G (6, 3F) grasp map; J (3F, J) hand Jacobian; X: ObjectState at t.
    """

    cs: ContactState
    G: jnp.ndarray
    J: jnp.ndarray
    X: ObjectState


@jax.jit
def velocity_field(
    model: HandModel, params: LocalPlannerParams, edge: Edge, mode, q, t, xi=None
) -> tuple[jnp.ndarray, Instant]:
    """The joint velocity field of one mode along one edge: qd = v(q, t) (eqs. 3-5).

    The active rows of eq. (5), ``J_A qd = G_A^T V_O`` with Baumgarte feedback on the normal
    rows, solved for the minimum-norm qd, plus the sliding fingers' re-centring in the null
    space (module docstring; DESIGN section 2). The object's pose and twist at t follow eqs.
    (13)-(16).

    Args:
      model: the hand; params: :class:`LocalPlannerParams`; edge: one :class:`Edge` (no batch
      axis); mode (F,) int (0 rolling, 1 sliding); q (J,) float; t () float in [0, dT]; xi
      (3,) or None: the edge's rotation vector (:func:`jaxmanip.geometry.edge_rotation`),
      computed here when None (:func:`integrate_and_check` computes it once per edge).
    Returns:
      (qd (J,) of q's dtype, :class:`Instant`: the contacts, G_A (6, 3F), J_A (3F, J) and the
      object state at t, which :func:`check_instant` reuses).

    Jitted at its own boundary (inlined when called from jitted code); one instant and one
    mode: :func:`integrate_and_check` vmaps it over instances.
    """
    X = edge_trajectory(edge.p_A, edge.R_A, edge.p_B, edge.R_B, t, edge.dT, xi)
    cs = contact_state(model, params.radii, q, X.pos, X.rot)
    G = grasp_map(cs.point, cs.frame, X.pos)
    J = hand_jacobian(model, cs)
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
    Kinv_bA = spd_solve(K, jnp.concatenate([(mask * b)[:, None], A], axis=1))  # K^-1 [mask b|A]
    AtKinv_bA = A.T @ Kinv_bA  # one product for both: A^T K^-1 [mask b | A]
    qd0 = AtKinv_bA[:, 0]
    P = jnp.eye(q.shape[0], dtype=dt) - AtKinv_bA[:, 1:]  # null-space projector
    # secondary task, sliding fingers only: move the contact on the plate toward its centre,
    # d(uv)/dt = -k(t) uv, with the exact plate-coordinate kinematics (the contact also moves
    # across the plate as the object turns relative to it: feed that forward)
    sliding = (jnp.asarray(mode) == SLIDING).astype(dt)
    s2 = jnp.repeat(sliding, 2)

    # (2F, J) and (2F,), in closed form from the kinematics at hand (contact.py)
    J_uv, duv_dt = plate_coordinate_rates(model, params.radii, cs, X.pos, X.rot, X.vel, X.omega)
    gain = params.recentre_gain * profile
    b2 = s2 * (-gain * cs.uv.reshape(-1) - duv_dt - J_uv @ qd0)
    JN = (J_uv * s2[:, None]) @ P
    K2 = JN @ JN.T + params.recentre_damping * jnp.eye(2 * F, dtype=dt)
    qd = qd0 + JN.T @ spd_solve(K2, b2)
    return qd, Instant(cs=cs, G=G, J=J, X=X)


@jax.jit
def joint_velocity(model: HandModel, params: LocalPlannerParams, edge: Edge, mode, q, t):
    """qd (J,) at time t () of one edge, one mode (F,): :func:`velocity_field` without its
    kinematics (eqs. 3-5 with Baumgarte and re-centring). Jitted at its own boundary."""
    return velocity_field(model, params, edge, mode, q, t)[0]


@functools.partial(jax.jit, static_argnames="plates")
def geometric_checks(
    model: HandModel, params: LocalPlannerParams, mode, q, inst: Instant, plates: bool = True
):
    """The checks of one step that need no forces, in :class:`Reason` order.

    Rank: G_A of rank 6 and J_A of full row rank (eqs. 8, 9, singular values above
    ``rank_tol``); the contact inside the plate (less ``plate_margin``); q within the URDF
    limits; every contact touching (|gap| <= ``gap_tol``); link points clear of the object and
    fingers clear of each other (``clearance``).

    Args:
      model, params; mode (F,) int; q (J,); inst: :class:`Instant` at (q, t) from
      :func:`velocity_field`; plates (static): include the exact plate-to-plate distances in
      ``clear`` (False: the caller checks them batched, :func:`plates_clear`).
    Returns:
      (rank_ok, on_plate, in_limits, touching, clear): five () bool arrays.

    Jitted at its own boundary (inlined when called from jitted code; vmapped by
    :func:`integrate_and_check`; :mod:`jaxmanip.goal` calls it at rest).
    """
    dt = q.dtype
    cs, G, J, X = inst.cs, inst.G, inst.J, inst.X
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
    if plates:
        d_plates = plate_distances(model, cs.link_R, cs.link_p)
        clear_fingers = clear_fingers & jnp.all(d_plates >= params.clearance)
    return rank_ok, on_plate, in_limits, touching, clear_obj & clear_fingers


@jax.jit
def check_instant(
    model: HandModel,
    params: LocalPlannerParams,
    mode,
    q,
    qd,
    qdd,
    inst: Instant,
    active=True,
    geometric=None,
):
    """Every check of one step, one mode: INVERSE_PROBLEM of Fig. 5 at one instant.

    Finite state, the :func:`geometric_checks` (eqs. 8, 9 and the contact and clearance
    checks), a force distribution in the friction cones (sliding contacts on their rays) that
    balances the object (eqs. 6, 7, 10) with the hand's dynamics (eq. 11), and the torque
    limits; the first failing check is the reason.

    Args:
      model, params; mode (F,) int; q, qd, qdd (J,); inst: :class:`Instant` at (q, t) from
      :func:`velocity_field`; active () bool: run the force solve (it runs only where
      ``active`` and the geometric checks pass: its verdict matters nowhere else);
      geometric: the result of :func:`geometric_checks` at this instant, when the caller has it.
    Returns:
      (reason () int32 :class:`Reason`, L () the cost integrand of eq. (20), tau (J,), contact
      point (F, 3), contact normal (F, 3) into the object, finger-on-object force (F, 3) in {U}),
      floats in q's dtype.

    Jitted at its own boundary (inlined when called from jitted code; vmapped by
    :func:`integrate_and_check`).
    """
    if geometric is None:
        geometric = geometric_checks(model, params, mode, q, inst)
    problem, needed = force_problem(model, params, mode, q, qd, qdd, inst, active, geometric)
    sol = friction.solve_forces(*problem, params.solver, active=needed)
    return step_verdict(model, params, q, qd, qdd, inst, geometric, sol)


def force_problem(
    model: HandModel, params: LocalPlannerParams, mode, q, qd, qdd, inst, active, geometric
):
    """The force-distribution problem of one step (eqs. 6, 7, 10, 11): ``((G (6, 3F), w (6,),
    J (3F, J), tau0 (J,), W (J,), sliding (F,) bool, slip (F, 2)), needed () bool)``, the
    arguments of :func:`jaxmanip.friction.solve_forces` before its settings, and whether the
    solve is needed (``active`` and every geometric check passed). Pure; for jitted callers."""
    cs, G, J, X = inst.cs, inst.G, inst.J, inst.X
    F = cs.point.shape[0]
    needed = jnp.asarray(active, bool) & jnp.all(jnp.stack(geometric))
    V = jnp.concatenate([X.vel, X.omega])
    v_rel = (G.T @ V - J @ qd).reshape(F, 3)
    sliding = jnp.asarray(mode) == SLIDING
    w = dynamics.object_wrench(
        params.mass, params.inertia, X.rot, X.acc, X.omega, X.alpha, params.gravity
    )
    tau0 = dynamics.inverse_dynamics(model, q, qd, qdd, params.gravity)
    # a sliding contact's rows: only z is constrained, so its tangential force follows eq. (7)
    return (G, w, J, tau0, params.W, sliding, v_rel[:, :2]), needed


def step_verdict(model: HandModel, params: LocalPlannerParams, q, qd, qdd, inst, geometric, sol):
    """:func:`check_instant`'s answer from the step's geometric checks and its force solution
    ``sol`` (:class:`jaxmanip.friction.ForceSolution`): (reason, L, tau, contact point, normal,
    finger-on-object force in {U}). Pure; for jitted callers."""
    dt = q.dtype
    cs = inst.cs
    F = cs.point.shape[0]
    torque_ok = jnp.all(jnp.abs(sol.tau) <= params.effort_scale * jnp.asarray(model.effort, dt))
    f = sol.f.reshape(F, 3)
    f_world = jnp.einsum("fab,fb->fa", cs.frame, f)
    finite = (
        jnp.all(jnp.isfinite(q))
        & jnp.all(jnp.isfinite(qd))
        & jnp.all(jnp.isfinite(qdd))
        & jnp.all(jnp.isfinite(sol.tau))
        & jnp.all(jnp.isfinite(f))
    )
    checks = [finite, *geometric, sol.feasible, torque_ok]
    reason = jnp.int32(0)
    for code, ok in reversed(list(enumerate(checks, start=1))):
        reason = jnp.where(ok, reason, jnp.int32(code))
    return reason, sol.cost, sol.tau, cs.point, cs.frame[:, :, 2], f_world


# First-derivative weights of the five-sample Lagrange stencils (fourth order), times 12 h:
# row r is the stencil for a sample r - 2 places from the nearest edge end it may not pass;
# offsets -4 .. 4 around the sample (rows 0, 1 at the first two samples of an edge, 2 inside,
# 3, 4 at the last two).
_STENCILS = np.array(
    [
        [0, 0, 0, 0, -25, 48, -36, 16, -3],  # s = 0: samples s .. s + 4
        [0, 0, 0, -3, -10, 18, -6, 1, 0],  # s = 1: samples s - 1 .. s + 3
        [0, 0, 1, -8, 0, 8, -1, 0, 0],  # inside: samples s - 2 .. s + 2
        [0, -1, 6, -18, 10, 3, 0, 0, 0],  # s = T - 2: samples s - 3 .. s + 1
        [3, -16, 36, -48, 25, 0, 0, 0, 0],  # s = T - 1: samples s - 4 .. s
    ]
)


def sample_accelerations(qd_window, h, idx, T: int):
    """qdd at C consecutive samples ``idx = s0 .. s0 + C - 1`` of an edge of T samples, from qd
    at samples ``s0 - 4 .. s0 + C + 3``: the derivative of the quartic through the five samples
    nearest to s inside the edge (central ``(qd[s-2] - 8 qd[s-1] + 8 qd[s+1] - qd[s+2]) / 12h``,
    shifted windows at the first and last two samples), fourth order everywhere.

    Fourth order, not second: an independent check differentiates the plan's samples, and at a
    short edge's ends second-order differences put eq. (11)'s torques 3e-3 off (issue 20).
    Each sample's qdd reads only the five samples of its stencil, and rows of the window outside
    the edge (samples < 0 or >= T) are zeroed first: a non-finite value anywhere else cannot
    reach it.

    qd_window (C + 8, J); h: the step (); idx (C,) int; -> (C, J). qdd enters eq. (11).
    Traceable, not jitted here.
    """
    W = qd_window
    C = W.shape[0] - 8
    sample = idx[0] - 4 + jnp.arange(C + 8, dtype=idx.dtype)
    W = jnp.where(((sample >= 0) & (sample < T))[:, None], W, 0)
    shifted = [W[o : o + C] for o in range(9)]  # (C, J) each: offsets -4 .. 4

    def stencil(r):  # only the offsets a stencil weighs are read: a NaN elsewhere stays there
        return sum(int(c) * shifted[o] for o, c in enumerate(_STENCILS[r]) if c != 0)

    out = stencil(2)
    for r, at in ((0, 0), (1, 1), (3, T - 2), (4, T - 1)):
        out = jnp.where((idx == at)[:, None], stencil(r), out)
    return out / (12 * h)


# ----------------------------------------------------------------------------- the batch


LAG = 2  # samples the checks of a chunk run behind its integration (qdd needs qd[s + 2])


def _chunks(params):
    """(C, K, Tp): samples per chunk, chunks, padded length (K C >= T + LAG: the checks run
    LAG samples behind the integration, so the last sample T - 1 is checked in chunk K - 1)."""
    T, C = params.steps, params.chunk
    K = -(-(T + LAG) // C)
    return C, K, K * C


def _instances(model, params, edges: Edge):
    """Flatten (E edges) x (N modes) into B = E N instances: (edge (B,), mode (B, F))."""
    modes = jnp.asarray(np.array(params.modes, dtype=np.int32))
    N = modes.shape[0]
    E = edges.q_A.shape[0]
    rep = lambda a: jnp.repeat(a, N, axis=0)  # noqa: E731
    return jax.tree.map(rep, edges), jnp.tile(modes, (E, 1))


@pytree_dataclass
class SampleBuffers:
    """Per-sample trajectories of B instances, Tp padded samples (sample s at index s + LAG).

    q, qd, tau (B, Tp, J): joint angles, velocities, torques; L (B, Tp): the cost integrand of
    eq. (20); force (B, Tp, F, 3): finger-on-object forces in {U}; contact_point,
    contact_normal (B, Tp, F, 3) in {U} (normal into the object).
    """

    q: jnp.ndarray
    qd: jnp.ndarray
    tau: jnp.ndarray
    L: jnp.ndarray
    force: jnp.ndarray
    contact_point: jnp.ndarray
    contact_normal: jnp.ndarray


@pytree_dataclass
class ChunkLoopState:
    """The state of :func:`integrate_and_check`'s loop over chunks, B instances.

    k () int32: chunks done; alive (B,) bool: no failing sample yet; first_fail (B,) int32
    (T when none) and reason (B,) int32 (:class:`Reason`) of the first failing sample;
    q (B, J): q at sample i0 = k C; q_prev (B, LAG, J): q at samples i0 - LAG .. i0 - 1;
    qd_prev (B, LAG + 4, J): qd at samples i0 - LAG - 4 .. i0 - 1; inst_prev: :class:`Instant`
    with leading axes (B, LAG), the velocity field's kinematics at samples i0 - LAG .. i0 - 1;
    buf: :class:`SampleBuffers` (B, Tp, ...), sample s at index s + LAG.
    """

    k: jnp.ndarray
    alive: jnp.ndarray
    first_fail: jnp.ndarray
    reason: jnp.ndarray
    q: jnp.ndarray
    q_prev: jnp.ndarray
    qd_prev: jnp.ndarray
    inst_prev: Instant
    buf: SampleBuffers


@pytree_dataclass
class InstanceResult:
    """:func:`integrate_and_check`'s answer for B (edge, mode) instances, T samples.

    feasible (B,) bool; first_fail (B,) int32 (T when none); reason (B,) int32 (:class:`Reason`
    at first_fail); cost (B,) (J of eq. 20, inf when infeasible); t (B, T); samples:
    :class:`SampleBuffers` of the T samples, (B, T, ...) (sample s at index s).
    """

    feasible: jnp.ndarray
    first_fail: jnp.ndarray
    reason: jnp.ndarray
    cost: jnp.ndarray
    t: jnp.ndarray
    samples: SampleBuffers


def integrate_and_check(
    model: HandModel, params: LocalPlannerParams, edge: Edge, mode
) -> InstanceResult:
    """Every (edge, mode) instance at once (leading axis B), chunk by chunk.

    Chunk k (C samples, ``i0 = k C``) integrates explicit midpoint steps from sample i0 to
    i0 + C, keeping qd and the velocity field's kinematics at every sample, and checks the
    samples ``s = i0 - LAG .. i0 + C - LAG - 1`` (LAG = 2 behind, so that qd[s + 2] is known for
    the five-sample difference of qdd, :func:`sample_accelerations`). An instance stops at the
    first chunk with a failing sample (its state is then kept as it was); the loop ends when
    every instance has stopped or all K chunks (K C >= T + LAG samples) are done. Buffers hold
    sample s at index s + LAG.

    Args:
      model, params; edge: :class:`Edge` with leading axis B; mode (B, F) int.
    Returns:
      :class:`InstanceResult` with leading axis B: the verdict of every instance (Fig. 5's
      INVERSE_PROBLEM over its T steps), its cost (eq. 20) and trajectories.

    Traceable, not jitted here: :func:`reachable` is its jitted caller. Loop state:
    :class:`ChunkLoopState`.
    """
    T = params.steps
    C, K, Tp = _chunks(params)
    B, J_n = edge.q_A.shape
    dt = edge.q_A.dtype
    F = len(params.modes[0])
    denom = jnp.asarray(T - 1, dt)
    h = edge.dT * (1 / denom)  # (B,) = t[1] - t[0] of edge_times

    xi = edge_rotation(edge.R_A, edge.R_B)  # (B, 3), once per edge, not per sample

    def velocity(e, m, q, t, xi=None):
        return velocity_field(model, params, e, m, q, t, xi)

    vel = jax.vmap(velocity)
    problem_flat = jax.vmap(
        lambda m, q, qd, qdd, inst, act, geo: force_problem(
            model, params, m, q, qd, qdd, inst, act, geo
        )
    )
    verdict_flat = jax.vmap(
        lambda q, qd, qdd, inst, geo, sol: step_verdict(model, params, q, qd, qdd, inst, geo, sol)
    )

    def check_flat(m, q, qd, qdd, inst, act, geo):
        # check_instant over the flat batch, the force solves batched apart: every lane of a
        # vmapped while loop would run as long as the slowest (friction.solve_forces_batch)
        problem, needed = problem_flat(m, q, qd, qdd, inst, act, geo)
        sol = friction.solve_forces_batch(*problem, params.solver, needed)
        return verdict_flat(q, qd, qdd, inst, geo, sol)

    def geometric_flat(m, q, inst, live):  # the B C samples of a chunk, the plates apart
        geo = jax.vmap(lambda m, q, inst: geometric_checks(model, params, m, q, inst, False))(
            m, q, inst
        )
        clear = geo[4] & plates_clear(model, params.clearance, inst.cs.link_R, inst.cs.link_p, live)
        return (*geo[:4], clear)

    def flat(x):  # (B, C, ...) -> (B C, ...)
        return jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:]), x)

    def unflat(x, Cn):
        return jax.tree.map(lambda a: a.reshape(-1, Cn, *a.shape[1:]), x)

    def time_of(i):  # i () int -> (B,)
        return edge.dT * (i.astype(dt) / denom)

    def integrate(q, i):
        t = time_of(i)
        k1, inst = vel(edge, mode, q, t, xi)
        k2, _ = vel(edge, mode, q + 0.5 * h[:, None] * k1, t + 0.5 * h, xi)
        return q + h[:, None] * k2, (q, k1, inst)

    inst_shape = jax.eval_shape(
        velocity, jax.tree.map(lambda a: a[0], edge), mode[0], edge.q_A[0], edge.dT[0]
    )[1]
    zeros = lambda *s: jnp.zeros((B, *s), dt)  # noqa: E731
    init = ChunkLoopState(
        k=jnp.int32(0),
        alive=jnp.ones(B, bool),
        first_fail=jnp.full(B, T, jnp.int32),
        reason=jnp.zeros(B, jnp.int32),
        q=edge.q_A,
        q_prev=jnp.repeat(edge.q_A[:, None], LAG, axis=1),
        qd_prev=zeros(LAG + 4, J_n),
        inst_prev=jax.tree.map(lambda a: jnp.zeros((B, LAG, *a.shape), a.dtype), inst_shape),
        buf=SampleBuffers(
            q=zeros(Tp, J_n),
            qd=zeros(Tp, J_n),
            tau=zeros(Tp, J_n),
            L=zeros(Tp),
            force=zeros(Tp, F, 3),
            contact_point=zeros(Tp, F, 3),
            contact_normal=zeros(Tp, F, 3),
        ),
    )

    def cond(s: ChunkLoopState):
        return jnp.any(s.alive) & (s.k < K)

    def body(s: ChunkLoopState) -> ChunkLoopState:
        i0 = s.k * C
        q_end, (qs, qds, insts) = jax.lax.scan(integrate, s.q, i0 + jnp.arange(C, dtype=jnp.int32))
        # scan outputs are (C, B, ...): samples i0 .. i0 + C - 1; to (B, C, ...)
        qs, qds = jnp.swapaxes(qs, 0, 1), jnp.swapaxes(qds, 0, 1)
        insts = jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), insts)
        cat = lambda a, b: jnp.concatenate([a, b[:, : C - LAG]], axis=1)  # noqa: E731
        q_c = cat(s.q_prev, qs)  # samples s = i0 - LAG .. i0 + C - LAG - 1
        inst_c = jax.tree.map(cat, s.inst_prev, insts)
        # qd at samples i0 - LAG - 4 .. i0 + C + 1 (the last two rows are never read)
        qd_w = jnp.concatenate([s.qd_prev, qds, jnp.zeros_like(qds[:, :2])], axis=1)
        idx = i0 - LAG + jnp.arange(C, dtype=jnp.int32)
        qdd_c = jax.vmap(sample_accelerations, in_axes=(0, 0, None, None))(qd_w, h, idx, T)
        qd_c = qd_w[:, 4 : C + 4]
        valid = (idx >= 0) & (idx < T)
        # the samples (B, C) as one flat batch of B C (one vmap level: the force solver's while
        # loop then batches once)
        m_c = jnp.repeat(mode, C, axis=0)
        q_f, qd_f, qdd_f, inst_f = flat((q_c, qd_c, qdd_c, inst_c))
        # samples whose answers are read: valid ones of live instances
        read = (s.alive[:, None] & valid[None]).reshape(-1)
        geo = geometric_flat(m_c, q_f, inst_f, read)
        geo_ok = unflat(jnp.all(jnp.stack(geo), axis=0), C) | ~valid[None]
        # the force solves a chunk needs: the edge's samples (not those before it or past its
        # end) of live instances, up to the first that fails a geometric check (later samples
        # cannot be the first failure)
        needed = s.alive[:, None] & valid[None] & (jnp.cumsum(~geo_ok, axis=1) == 0)
        out = check_flat(m_c, q_f, qd_f, qdd_f, inst_f, needed.reshape(-1), geo)
        reason, L, tau, point, normal, force = unflat(out, C)
        reason = jnp.where(valid[None], reason, 0)  # (B, C)
        bad = reason != 0
        fails = jnp.any(bad, axis=1)
        j = jnp.argmax(bad, axis=1).astype(jnp.int32)
        live = s.alive
        new = SampleBuffers(
            q=q_c, qd=qd_c, tau=tau, L=L, force=force, contact_point=point, contact_normal=normal
        )

        def write(buf, x):
            upd = jax.lax.dynamic_update_slice_in_dim(buf, x, i0, axis=1)  # sample i0 - LAG
            return jnp.where(live.reshape(-1, *([1] * (buf.ndim - 1))), upd, buf)

        keep = lambda a, b: jnp.where(live.reshape(-1, *([1] * (a.ndim - 1))), a, b)  # noqa: E731
        return ChunkLoopState(
            k=s.k + 1,
            alive=live & ~fails,
            first_fail=jnp.where(live & fails, idx[j], s.first_fail),
            reason=jnp.where(
                live & fails, jnp.take_along_axis(reason, j[:, None], 1)[:, 0], s.reason
            ),
            q=keep(q_end, s.q),
            q_prev=keep(qs[:, -LAG:], s.q_prev),
            qd_prev=keep(jnp.concatenate([s.qd_prev, qds], axis=1)[:, -(LAG + 4) :], s.qd_prev),
            inst_prev=jax.tree.map(lambda a, b: keep(a[:, -LAG:], b), insts, s.inst_prev),
            buf=jax.tree.map(write, s.buf, new),
        )

    s = jax.lax.while_loop(cond, body, init)
    buf = jax.tree.map(lambda v: v[:, LAG : T + LAG], s.buf)
    t = jax.vmap(lambda dT: edge_times(T, dT, dtype=dt))(edge.dT)  # (B, T)
    L = buf.L
    cost = jnp.sum(0.5 * (L[:, 1:] + L[:, :-1]) * (t[:, 1:] - t[:, :-1]), axis=1)  # eq. (20)
    feasible = s.alive & jnp.isfinite(cost)
    cost = jnp.where(feasible, cost, jnp.inf)
    return InstanceResult(
        feasible=feasible, first_fail=s.first_fail, reason=s.reason, cost=cost, t=t, samples=buf
    )


@jax.jit
def reachable(model: HandModel, params: LocalPlannerParams, edges: Edge) -> ReachResult:
    """REACHABLE + OPTIMAL_CM for a batch of edges (paper Fig. 5).

    Axes: ``edges`` has a leading axis E; every (edge, mode) pair, modes N all admissible ones
    (eq. 19), is one instance of a batch of E N; the T steps are integrated and checked chunk
    by chunk for all instances at once, and the loop stops after the first chunk in which every
    instance has met a failing step (see :func:`integrate_and_check`). Returns a
    :class:`ReachResult` with leading axis E. Compiles once per (E, T, N) and model structure.

    Args:
      model: the hand; params: :class:`LocalPlannerParams`
      (:func:`jaxmanip.params.params_from_config`); edges: :class:`Edge` with leading axis E,
      floats of params' dtype.
    Returns:
      :class:`ReachResult`, leading axis E: REACHABLE's verdict (reachable (E,) bool), every
      mode's verdict, first failing step, reason and cost (eq. 20), and OPTIMAL_CM's choice
      (best (E,)) with its trajectories.

    Jitted at its own boundary (``jax.jit``; ``reachable.lower(...).compile()`` works).
    """
    E = edges.q_A.shape[0]
    N = len(params.modes)
    edge_b, mode_b = _instances(model, params, edges)
    per = integrate_and_check(model, params, edge_b, mode_b)
    per = jax.tree.map(lambda a: a.reshape(E, N, *a.shape[1:]), per)
    reachable_ = jnp.any(per.feasible, axis=1)
    best = jnp.where(reachable_, jnp.argmin(per.cost, axis=1), 0)
    pick = lambda x: jax.vmap(lambda a, b: a[b])(x, best)  # noqa: E731
    t = pick(per.t)
    X = jax.vmap(edge_trajectory)(edges.p_A, edges.R_A, edges.p_B, edges.R_B, t, edges.dT)
    q = pick(per.samples.q)
    return ReachResult(
        feasible=per.feasible,
        first_fail=per.first_fail,
        reason=per.reason,
        cost=per.cost,
        reachable=reachable_,
        best=best,
        t=t,
        q=q,
        qd=pick(per.samples.qd),
        tau=pick(per.samples.tau),
        force=pick(per.samples.force),
        contact_point=pick(per.samples.contact_point),
        contact_normal=pick(per.samples.contact_normal),
        object_pos=X.pos,
        object_rot=X.rot,
        q_B=q[:, -1],
    )


def reason_name(code: int) -> str:
    """The name of a :class:`Reason` code (an int, or a () integer array): "ok", "off plate",
    ...; ``unknown(<code>)`` for others. Host-side."""
    return REASON_NAMES.get(int(code), f"unknown({int(code)})")


def make_edges(p_A, R_A, p_B, R_B, q_A, dT) -> Edge:
    """Per-edge arrays, each with leading axis E, as an :class:`Edge` batch: p_A, p_B (E, 3),
    R_A, R_B (E, 3, 3) object poses X_A, X_B in {U}; q_A (E, J); dT (E,) the switching interval
    [s] of eqs. (13)-(16). No copy, no jit: a constructor, host-side or traced alike."""
    return Edge(p_A=p_A, R_A=R_A, p_B=p_B, R_B=R_B, q_A=q_A, dT=dT)
