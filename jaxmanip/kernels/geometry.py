"""Rotations, the pose distance rho (eq. 12) and the edge trajectory (eqs. 13-18).

Frames and conventions (docs/design.md, "Frames and conventions"): every vector is in palm-frame
{U} components unless its name says otherwise; a rotation ``R`` maps object-frame vectors to the
palm frame; quaternions are ``(w, x, y, z)``. SO(3) exp/log are jaxlie's (NaN-safe, batched).

Every kernel is pure, jittable and vmappable, computes in the dtype of its array inputs (no
forced float64) and broadcasts over leading batch axes ``*``: rotations ``(*, 3, 3)``, vectors
``(*, 3)``, scalars ``(*,)``. Square roots, divisions and angles are guarded with the double
``jnp.where`` so that gradients stay finite at the singular points (zero rotation, equal
positions; docs/kernels.md, "NaN-safe arithmetic").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jaxlie
from jax.typing import ArrayLike

from jaxmanip.kernels._pytree import pytree_dataclass
from jaxmanip.kernels.linalg import safe_norm as _safe_norm

__all__ = [
    "ObjectState",
    "edge_times",
    "edge_trajectory",
    "hat",
    "matrix_from_quat_wxyz",
    "quat_wxyz_from_matrix",
    "rho",
    "rotation_angle",
    "sample_axis_angle",
    "sample_ball",
    "sample_subgoal",
    "smoothstep",
    "so3_exp",
    "so3_log",
]


# ----------------------------------------------------------------------------------------------
# Small helpers.


def _matvec(R: jax.Array, v: jax.Array) -> jax.Array:
    """``R v`` with broadcasting leading axes: ``(*, 3, 3), (*, 3) -> (*, 3)``."""
    return (R @ v[..., None])[..., 0]


def _float_dtype(*xs) -> jnp.dtype:
    """The common floating dtype of the array arguments (strict promotion: they must agree)."""
    dtype = jnp.result_type(*xs)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(dtype, jnp.zeros((), dtype=float).dtype)
    return dtype


# ----------------------------------------------------------------------------------------------
# SO(3).


def hat(v: ArrayLike) -> jax.Array:
    """Skew-symmetric cross-product matrix: ``hat(v) @ u == cross(v, u)``.

    Shapes: ``v (*, 3) -> (*, 3, 3)``.
    """
    v = jnp.asarray(v)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack(
        [
            jnp.stack([o, -z, y], axis=-1),
            jnp.stack([z, o, -x], axis=-1),
            jnp.stack([-y, x, o], axis=-1),
        ],
        axis=-2,
    )


def so3_exp(omega: ArrayLike) -> jax.Array:
    """Rotation matrix ``exp(hat(omega))`` of the rotation vector ``omega = phi k``.

    Shapes: ``omega (*, 3) -> (*, 3, 3)``. NaN-safe (Taylor branch) at ``omega = 0``.
    """
    return jaxlie.SO3.exp(jnp.asarray(omega)).as_matrix()


def so3_log(R: ArrayLike) -> jax.Array:
    """Rotation vector ``phi k`` of ``R`` with ``phi`` in ``[0, pi]`` (inverse of so3_exp).

    Shapes: ``R (*, 3, 3) -> (*, 3)``. At ``phi = pi`` the sign of ``k`` is arbitrary.
    """
    return jaxlie.SO3.from_matrix(jnp.asarray(R)).log()


def quat_wxyz_from_matrix(R: ArrayLike) -> jax.Array:
    """Unit quaternion ``(w, x, y, z)`` of ``R``, sign fixed so that ``w >= 0``.

    Shapes: ``R (*, 3, 3) -> (*, 4)``. (At ``w == 0`` both signs are the same rotation.)
    """
    q = jaxlie.SO3.from_matrix(jnp.asarray(R)).wxyz
    return jnp.where(q[..., :1] < 0, -q, q)


def matrix_from_quat_wxyz(q: ArrayLike) -> jax.Array:
    """Rotation matrix of the quaternion ``(w, x, y, z)`` (normalised first).

    Shapes: ``q (*, 4) -> (*, 3, 3)``.
    """
    return jaxlie.SO3(wxyz=jnp.asarray(q)).as_matrix()


def rotation_angle(R_A: jax.Array, R_B: jax.Array) -> jax.Array:
    """Equivalent angle ``phi_E`` in ``[0, pi]`` of the relative rotation ``R_A^T R_B``.

    Eq. (12)'s ``arccos((tr M - 1) / 2)``, computed as
    ``phi_E = atan2(|vee(M - M^T)| / 2, (tr M - 1) / 2)`` with ``M = R_A^T R_B``: accurate to
    machine precision in absolute terms at 0, at pi and in between (docs/kernels.md, "Rotation
    angle"). Gradient finite everywhere (0 at ``phi_E = 0`` and ``phi_E = pi``, the kinks).

    Shapes: ``R_A (*, 3, 3), R_B (*, 3, 3) -> (*,)``.
    """
    M = jnp.swapaxes(R_A, -1, -2) @ R_B
    skew = jnp.stack(
        [M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]],
        axis=-1,
    )
    sin_part = 0.5 * _safe_norm(skew)
    cos_part = 0.5 * (jnp.trace(M, axis1=-2, axis2=-1) - 1.0)
    return jnp.arctan2(sin_part, cos_part)


def rho(
    p_A: jax.Array,
    R_A: jax.Array,
    p_B: jax.Array,
    R_B: jax.Array,
    w_p: jax.Array | float,
    w_phi: jax.Array | float,
) -> jax.Array:
    """Pose distance of eq. (12): ``w_p |p_B - p_A| + w_phi phi_E(R_A^T R_B)``.

    A metric on SE(3) for ``w_p, w_phi > 0`` (sum of the Euclidean metric and the geodesic
    angle metric of SO(3)). Gradient finite at equal poses.

    Shapes: ``p (*, 3), R (*, 3, 3), w_p, w_phi scalars or (*,) -> (*,)``.
    """
    return w_p * _safe_norm(p_B - p_A) + w_phi * rotation_angle(R_A, R_B)


# ----------------------------------------------------------------------------------------------
# Edge trajectory (eqs. 13-18).


@pytree_dataclass
class ObjectState:
    """Object pose and its first two derivatives at one instant, palm frame {U}.

    Batched by leading axes ``*`` (e.g. ``(steps,)`` for a sampled edge).

    | field   | shape       | meaning                                                       |
    |---------|-------------|---------------------------------------------------------------|
    | `pos`   | `(*, 3)`    | mass-centre position x_O                                      |
    | `rot`   | `(*, 3, 3)` | R_O, maps object-frame vectors to the palm frame              |
    | `vel`   | `(*, 3)`    | mass-centre velocity dx_O/dt                                  |
    | `omega` | `(*, 3)`    | angular velocity, palm frame: dR/dt = hat(omega) R            |
    | `acc`   | `(*, 3)`    | mass-centre acceleration d^2 x_O/dt^2                         |
    | `alpha` | `(*, 3)`    | angular acceleration d(omega)/dt, palm frame                  |
    """

    pos: jax.Array
    rot: jax.Array
    vel: jax.Array
    omega: jax.Array
    acc: jax.Array
    alpha: jax.Array


def smoothstep(s: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The cubic time scaling of eq. (15) in normalised time ``s = t / dT``.

    Returns ``(d, d_s, d_ss)`` with ``d = 3 s^2 - 2 s^3``, ``d_s = 6 s - 6 s^2``,
    ``d_ss = 6 - 12 s``: ``d(0) = 0, d(1) = 1, d_s(0) = d_s(1) = 0``.

    Shapes: ``s (*,) -> 3 x (*,)``.
    """
    s = jnp.asarray(s)
    d = s * s * (3.0 - 2.0 * s)
    d_s = 6.0 * s * (1.0 - s)
    d_ss = 6.0 - 12.0 * s
    return d, d_s, d_ss


def edge_rotation(R_A: jax.Array, R_B: jax.Array) -> jax.Array:
    """``phi_E k = so3_log(R_A^T R_B)`` (eq. 16), the edge's rotation vector in the object's frame
    at pose A. Shapes: ``R (*, 3, 3) -> (*, 3)``."""
    return so3_log(jnp.swapaxes(R_A, -1, -2) @ R_B)


def edge_trajectory(
    p_A: jax.Array,
    R_A: jax.Array,
    p_B: jax.Array,
    R_B: jax.Array,
    t: jax.Array | float,
    dT: jax.Array | float,
    xi: jax.Array | None = None,
) -> ObjectState:
    """The object's nominal trajectory from pose A to pose B at time ``t`` (eqs. 13-16).

    ``x(t) = p_A + d(t) (p_B - p_A)`` (13), ``R(t) = R_A exp(d(t) phi_E k)`` (14), with
    ``d(t)`` the cubic of eq. (15) at ``s = t / dT`` and ``phi_E k = log(R_A^T R_B)`` (the
    vee of eq. (16)'s ``K_hat`` times ``phi_E``; computed by the NaN-safe log, so
    ``R_A == R_B`` gives zero rotation). Derivatives are analytic:
    ``v = d' (p_B - p_A)``, ``a = d'' (p_B - p_A)``, and since ``R_A k`` is a fixed palm-frame
    axis, ``omega = d' R_A phi_E k`` and ``alpha = d'' R_A phi_E k`` (primes: d/dt).
    Boundary conditions (17)-(18) hold: pose A at ``t = 0``, pose B at ``t = dT``, zero
    velocity and angular velocity at both ends.

    ``t`` is meant to lie in ``[0, dT]`` (the cubic is not clamped outside). ``t`` and ``dT``
    are cast to the poses' dtype. Vmap over ``t`` (or pass ``t`` of shape ``(steps,)``;
    everything broadcasts over leading axes) to sample an edge, e.g. at ``edge_times``.

    Shapes: ``p (*, 3), R (*, 3, 3), t (*,), dT scalar or (*,) -> ObjectState`` with batch
    axes ``*``. ``xi`` (*, 3): the edge's ``phi_E k = so3_log(R_A^T R_B)`` when the caller has
    it (:func:`edge_rotation`; the local planner computes it once per edge, not per sample).
    """
    dtype = _float_dtype(p_A, R_A, p_B, R_B)
    t = jnp.asarray(t, dtype=dtype)
    dT = jnp.asarray(dT, dtype=dtype)
    d, d_s, d_ss = smoothstep(t / dT)
    d_t = d_s / dT
    d_tt = d_ss / (dT * dT)

    dp = p_B - p_A
    xi = edge_rotation(R_A, R_B) if xi is None else jnp.asarray(xi, dtype)
    axis_palm = _matvec(R_A, xi)  # R_A phi_E k, constant along the edge

    pos = p_A + d[..., None] * dp
    rot = R_A @ so3_exp(d[..., None] * xi)
    vel = d_t[..., None] * dp
    acc = d_tt[..., None] * dp
    omega = d_t[..., None] * axis_palm
    alpha = d_tt[..., None] * axis_palm

    # Broadcast every field to the common batch shape so the state is a regular pytree.
    batch = jnp.broadcast_shapes(pos.shape[:-1], rot.shape[:-2], omega.shape[:-1])
    vec = (*batch, 3)
    return ObjectState(
        pos=jnp.broadcast_to(pos, vec),
        rot=jnp.broadcast_to(rot, (*batch, 3, 3)),
        vel=jnp.broadcast_to(vel, vec),
        omega=jnp.broadcast_to(omega, vec),
        acc=jnp.broadcast_to(acc, vec),
        alpha=jnp.broadcast_to(alpha, vec),
    )


def edge_times(steps: int, dT: jax.Array | float, dtype=None) -> jax.Array:
    """``steps`` uniformly spaced instants on ``[0, dT]``, both ends included exactly.

    ``steps`` is static (it decides the shape; needs ``steps >= 2``); ``dT`` may be traced.
    ``dtype`` defaults to ``dT``'s dtype (the default float for a Python float).

    Shapes: ``-> (steps,)``.
    """
    steps = int(steps)
    if steps < 2:
        raise ValueError(f"edge_times: steps must be >= 2 (both ends of the edge), got {steps}")
    dT = jnp.asarray(dT) if dtype is None else jnp.asarray(dT, dtype=dtype)
    if not jnp.issubdtype(dT.dtype, jnp.floating):
        dT = dT.astype(_float_dtype(dT))
    frac = jnp.arange(steps, dtype=dT.dtype) / (steps - 1)  # exactly 0 and 1 at the ends
    return dT * frac


# ----------------------------------------------------------------------------------------------
# Sampling X_rand (paper section III.A; docs/design.md, "The global planner").


def sample_ball(key: jax.Array, center: jax.Array, radius: jax.Array | float) -> jax.Array:
    """A point uniform in the ball ``|x - center| <= radius``: ``center + radius u^(1/3) e``.

    ``u`` uniform on ``[0, 1)``, ``e`` uniform on the unit sphere (normalised Gaussian).

    Shapes: ``center (3,), radius scalar -> (3,)``; dtype of ``center``.
    """
    center = jnp.asarray(center)
    dtype = _float_dtype(center)
    k_dir, k_rad = jax.random.split(key)
    g = jax.random.normal(k_dir, (3,), dtype=dtype)
    e = g / jnp.maximum(_safe_norm(g), jnp.finfo(dtype).tiny)
    u = jax.random.uniform(k_rad, (), dtype=dtype)
    r = jnp.asarray(radius, dtype=dtype) * jnp.cbrt(u)
    return center + r * e


def sample_axis_angle(
    key: jax.Array, angle_range: jax.Array | float, dtype=None
) -> tuple[jax.Array, jax.Array]:
    """An axis ``k`` uniform on the upper unit hemisphere (``k_z >= 0``) and an angle ``phi``
    uniform in ``[-angle_range, angle_range]`` (paper section III.A: ``angle_range = pi``).

    ``k`` is a uniform sphere direction with ``k_z`` replaced by ``|k_z|`` (the reflection of
    the uniform sphere measure onto a hemisphere is uniform). Note that uniform ``phi`` is not
    the Haar measure on SO(3): small rotations are favoured (as in the paper).

    Shapes: ``-> (k (3,), phi ())``; dtype ``dtype`` (default float when None).
    """
    dtype = jnp.zeros((), dtype=float).dtype if dtype is None else jnp.dtype(dtype)
    k_dir, k_ang = jax.random.split(key)
    g = jax.random.normal(k_dir, (3,), dtype=dtype)
    k = g / jnp.maximum(_safe_norm(g), jnp.finfo(dtype).tiny)
    k = k.at[2].set(jnp.abs(k[2]))
    a = jnp.asarray(angle_range, dtype=dtype)
    phi = jax.random.uniform(k_ang, (), dtype=dtype, minval=-a, maxval=a)
    return k, phi


def sample_subgoal(
    key: jax.Array,
    p_mid: jax.Array,
    radius: jax.Array | float,
    R_init: jax.Array,
    angle_range: jax.Array | float,
) -> tuple[jax.Array, jax.Array]:
    """A random subgoal candidate X_rand (paper section III.A; docs/design.md, "The global
    planner").

    Position uniform in the ball of ``radius`` (the paper's ``w_r |x_init - x_goal|``) about
    ``p_mid`` (the midpoint of init and goal), see ``sample_ball``; orientation
    ``R_init exp(phi k)`` with ``(k, phi)`` from ``sample_axis_angle``. Keys:
    ``k_pos, k_rot = jax.random.split(key)``. ``radius`` and ``angle_range`` may be traced
    (changing them does not recompile). Deterministic in ``key``.

    Shapes: ``p_mid (3,), R_init (3, 3) -> (pos (3,), rot (3, 3))``; dtype of ``p_mid``.
    Vmap over keys for a batch.
    """
    p_mid = jnp.asarray(p_mid)
    dtype = _float_dtype(p_mid, R_init)
    k_pos, k_rot = jax.random.split(key)
    pos = sample_ball(k_pos, p_mid, radius)
    k, phi = sample_axis_angle(k_rot, angle_range, dtype=dtype)
    rot = jnp.asarray(R_init, dtype=dtype) @ so3_exp(phi * k)
    return pos, rot
