"""Contact kinematics: contact frames, G_A and J_A per mode (eqs. 1-5), modes by rule (19), ranks.

A flat plate on a smooth convex object: the contact point is the ellipsoid point whose outward
normal is opposite to the plate's face normal (docs/design.md, "Contact kinematics"). Contact
frame i: z_i is the plate's face normal, pointing INTO the object (the direction the finger
pushes); x_i, y_i are the plate's own x and y axes (tangent). All vectors are in the palm frame
{U}.

Velocities: V_O = (v, omega) (6,), the object's mass-centre velocity and angular velocity in {U}.
Relative velocity at contact i, in the contact frame: v_i = G_i^T V_O - J_i q_dot (eq. 1), the
object's material point minus the finger's. A mode is an (F,) int array, 0 rolling, 1 sliding
(2 lifted: a regrasp edge only).
Kernels take the full (3F)-row G and J and a row mask; the active rows of a mode are the
x, y, z rows of a rolling contact and the z row of a sliding one (eqs. 3-5).

:func:`contact_state`, :func:`grasp_map` and :func:`hand_jacobian` are jitted at their boundary
(inlined when called from jitted code); :func:`admissible_modes` and :func:`mode_name` are
host-side; the rest are pure helpers for jitted callers.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

from . import batch_minor, ellipsoid, fingertip
from ._pytree import pytree_dataclass
from .hand import HandModel, forward_kinematics, joint_axes_world, plate_boxes, plate_frames
from .shape import ObjectShape, as_shape

ROLLING, SLIDING = 0, 1
# a lifted (free) finger: off the object during a regrasp edge (finger gaiting; docs/design.md,
# "Lifted fingers"); never in the admissible modes of eq. (19), whose fingers all touch
LIFTED = 2
MODE_LETTERS = {ROLLING: "R", SLIDING: "S", LIFTED: "F"}


@pytree_dataclass
class ContactState:
    """Contacts at one instant, F fingers, {U} components.

    Attributes (shape):
      point  (F, 3)     contact point on the object's surface (a round tip whose centre is
                        inside the object: an approximate point, its gap below -r)
      frame  (F, 3, 3)  columns x_i, y_i, z_i; z_i into the object
      gap    (F,)       signed plate-to-object distance (0 touching, < 0 penetrating)
      uv     (F, 2)     contact point in the plate face, from the face centre along x_i, y_i
      link_R (J, 3, 3)  link frames of the hand at this q (for Jacobians and clearance)
      link_p (J, 3)
    """

    point: jnp.ndarray
    frame: jnp.ndarray
    gap: jnp.ndarray
    uv: jnp.ndarray
    link_R: jnp.ndarray
    link_p: jnp.ndarray


@jax.jit
def contact_state(model: HandModel, obj, q, x_O, R_O) -> ContactState:
    """Contacts of every fingertip with the object posed at (x_O (3,), R_O (3,3)); q (J,).

    obj: the object's :class:`jaxmanip.kernels.shape.ObjectShape`, or an ellipsoid's semi-axes
    (3,) (plates touch ellipsoids only: docs/design.md, "Objects beyond ellipsoids"). A plate
    touches the object at the ellipsoid point
    whose outward normal is opposite the plate's face normal (docs/design.md, "Contact
    kinematics"); a round tip at the surface point nearest its centre
    (:func:`jaxmanip.kernels.fingertip.sphere_contacts`; docs/design.md, "Round fingertips").
    Either gives the contact frames of eqs. 1-3: a :class:`ContactState` with the F contact
    points and frames (z into the object), the tip-to-surface gaps, the points in plate (or cap)
    coordinates and the link frames of the forward kinematics.

    Jitted at its own boundary (inlined when called from jitted code).
    """
    R, p = forward_kinematics(model, q)
    obj = as_shape(obj, q.dtype)
    parts = []
    if not all(model.round_tips):
        parts.append(_plate_contacts(model, _radii_of_ellipsoid(obj), x_O, R_O, R, p))
    if any(model.round_tips):
        R_tip, centre = plate_boxes(model, R, p)
        r = jnp.asarray(model.tip_radius, q.dtype)
        parts.append(fingertip.sphere_contacts(obj, x_O, R_O, centre, R_tip, r))
    point, frame, gap, uv = _by_tip(model, parts, 1)
    return ContactState(point=point, frame=frame, gap=gap, uv=uv, link_R=R, link_p=p)


def _radii_of_ellipsoid(obj: ObjectShape):
    """The semi-axes of an ellipsoid; ValueError (at trace time) for another shape: a plate
    on a superellipsoid's flat face has no unique contact point (config.check_against_model)."""
    if not obj.is_ellipsoid:
        raise ValueError(f"plates touch ellipsoids only, not exponent {obj.exponent:g}")
    return obj.radii


