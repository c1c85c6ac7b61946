"""The local planner at one instant (paper Fig. 5): its parameters, the edge, the joint velocity
field and the checks of one step (INVERSE_PROBLEM), for one mode or a batch;
:mod:`jaxmanip.planning.local_planner` runs them over edges, modes and steps (REACHABLE) and
re-exports every name here.

Joint velocities (eq. 5): the active rows ``J_A qd = G_A^T V_O`` with Baumgarte feedback on
the normal rows, minimum-norm, plus a sliding finger's re-centring toward its slip target in
the null space (docs/local_planner.md, "The velocity field"). Accelerations: fourth-order
differences of the sampled velocities (:func:`sample_accelerations`).

Jitted at their boundary (inlined when called from jitted code): :func:`velocity_field`
(:func:`joint_velocity`), :func:`geometric_checks` (any batch shape) and
:func:`check_instant`; :func:`velocity_field_batch`, :func:`force_problem`,
:func:`step_verdict` and :func:`sample_accelerations` are pure functions for jitted callers.
"""

from __future__ import annotations

import enum
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..kernels import batch_minor as bm
from ..kernels import dynamics, friction
from ..kernels import shape as shapes
from ..kernels._pytree import pytree_dataclass, static
from ..kernels.collision import plates_clear
from ..kernels.contact import (
    SLIDING,
    ContactState,
    contact_state,
    grasp_map,
    hand_jacobian,
    plate_coordinate_rates,
    rank_margins_batch,
    row_mask,
)
from ..kernels.geometry import ObjectState, edge_trajectory, smoothstep
from ..kernels.hand import HandModel, plate_half_size
from ..kernels.shape import ObjectShape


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
    NOT_ALLOWED = 9  # the mode was not allowed for this edge (reachable's ``allowed``)


REASON_NAMES = {r.value: r.name.lower().replace("_", " ") for r in Reason}


@pytree_dataclass
class LocalPlannerParams:
    """Numbers of the local planner; floats are traced (a change never recompiles). Built on
    the host by :func:`jaxmanip.planning.params.params_from_config`.

    Attributes (shape):
      radii (3,), mass (), inertia (3, 3): the object (its exponent static); gravity (3,) in {U}
      W (J,) torque weights of the cost (eq. 20)
      gap_tol, plate_margin, clearance, rank_tol: check tolerances [m, m, m, -]
      effort_scale: the torque check's limit, ``(1 - hand.effort_margin)`` times the efforts
      baumgarte [1/s], recentre_gain [1/s], recentre_damping [m^2]
      slip_targets (K, F, 2) [m]: where a sliding finger's re-centring moves its contact, in
      plate coordinates (row 0 the plate centre; ``planner.slip_targets`` K)
      solver: friction.SolverSettings
      body_points (P, 3): sample points on the links, in their link frames
      pair_reach (K,): the radii of each finger pair's two points summed (round tips, thick
      links: balls); object_reach (O,): the radius of each point checked against the object
    Static:
      steps: samples per edge T; chunk: samples checked per chunk C (>= 3; REACHABLE stops
      after the first chunk in which every (edge, mode) of the batch has failed); modes:
      (N, F) admissible modes (eq. 19)
      body_link (P,): link of each body point; object_pairs: indices of points checked against
      the object; finger_pairs (K, 2): point pairs on different fingers checked for clearance
      exponent: the object's (:class:`jaxmanip.kernels.shape.ObjectShape`; 2 an ellipsoid)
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
    slip_targets: jnp.ndarray
    solver: friction.SolverSettings
    body_points: jnp.ndarray
    pair_reach: jnp.ndarray
    object_reach: jnp.ndarray
    steps: int = static()
    chunk: int = static()
    modes: tuple = static()
    body_link: tuple = static()
    object_points: tuple = static()
    finger_pairs: tuple = static()
    exponent: float = static(default=2.0)

    @property
    def shape(self) -> ObjectShape:
        """The object's shape (semi-axes and exponent)."""
        return ObjectShape(self.radii, self.exponent)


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


