"""Hand and object dynamics: M_H, C, g_H of the hand (eq. 11) and the object wrench (eq. 10).

Sign convention (docs/design.md, "Dynamics and forces"), with ``f_i`` the force finger ``i``
exerts on the object:

    M_H(q) qdd + C(q, qd) qd + g_H(q) = tau - sum_i J_i^T f_i            (eq. 11)
    sum_i f_i + m g = m a,   sum_i (c_i - x_O) x f_i = I_w alpha + omega x I_w omega   (eq. 10)

The paper's ``g_H`` lumps gravity and the velocity-product torques together; here they are
kept apart: :func:`gravity_torques` is the gravity part, :func:`coriolis_torques` the
velocity-product part ``C(q, qd) qd``.

Every public kernel is written for one configuration, pure, vmappable, and jitted at its own
boundary (inlined when called from jitted code); the caller does the batching. All vectors are
in the palm frame {U}. The hand model's numpy constants are cast to the dtype of ``q`` (or of
``R`` for the object), so float32 in gives float32 out. Any tree that
:func:`jaxmanip.kernels.hand.load_hand` accepts works.

Newton-Euler written with Jacobians: one forward-kinematics pass, then dense ``(links,
joints)`` contractions with the static ancestor mask ``A[l, j]`` (joint ``j`` moves link ``l``);
docs/kernels.md, "Dynamics by Jacobians".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._pytree import pytree_dataclass
from .hand import HandModel, com_positions, forward_kinematics, joint_axes_world


@pytree_dataclass
class _Frames:
    """Per-link quantities in {U} at one configuration (L = J links)."""

    A: jnp.ndarray  # (L, J) ancestor mask as 0/1 of q's dtype
    p: jnp.ndarray  # (J, 3) joint (= link frame) origins
    a: jnp.ndarray  # (J, 3) unit joint axes
    c: jnp.ndarray  # (L, 3) centres of mass
    m: jnp.ndarray  # (L,) masses
    Iw: jnp.ndarray  # (L, 3, 3) inertia about the com, {U} axes: R I R^T


def _frames(model: HandModel, q: jnp.ndarray) -> _Frames:
    dt = q.dtype
    R, p = forward_kinematics(model, q)
    a = joint_axes_world(model, R)
    c = com_positions(model, R, p)
    I_link = jnp.asarray(model.inertia, dt)
    Iw = jnp.einsum("lab,lbc,ldc->lad", R, I_link, R)
    A = jnp.asarray(model.ancestors(), dt)
    return _Frames(A=A, p=p, a=a, c=c, m=jnp.asarray(model.mass, dt), Iw=Iw)


def _com_jacobians(fr: _Frames) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Linear (at the com) and angular Jacobians of every link, both (L, J, 3).

    ``Jv[l, j] = A[l, j] a_j x (c_l - p_j)``, ``Jw[l, j] = A[l, j] a_j``.
    """
    d = fr.c[:, None, :] - fr.p[None, :, :]  # (L, J, 3)
    Jv = fr.A[:, :, None] * jnp.cross(fr.a[None, :, :], d)
    Jw = fr.A[:, :, None] * fr.a[None, :, :]
    return Jv, Jw


def _project(fr: _Frames, F: jnp.ndarray, N: jnp.ndarray) -> jnp.ndarray:
    """Joint torques ``sum_l Jv_l^T F_l + Jw_l^T N_l`` for link forces F (at the coms) and
    moments N.

    ``tau_j = a_j . sum_l A[l, j] ((c_l - p_j) x F_l + N_l)``, evaluated as two (J, L) @ (L, 3)
    products: ``a_j . [(A^T (c x F + N))_j - p_j x (A^T F)_j]``.
    """
    moment = fr.A.T @ (jnp.cross(fr.c, F) + N) - jnp.cross(fr.p, fr.A.T @ F)  # (J, 3)
    return jnp.einsum("ja,ja->j", fr.a, moment)