def _by_tip(model: HandModel, parts: list, rows: int) -> tuple:
    """The one tuple of arrays in ``parts``, or for a hand with both kinds of tips (``parts`` =
    [plates', round tips']) each finger's from its kind, its ``rows`` leading rows per finger."""
    if len(parts) == 1:
        return parts[0]
    sph = np.repeat(np.asarray(model.round_tips), rows)
    return tuple(
        jnp.where(sph.reshape((-1,) + (1,) * (a.ndim - 1)), b, a)
        for a, b in zip(*parts, strict=True)
    )


def _plate_contacts(model: HandModel, radii, x_O, R_O, R, p):
    """(point, frame, gap, uv) of every finger taken as a plate, at link frames (R, p)."""
    frame, face = plate_frames(model, R, p)
    n = frame[:, :, 2]
    point = _contact_points(radii, x_O, R_O, n)
    gap = ellipsoid.distance_to_plane(radii, x_O, R_O, face, n)  # all fingers at once
    d = point - face
    uv = jnp.stack([jnp.sum(d * frame[:, :, 0], -1), jnp.sum(d * frame[:, :, 1], -1)], -1)
    return point, frame, gap, uv


def _contact_points(radii, x_O, R_O, normals):
    """Object contact points (F, 3) for plate normals (F, 3), all fingers at once."""
    return ellipsoid.contact_point_world(radii, x_O, R_O, normals)


@jax.jit
def grasp_map(point: jnp.ndarray, frame: jnp.ndarray, x_O: jnp.ndarray) -> jnp.ndarray:
    """G (6, 3F): wrench on the object about its mass centre of unit contact-frame forces.

    Column 3i+k is [e; (c_i - x_O) x e] with e = frame[i][:, k]; G^T V_O is then the object's
    material-point velocity at each contact in the contact frames (eqs. 1, 10).

    Jitted at its own boundary (inlined when called from jitted code).
    """
    r = point - x_O  # (F, 3)
    e = jnp.swapaxes(frame, 1, 2)  # (F, 3 axes, 3 comps)
    m = jnp.cross(r[:, None, :], e)  # (F, 3, 3)
    F = point.shape[0]
    return jnp.concatenate([e.reshape(3 * F, 3), m.reshape(3 * F, 3)], axis=1).T


@jax.jit
def hand_jacobian(model: HandModel, cs: ContactState) -> jnp.ndarray:
    """J (3F, J): finger material-point velocity at each contact, in the contact frames (eq. 1).

    Jitted at its own boundary (inlined when called from jitted code).
    """
    leaf = np.asarray(model.leaf)
    a = joint_axes_world(model, cs.link_R)  # (J, 3)
    cols = jnp.cross(a[None], cs.point[:, None, :] - cs.link_p[None])  # (F, J, 3)
    moves = jnp.asarray(model.ancestors()[leaf])[:, :, None]  # (F, J, 1): joint j moves leaf f
    cols = jnp.where(moves, cols, jnp.zeros_like(cols))
    # rows of finger f: its contact frame's axes (columns of frame[f]) dotted with each column
    return jnp.einsum("fak,fja->fkj", cs.frame, cols).reshape(3 * leaf.size, -1)


def plate_coordinate_rates(model: HandModel, obj, cs: ContactState, x_O, R_O, vel, omega):
    """The rates of the contacts' plate (or cap) coordinates ``uv`` (eqs. 1-3): ``d uv / dt =
    J_uv qd + duv_dt`` with the object moving at (vel (3,), omega (3,), {U}) through (x_O (3,),
    R_O (3, 3)).

    Returns ``J_uv`` (2F, J) (rows u_1, v_1, u_2, ...) and ``duv_dt`` (2F,) (at fixed q), in
    closed form from the kinematics ``cs`` already holds (no second forward kinematics, no
    autodiff; the derivations: docs/kernels.md, "Plate-coordinate rates" and "The round tip's
    contact"); equal to ``jax.jacfwd`` / ``jax.jvp`` of ``contact_state(...).uv``.

    obj: as :func:`contact_state`'s; cs: :func:`contact_state` at (q, x_O, R_O). Pure; for
    jitted callers (the velocity field's re-centring of sliding contacts).
    """
    obj = as_shape(obj, cs.point.dtype)
    parts = []
    if not all(model.round_tips):
        parts.append(_plate_rates(model, _radii_of_ellipsoid(obj), cs, x_O, R_O, vel, omega))
    if any(model.round_tips):
        parts.append(_cap_rates(model, obj, cs, x_O, R_O, vel, omega))
    return _by_tip(model, parts, 2)