def static_instant(model: HandModel, params: LocalPlannerParams, q, pos, rot) -> Instant:
    """The :class:`Instant` of the hand at q (J,) with the object at rest at pos (3,), rot
    (3, 3): its contacts, G_A, J_A and a still object state. Pure; for jitted callers."""
    cs = contact_state(model, params.shape, q, pos, rot)
    z = jnp.zeros(3, q.dtype)
    X = ObjectState(pos=pos, rot=rot, vel=z, omega=z, acc=z, alpha=z)
    return Instant(cs=cs, G=grasp_map(cs.point, cs.frame, pos), J=hand_jacobian(model, cs), X=X)


# The step kernels' answers: NamedTuples (pytrees with named fields).
class GeometricChecks(NamedTuple):
    """:func:`geometric_checks`' answer, in :class:`Reason` order, () bool each (or the
    caller's batch axes): rank_ok (eqs. 8, 9), on_plate, in_limits, touching, clear."""

    rank_ok: jnp.ndarray
    on_plate: jnp.ndarray
    in_limits: jnp.ndarray
    touching: jnp.ndarray
    clear: jnp.ndarray

    def passed(self):
        """Every check passed (the batch axes kept)."""
        return jnp.all(jnp.stack(self), axis=0)


class ForceProblem(NamedTuple):
    """:func:`force_problem`'s force-distribution problem (eqs. 6, 7, 10, 11), the arguments of
    :func:`jaxmanip.kernels.friction.solve_forces` before its settings, in order: G (6, 3F), w (6,),
    Jc (3F, J), tau0 (J,), W (J,), sliding (F,) bool, slip (F, 2)."""

    G: jnp.ndarray
    w: jnp.ndarray
    Jc: jnp.ndarray
    tau0: jnp.ndarray
    W: jnp.ndarray
    sliding: jnp.ndarray
    slip: jnp.ndarray


class StepVerdict(NamedTuple):
    """:func:`check_instant`'s answer for one step: reason () int32 (:class:`Reason`), L () the
    cost integrand of eq. (20), tau (J,), contact_point (F, 3), contact_normal (F, 3) into the
    object, force (F, 3) finger-on-object in {U}; floats in q's dtype."""

    reason: jnp.ndarray
    L: jnp.ndarray
    tau: jnp.ndarray
    contact_point: jnp.ndarray
    contact_normal: jnp.ndarray
    force: jnp.ndarray


@jax.jit
def velocity_field(
    model: HandModel, params: LocalPlannerParams, edge: Edge, mode, q, t, xi=None, target=None
) -> tuple[jnp.ndarray, Instant]:
    """The joint velocity field of one mode along one edge: qd = v(q, t) (eqs. 3-5).

    The active rows of eq. (5), ``J_A qd = G_A^T V_O`` with Baumgarte feedback on the normal
    rows, solved for the minimum-norm qd, plus the sliding fingers' re-centring in the null
    space (docs/local_planner.md, "The velocity field"). The object's pose and twist at t
    follow eqs. (13)-(16).

    Args:
      model: the hand; params: :class:`LocalPlannerParams`; edge: one :class:`Edge` (no batch
      axis); mode (F,) int (0 rolling, 1 sliding); q (J,) float; t () float in [0, dT]; xi
      (3,) or None: the edge's rotation vector (:func:`jaxmanip.kernels.geometry.edge_rotation`),
      computed here when None (:func:`integrate_and_check` computes it once per edge); target
      (F, 2) or None: where the sliding fingers' re-centring moves their contacts on the plates
      (a row of ``params.slip_targets``; None: the plate centres).
    Returns:
      (qd (J,) of q's dtype, :class:`Instant`: the contacts, G_A (6, 3F), J_A (3F, J) and the
      object state at t, which :func:`check_instant` reuses).

    Jitted at its own boundary (inlined when called from jitted code); one instant and one
    mode: :func:`integrate_and_check` vmaps it over instances.
    """
    task, inst = _field_task(model, params, edge, mode, q, t, xi, target)
    return _field_solve(task), inst