def _newton_euler(fr: _Frames, qd, qdd, gravity) -> jnp.ndarray:
    """``M qdd + C qd - sum_l m_l Jv_l^T gravity``: inverse dynamics from precomputed frames.

    With ``s_j = a_j qd_j``: link angular velocity ``w_l = (A s)_l``; the velocity of a point x
    of link l is ``w_l x x - h_l``, ``h = A (s x p)``. Differentiating the Jacobian columns
    (``d a_j / dt = w_j x a_j``) gives the com and angular accelerations

        acc_l   = (A u)_l x c_l - (A (u x p))_l + w_l x cdot_l - (A (s x pdot))_l,
        alpha_l = (A u)_l,           u_j = a_j qdd_j + w_j x s_j,

    and the link wrenches ``F_l = m_l (acc_l - gravity)``, ``N_l = Iw_l alpha_l + w_l x Iw_l w_l``
    are mapped to the joints by :func:`_project`.
    """
    A, p, a = fr.A, fr.p, fr.a
    s = a * qd[:, None]  # (J, 3)
    w = A @ s  # (L, 3) link angular velocities (link index = joint index)
    h = A @ jnp.cross(s, p)
    pdot = jnp.cross(w, p) - h  # (J, 3) joint origins, as points of their own link
    cdot = jnp.cross(w, fr.c) - h  # (L, 3) coms
    u = a * qdd[:, None] + jnp.cross(w, s)  # (J, 3)
    alpha = A @ u
    acc = jnp.cross(alpha, fr.c) - A @ jnp.cross(u, p) + jnp.cross(w, cdot) - A @ jnp.cross(s, pdot)
    F = fr.m[:, None] * (acc - gravity[None, :])
    Iw_w = jnp.einsum("lab,lb->la", fr.Iw, w)
    N = jnp.einsum("lab,lb->la", fr.Iw, alpha) + jnp.cross(w, Iw_w)
    return _project(fr, F, N)


# ----------------------------------------------------------------------------- hand (eq. 11)


@jax.jit
def mass_matrix(model: HandModel, q: jnp.ndarray) -> jnp.ndarray:
    """Joint-space inertia matrix M_H(q) of eq. 11: q (J,) -> (J, J), symmetric positive definite.

    ``M_H = sum_l m_l Jv_l^T Jv_l + Jw_l^T (R_l I_l R_l^T) Jw_l`` over the links ``l``, with
    ``Jv_l`` (3, J) the linear Jacobian of link l's centre of mass and ``Jw_l`` (3, J) its
    angular Jacobian, both in {U}.

    Jitted at its own boundary (inlined when called from jitted code).
    """
    fr = _frames(model, q)
    Jv, Jw = _com_jacobians(fr)
    M = jnp.einsum("l,lja,lka->jk", fr.m, Jv, Jv) + jnp.einsum("lja,lab,lkb->jk", Jw, fr.Iw, Jw)
    return 0.5 * (M + M.T)


@jax.jit
def gravity_torques(model: HandModel, q: jnp.ndarray, gravity) -> jnp.ndarray:
    """Gravity torques g_H(q) of eq. 11: q (J,), gravity (3,) in {U} -> (J,).

    ``g_H = -sum_l m_l Jv_l^T gravity``, the torques that hold the hand still against gravity
    (e.g. ``gravity = (0, 0, -9.81)``), so that ``M qdd + C qd + g_H = tau - sum_i J_i^T f_i``.

    Jitted at its own boundary (inlined when called from jitted code).
    """
    fr = _frames(model, q)
    g = jnp.asarray(gravity, q.dtype)
    F = -fr.m[:, None] * g[None, :]
    return _project(fr, F, jnp.zeros_like(F))


@jax.jit
def coriolis_torques(model: HandModel, q: jnp.ndarray, qd: jnp.ndarray) -> jnp.ndarray:
    """Velocity-product torques C(q, qd) qd of eq. 11 (Coriolis and centrifugal): (J,), (J,)
    -> (J,).

    Computed directly by Newton-Euler with zero acceleration and gravity (no autodiff); equals
    ``coriolis_matrix(model, q, qd) @ qd`` and ``Mdot qd - 0.5 d/dq (qd^T M qd)``.

    Jitted at its own boundary (inlined when called from jitted code).
    """
    fr = _frames(model, q)
    zero3 = jnp.zeros((3,), q.dtype)
    return _newton_euler(fr, qd, jnp.zeros_like(qd), zero3)