def _cap_rates(model: HandModel, obj: ObjectShape, cs: ContactState, x_O, R_O, vel, omega):
    """:func:`plate_coordinate_rates` of every finger taken as a round tip: one motion per joint
    (the tips its column moves) and one of the object, through
    :func:`jaxmanip.kernels.fingertip.cap_coordinate_rates`."""
    dt = cs.point.dtype
    R_tip, centre = plate_boxes(model, cs.link_R, cs.link_p)
    a = joint_axes_world(model, cs.link_R)  # (J, 3)
    moves = jnp.asarray(model.ancestors()[np.asarray(model.leaf)])[:, :, None]  # (F, J, 1)
    zero = jnp.zeros((model.n_fingers, 1, 3), dt)
    dc = jnp.where(moves, jnp.cross(a[None], centre[:, None, :] - cs.link_p[None]), 0.0)
    w = jnp.where(moves, a[None], 0.0)
    Jn = model.n_joints
    vel_k = jnp.concatenate([jnp.zeros((Jn, 3), dt), vel[None]])
    omega_k = jnp.concatenate([jnp.zeros((Jn, 3), dt), omega[None]])
    rates = fingertip.cap_coordinate_rates(
        obj,
        x_O,
        R_O,
        centre,
        R_tip,
        jnp.asarray(model.tip_radius, dt),
        cs.point,
        cs.frame[:, :, 2],
        jnp.concatenate([dc, zero], 1),
        jnp.concatenate([w, zero], 1),
        vel_k,
        omega_k,
    )  # (F, J + 1, 2)
    J_uv = jnp.swapaxes(rates[:, :Jn], 1, 2).reshape(2 * model.n_fingers, Jn)
    return J_uv, rates[:, Jn].reshape(-1)


def _plate_rates(model: HandModel, radii, cs: ContactState, x_O, R_O, vel, omega):
    """:func:`plate_coordinate_rates` of every finger taken as a plate."""
    dt = cs.point.dtype
    A2 = jnp.square(jnp.asarray(radii, dt))
    axes = joint_axes_world(model, cs.link_R)  # (J, 3)
    _, face = plate_frames(model, cs.link_R, cs.link_p)
    anc = model.ancestors()  # (J, J) static: anc[l, j], joint j moves link l
    leaf = np.asarray(model.leaf)
    F = leaf.size
    # all fingers at once (F leading): plate axes x, y, n, contact c, face centre f
    x, y, n = cs.frame[:, :, 0], cs.frame[:, :, 1], cs.frame[:, :, 2]  # (F, 3)
    c = cs.point
    m = -jnp.einsum("ba,fb->fa", R_O, n)  # -R_O^T n
    a2m = A2 * m
    sigma = jnp.sqrt(jnp.sum(m * a2m, -1))[:, None, None]  # (F, 1, 1)
    Ds = (jnp.diag(A2) - a2m[:, :, None] * a2m[:, None, :] / sigma**2) / sigma  # (F, 3, 3)
    M = jnp.einsum("ab,fbc,dc->fad", R_O, Ds, R_O)  # R_O Ds R_O^T
    moves = jnp.asarray(anc[leaf])[:, :, None]  # (F, J, 1)
    a = jnp.where(moves, axes[None], jnp.zeros_like(axes[None]))  # (F, J, 3)
    dc = -jnp.einsum("fjb,fab->fja", jnp.cross(a, n[:, None, :]), M)  # -M (a_j x n)
    df = jnp.cross(a, face[:, None, :] - cs.link_p[None])  # (F, J, 3)
    d = c - face  # (F, 3)
    ddx = jnp.einsum("fjk,fk->fj", jnp.cross(a, x[:, None, :]), d)  # d . dx/dq_j
    ddy = jnp.einsum("fjk,fk->fj", jnp.cross(a, y[:, None, :]), d)
    du = jnp.einsum("fjk,fk->fj", dc - df, x) + ddx  # (F, J)
    dv = jnp.einsum("fjk,fk->fj", dc - df, y) + ddy
    dc_dt = vel + jnp.cross(omega, c - x_O) + jnp.einsum("fab,fb->fa", M, jnp.cross(omega, n))
    rates = jnp.stack([jnp.sum(dc_dt * x, -1), jnp.sum(dc_dt * y, -1)], -1)  # (F, 2)
    return jnp.stack([du, dv], 1).reshape(2 * F, -1), rates.reshape(2 * F)