class _FieldTask(NamedTuple):
    """What :func:`velocity_field`'s linear algebra reads at one instant (n = 3F rows, J
    joints): A (n, J) the active rows of J_A; mask (n,) 1.0 on them; b (n,) their right-hand
    side (``G_A^T V_O`` with the Baumgarte feedback; rows of inactive contacts as they are);
    J_uv (2F, J) and s2 (2F,) 1.0 on the sliding fingers' rows; uv_rate (2F,) the re-centring's
    wanted rate of uv less its feed-forward, ``-k(t) (uv - target) - duv_dt``; damping ()."""

    A: jnp.ndarray
    mask: jnp.ndarray
    b: jnp.ndarray
    J_uv: jnp.ndarray
    s2: jnp.ndarray
    uv_rate: jnp.ndarray
    damping: jnp.ndarray


def _field_task(model, params, edge: Edge, mode, q, t, xi, target) -> tuple[_FieldTask, Instant]:
    """:func:`velocity_field`'s kinematics at one instant: (:class:`_FieldTask`,
    :class:`Instant`)."""
    X = edge_trajectory(edge.p_A, edge.R_A, edge.p_B, edge.R_B, t, edge.dT, xi)
    cs = contact_state(model, params.shape, q, X.pos, X.rot)
    G = grasp_map(cs.point, cs.frame, X.pos)
    J = hand_jacobian(model, cs)
    dt = q.dtype
    F = G.shape[1] // 3
    mask = row_mask(mode).astype(dt)
    V = jnp.concatenate([X.vel, X.omega])
    normal_rows = jnp.tile(jnp.array([0.0, 0.0, 1.0], dt), F)
    _, d_s, _ = smoothstep(t / edge.dT)
    profile = d_s / 1.5  # the trajectory's speed profile, peak 1 at mid-edge, 0 at the ends
    # Baumgarte feedback on the normal rows keeps the contacts at the position level; scaled by
    # the speed profile so the hand is at rest at both ends of the edge, as the object is
    b = G.T @ V + params.baumgarte * profile * normal_rows * jnp.repeat(cs.gap, 3)
    # secondary task, sliding fingers only: move the contact on the plate toward its centre
    # (or its slip target), d(uv)/dt = -k(t) (uv - target), with the exact plate-coordinate
    # kinematics (the contact also moves across the plate as the object turns relative to it:
    # feed that forward); (2F, J) and (2F,), in closed form from the kinematics at hand
    sliding = (jnp.asarray(mode) == SLIDING).astype(dt)
    s2 = jnp.repeat(sliding, 2)
    J_uv, duv_dt = plate_coordinate_rates(model, params.shape, cs, X.pos, X.rot, X.vel, X.omega)
    gain = params.recentre_gain * profile
    uv = cs.uv if target is None else cs.uv - target
    task = _FieldTask(
        A=J * mask[:, None], mask=mask, b=b, J_uv=J_uv, s2=s2,
        uv_rate=-gain * uv.reshape(-1) - duv_dt, damping=params.recentre_damping,
    )  # fmt: skip
    return task, Instant(cs=cs, G=G, J=J, X=X)


def _field_solve(task: _FieldTask) -> jnp.ndarray:
    """qd (J,) of one instant from its :class:`_FieldTask`: :func:`_field_solve_batch` of a
    batch of one (a single instant's field is the one REACHABLE integrates)."""
    return _field_solve_batch(jax.tree.map(lambda a: jnp.asarray(a)[None], task))[0]