@jax.jit
def coriolis_matrix(model: HandModel, q: jnp.ndarray, qd: jnp.ndarray) -> jnp.ndarray:
    """Coriolis matrix C(q, qd) of eq. 11 from the Christoffel symbols of M_H: (J,), (J,) -> (J, J).

    ``C_ij = sum_k 0.5 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k``. With this choice
    ``Mdot - 2 C`` is skew-symmetric. dM/dq by forward-mode autodiff of :func:`mass_matrix`
    (J extra evaluations of M); use :func:`coriolis_torques` when only ``C qd`` is needed.

    Jitted at its own boundary (inlined when called from jitted code).
    """
    dM = jax.jacfwd(lambda x: mass_matrix(model, x))(q)  # (J, J, J): dM[i, j, k] = dM_ij/dq_k
    t1 = dM @ qd  # Mdot_ij
    t2 = jnp.einsum("ikj,k->ij", dM, qd)
    t3 = jnp.einsum("jki,k->ij", dM, qd)
    return 0.5 * (t1 + t2 - t3)


@jax.jit
def inverse_dynamics(model: HandModel, q, qd, qdd, gravity) -> jnp.ndarray:
    """Free-hand inverse dynamics ``M_H qdd + C qd + g_H`` (eq. 11 with no contact): (J,) each
    -> (J,).

    ``gravity`` (3,) in {U}. One forward-kinematics pass and one Newton-Euler pass.

    Jitted at its own boundary (inlined when called from jitted code).
    """
    fr = _frames(model, q)
    return _newton_euler(fr, qd, qdd, jnp.asarray(gravity, q.dtype))


@jax.jit
def joint_torques(model: HandModel, q, qd, qdd, gravity, Jc, f) -> jnp.ndarray:
    """Actuator torques tau of eq. 11 solved for tau: ``M qdd + C qd + g_H + Jc^T f`` -> (J,).

    Jc (n, J): the contact Jacobian rows (e.g. the stacked ``J_i`` of the contacts in their
    contact frames, or only the rows the mode constrains); f (n,): the matching components of
    the forces the fingers exert on the object, in the same frames. qd, qdd, Jc and f are state
    and must have q's dtype; gravity is cast to it.

    Jitted at its own boundary (inlined when called from jitted code).
    """
    return inverse_dynamics(model, q, qd, qdd, gravity) + jnp.asarray(Jc).T @ f


# ----------------------------------------------------------------------------- object (eq. 10)


@jax.jit
def object_wrench(mass, inertia_body, R, acc, omega, alpha, gravity) -> jnp.ndarray:
    """The wrench (6,) the contact forces must supply to the object (eq. 10), {U} components.

    Args:
      mass: scalar [kg]; inertia_body (3, 3): inertia about the mass centre, object axes;
      R (3, 3): object rotation (object -> palm frame); acc (3,): mass-centre acceleration;
      omega, alpha (3,): angular velocity and acceleration in {U}; gravity (3,) in {U}.
    Returns:
      ``[m (acc - gravity); I_w alpha + omega x I_w omega]``, I_w = R I_body R^T: the total
      contact force and the total contact moment about the mass centre, i.e. ``M_O Vdot_O - g_o``
      of eq. 10 with the Coriolis (gyroscopic) term included.

    Jitted at its own boundary (inlined when called from jitted code).
    """
    dt = R.dtype
    m = jnp.asarray(mass, dt)
    Iw = R @ jnp.asarray(inertia_body, dt) @ R.T
    force = m * (acc - jnp.asarray(gravity, dt))
    moment = Iw @ alpha + jnp.cross(omega, Iw @ omega)
    return jnp.concatenate([force, moment])