def admissible_modes(n_fingers: int, n_theta: int) -> np.ndarray:
    """All mode combinations with 6 <= 3 n_R + n_S <= n_theta (eq. 19), (N, F) int, host-side.

    Order: by the binary number with finger 1 most significant (R = 0, S = 1), which for the
    paper's hand gives Table I's order RRR, RRS, RSR, SRR.
    """
    modes = []
    for combo in itertools.product((ROLLING, SLIDING), repeat=n_fingers):
        n_s = sum(combo)
        n_r = n_fingers - n_s
        if 6 <= 3 * n_r + n_s <= n_theta:
            modes.append(combo)
    return np.array(modes, dtype=np.int32).reshape(-1, n_fingers)


def mode_name(mode) -> str:
    """(F,) mode -> e.g. 'RSR', or 'RRFR' with a lifted finger (code 2, :data:`LIFTED`).

    Host-side (numpy and Python; not traceable).
    """
    return "".join(MODE_LETTERS.get(int(m), "?") for m in np.asarray(mode))


def mode_from_name(name: str) -> np.ndarray:
    """'RSR' / 'RRFR' -> (F,) int32 mode (R 0, S 1, F 2); ValueError for another letter."""
    codes = {v: k for k, v in MODE_LETTERS.items()}
    bad = sorted(set(name.upper()) - set(codes))
    if bad:
        raise ValueError(f"mode name {name!r}: letters {bad} are not R, S or F")
    return np.array([codes[ch] for ch in name.upper()], dtype=np.int32)


def row_mask(mode: jnp.ndarray) -> jnp.ndarray:
    """(F,) mode -> (3F,) bool: active rows of G_A^T and J_A (x, y only for rolling contacts)."""
    rolling = mode == ROLLING
    return jnp.stack([rolling, rolling, jnp.ones_like(rolling)], axis=-1).reshape(-1)


def rank_margins(G: jnp.ndarray, J: jnp.ndarray, mask: jnp.ndarray):
    """Lower bounds on the smallest relevant singular values for eqs. (8) and (9).

    Returns (sigma_G, sigma_J): the 6th singular value of G_A (6, m) (rank 6: kinematically
    determinate) and the m-th of J_A (m, n_theta) (full row rank: manipulable), m = active rows,
    each as ``sqrt(lambda_min)`` of the Gram matrix bounded from below within ~4 %
    (:func:`jaxmanip.kernels.batch_minor.lambda_min_lower`; docs/kernels.md, "Eigenvalue
    bounds"); 0 when rank-deficient. The inactive rows of J_A get a unit diagonal in its Gram
    matrix, scaled above the active block so they never decide. :func:`rank_margins_batch` of
    a batch of one: the operations REACHABLE runs for a step (equal to rounding).
    """
    sigma_G, sigma_J = rank_margins_batch(G[None], J[None], mask[None])
    return sigma_G[0], sigma_J[0]


def rank_margins_batch(G: jnp.ndarray, J: jnp.ndarray, mask: jnp.ndarray):
    """:func:`rank_margins` of a batch: G (B, 6, m), J (B, m, n_theta), mask (B, m) bool ->
    (sigma_G (B,), sigma_J (B,)).

    Computed in the batch-minor layout (:mod:`jaxmanip.kernels.batch_minor`: the Gram
    matrices, their inverses and squarings one vector loop over the batch per entry;
    docs/kernels.md, "Batch-minor layout")."""
    maskf = batch_minor.minor(mask.astype(G.dtype))  # (m, B)
    Gm = batch_minor.minor(G) * maskf[None]  # (6, m, B)
    sigma_G = jnp.sqrt(
        batch_minor.lambda_min_lower(batch_minor.matmul(Gm, batch_minor.transpose(Gm)))
    )
    Jm = batch_minor.minor(J) * maskf[:, None]  # (m, n_theta, B)
    K = batch_minor.matmul(Jm, batch_minor.transpose(Jm))  # (m, m, B)
    m = K.shape[0]
    big = 1.0 + sum(K[i, i] for i in range(m))
    eye = jnp.eye(m, dtype=K.dtype)[:, :, None]
    sigma_J = jnp.sqrt(batch_minor.lambda_min_lower(K + eye * ((1.0 - maskf) * big)[None]))
    return sigma_G, sigma_J


def relative_velocity(
    G: jnp.ndarray, J: jnp.ndarray, V_O: jnp.ndarray, qd: jnp.ndarray
) -> jnp.ndarray:
    """(3F,) v = G^T V_O - J q_dot: object minus finger material-point velocity, contact
    frames (eq. 1)."""
    return G.T @ V_O - J @ qd