def _field_solve_batch(task: _FieldTask) -> jnp.ndarray:
    """qd (B, J) of B instants, every field of ``task`` with a leading batch axis B: the
    minimum-norm solution of the active rows, ``qd0 = A^T K^-1 (mask b)`` with
    ``K = A A^T + diag(1 - mask)`` (+ 1e-12 I), plus the re-centring in the null space
    ``P = I - A^T K^-1 A``: ``qd = qd0 + JN^T (JN JN^T + damping I)^-1 s2 (uv_rate - J_uv qd0)``,
    ``JN = diag(s2) J_uv P``.

    In the batch-minor layout (:mod:`jaxmanip.kernels.batch_minor`; docs/local_planner.md,
    "The velocity field")."""
    A = bm.minor(task.A)  # (n, J, B)
    mask = bm.minor(task.mask)  # (n, B)
    n, nq = A.shape[:2]
    dt = A.dtype
    eye_n = jnp.eye(n, dtype=dt)[:, :, None]
    K = bm.matmul(A, bm.transpose(A)) + eye_n * (1.0 - mask)[None] + 1e-12 * eye_n
    rhs = jnp.concatenate([(mask * bm.minor(task.b))[:, None], A], axis=1)  # (n, 1 + J, B)
    AtKinv_bA = bm.matmul(bm.transpose(A), bm.spd_solve(K, rhs))  # (J, 1 + J, B)
    qd0 = AtKinv_bA[:, 0]
    P = jnp.eye(nq, dtype=dt)[:, :, None] - AtKinv_bA[:, 1:]
    J_uv, s2 = bm.minor(task.J_uv), bm.minor(task.s2)  # (2F, J, B), (2F, B)
    b2 = s2 * (bm.minor(task.uv_rate) - bm.matvec(J_uv, qd0))
    JN = bm.matmul(J_uv * s2[:, None], P)  # (2F, J, B)
    m = JN.shape[0]
    K2 = bm.matmul(JN, bm.transpose(JN)) + jnp.eye(m, dtype=dt)[:, :, None] * task.damping
    x = bm.spd_solve(K2, b2[:, None])[:, 0]  # (2F, B)
    return bm.major(qd0 + bm.matvec(bm.transpose(JN), x))


def velocity_field_batch(
    model: HandModel, params: LocalPlannerParams, edge: Edge, mode, q, t, xi, target=None
) -> tuple[jnp.ndarray, Instant]:
    """:func:`velocity_field` of a batch: edge, mode (B, F), q (B, J), t (B,), xi (B, 3) and
    target (B, F, 2) or None with a leading batch axis B -> (qd (B, J), :class:`Instant` (B,
    ...)). The kinematics vmapped, the linear algebra batch-minor (:func:`_field_solve_batch`,
    which ``velocity_field`` runs on a batch of one): lane by lane ``velocity_field``'s
    operations. Traceable, not jitted here (REACHABLE's integration calls it)."""
    task, inst = jax.vmap(  # a target of None has no leaves: vmap passes it through
        lambda e, m, q, t, xi, y: _field_task(model, params, e, m, q, t, xi, y)
    )(edge, mode, q, t, xi, target)
    return _field_solve_batch(task), inst


@jax.jit
def joint_velocity(model: HandModel, params: LocalPlannerParams, edge: Edge, mode, q, t):
    """qd (J,) at time t () of one edge, one mode (F,): :func:`velocity_field` without its
    kinematics (eqs. 3-5 with Baumgarte and re-centring). Jitted at its own boundary."""
    return velocity_field(model, params, edge, mode, q, t)[0]


@functools.partial(jax.jit, static_argnames="plates")
def geometric_checks(
    model: HandModel,
    params: LocalPlannerParams,
    mode,
    q,
    inst: Instant,
    plates: bool = True,
    live=None,
    judged=None,
) -> GeometricChecks:
    """The checks of a step that need no forces, in :class:`Reason` order, for any leading
    batch shape ``...`` (``()`` for one step).

    Rank: G_A of rank 6 and J_A of full row rank (eqs. 8, 9, bounds of the singular values
    above ``rank_tol``); every judged contact inside its plate (less ``plate_margin``) and
    touching (|gap| <= ``gap_tol``); q within the URDF limits; link points clear of the
    object and points of different fingers apart, and, with ``plates``, the plates of every
    two fingers (``clearance``; :func:`jaxmanip.kernels.collision.plates_clear`).

    Args:
      model, params; mode (..., F) int; q (..., J); inst: :class:`Instant` with leading axes
      ``...`` (:func:`velocity_field`); plates (static): include the plate-to-plate check;
      live (...,) bool or None: the steps whose plate check is read (the others pass it
      unchecked); judged (..., F) bool or None: the contacts whose plate and touch checks
      count (None: all; a lifted finger's contact counts at its touchdown only).
    Returns:
      :class:`GeometricChecks`, (...,) bool each.

    The rank margins and clearances run in the batch-minor layout on the steps flattened to
    one axis (a single step: a batch of one; docs/local_planner.md, "One body per check").
    Jitted at its own boundary (inlined when called from jitted code).
    """
    batch = jnp.shape(q)[:-1]
    flat = lambda a: jnp.reshape(a, (-1, *jnp.shape(a)[len(batch) :]))  # noqa: E731
    mode, q, inst = flat(jnp.asarray(mode)), flat(q), jax.tree.map(flat, inst)
    live = None if live is None else flat(live)
    judged = None if judged is None else flat(judged)
    dt = q.dtype
    cs, X = inst.cs, inst.X
    sigma_G, sigma_J = rank_margins_batch(inst.G, inst.J, jax.vmap(row_mask)(mode))
    rank_ok = (sigma_G > params.rank_tol) & (sigma_J > params.rank_tol)
    inside = jnp.abs(cs.uv) <= plate_half_size(model, params.plate_margin, dt)
    near = jnp.abs(cs.gap) <= params.gap_tol
    if judged is not None:
        inside, near = inside | ~judged[..., None], near | ~judged
    on_plate = jnp.all(inside, axis=(-2, -1))
    lower, upper = jnp.asarray(model.lower, dt), jnp.asarray(model.upper, dt)
    in_limits = jnp.all((q >= lower) & (q <= upper), axis=-1)
    touching = jnp.all(near, axis=-1)
    clear = _clearance_batch(params, cs.link_R, cs.link_p, X.pos, X.rot)
    if plates:
        clear = clear & plates_clear(model, params.clearance, cs.link_R, cs.link_p, live)
    checks = GeometricChecks(rank_ok, on_plate, in_limits, touching, clear)
    return GeometricChecks(*(c.reshape(batch) for c in checks))


def _clearance_batch(params: LocalPlannerParams, link_R, link_p, pos, rot):
    """:func:`geometric_checks`' clearance (link points off the object, points of different
    fingers apart) of B steps, batch-minor: link_R (B, J, 3, 3), link_p (B, J, 3), the object's
    pos (B, 3) and rot (B, 3, 3) -> (B,) bool."""
    links = np.asarray(params.body_link)
    R = bm.minor(link_R)[links]  # (P, 3, 3, B)
    pts = bm.minor(link_p)[links] + jnp.sum(R * params.body_points[:, None, :, None], 2)
    obj = np.asarray(params.object_points)
    d = pts[obj] - bm.minor(pos)[None]  # (O, 3, B) in {U}
    local = jnp.sum(bm.minor(rot)[None] * d[:, :, None], axis=1)  # R^T d, (O, 3, B)
    if params.shape.is_ellipsoid:
        lvl = jnp.sqrt(jnp.sum(jnp.square(local / params.radii[None, :, None]), axis=1))
    else:
        lvl = shapes.level(params.shape, jnp.moveaxis(local, 1, -1))  # (O, B)
    lvl = lvl - params.object_reach[:, None] / jnp.max(params.radii)  # a ball's near side
    clear_obj = jnp.all(lvl >= 1.0 + params.clearance / jnp.max(params.radii), axis=0)
    pairs = np.asarray(params.finger_pairs).reshape(-1, 2)
    diff = pts[pairs[:, 0]] - pts[pairs[:, 1]]  # (K, 3, B)
    dist = jnp.sqrt(jnp.sum(diff * diff, axis=1)) - params.pair_reach[:, None]
    return clear_obj & jnp.all(dist >= params.clearance, axis=0)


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
) -> StepVerdict:
    """Every check of one step, one mode: INVERSE_PROBLEM of Fig. 5 at one instant.

    Finite state, the :func:`geometric_checks` (eqs. 8, 9 and the contact and clearance
    checks), a force distribution in the friction cones (sliding contacts on their rays) that
    balances the object (eqs. 6, 7, 10) with the hand's dynamics (eq. 11), and the torque
    limits; the first failing check is the reason.

    Args:
      model, params; mode (F,) int; q, qd, qdd (J,); inst: :class:`Instant` at (q, t) from
      :func:`velocity_field`; active () bool: run the force solve (it runs only where
      ``active`` and the geometric checks pass: its verdict matters nowhere else);
      geometric: the :class:`GeometricChecks` (or its 5 fields in order) at this instant, when
      the caller has them.
    Returns:
      :class:`StepVerdict` (reason () int32 :class:`Reason`, L () the cost integrand of eq.
      (20), tau (J,), contact point (F, 3), contact normal (F, 3) into the object,
      finger-on-object force (F, 3) in {U}), floats in q's dtype.

    Jitted at its own boundary (inlined when called from jitted code). The chunk loop runs its
    parts batched: :func:`force_problem`, the solve, :func:`step_verdict`.
    """
    if geometric is None:
        geometric = geometric_checks(model, params, mode, q, inst)
    geometric = GeometricChecks(*geometric)
    problem, needed = force_problem(model, params, mode, q, qd, qdd, inst, active, geometric)
    sol = friction.solve_forces(*problem, params.solver, active=needed)
    return step_verdict(model, params, q, qd, qdd, inst, geometric, sol)


def force_problem(
    model: HandModel, params: LocalPlannerParams, mode, q, qd, qdd, inst, active, geometric
) -> tuple[ForceProblem, jnp.ndarray]:
    """The force-distribution problem of one step (eqs. 6, 7, 10, 11), a :class:`ForceProblem`,
    and whether its solve is needed, () bool: ``active`` and every check of ``geometric`` (a
    :class:`GeometricChecks`) passed. Pure; for jitted callers."""
    cs, G, J, X = inst.cs, inst.G, inst.J, inst.X
    F = cs.point.shape[0]
    needed = jnp.asarray(active, bool) & geometric.passed()
    V = jnp.concatenate([X.vel, X.omega])
    v_rel = (G.T @ V - J @ qd).reshape(F, 3)
    sliding = jnp.asarray(mode) == SLIDING
    w = dynamics.object_wrench(
        params.mass, params.inertia, X.rot, X.acc, X.omega, X.alpha, params.gravity
    )
    tau0 = dynamics.inverse_dynamics(model, q, qd, qdd, params.gravity)
    # a sliding contact's rows: only z is constrained, so its tangential force follows eq. (7)
    return ForceProblem(G, w, J, tau0, params.W, sliding, v_rel[:, :2]), needed


def step_verdict(
    model: HandModel, params: LocalPlannerParams, q, qd, qdd, inst, geometric, sol
) -> StepVerdict:
    """:func:`check_instant`'s answer, a :class:`StepVerdict`, from the step's
    :class:`GeometricChecks` and its :class:`jaxmanip.kernels.friction.ForceSolution` ``sol``: the
    first failing check in :class:`Reason` order. Pure; for jitted callers."""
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
    return StepVerdict(reason, sol.cost, sol.tau, cs.point, cs.frame[:, :, 2], f_world)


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

    Rows of the window outside the edge (samples < 0 or >= T) are zeroed first, and each
    sample reads only its stencil's five: a non-finite value elsewhere cannot reach it
    (docs/local_planner.md, "Integration and accelerations").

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
