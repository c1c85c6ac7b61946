"""Round fingertips: a sphere on the leaf link touching the object (docs/design.md, "Round
fingertips"; the derivation: docs/kernels.md, "The round tip's contact").

A tip of radius ``r`` centred at ``c`` touches the object at the surface point nearest ``c``;
the common normal is along ``p - c``, so contact frame i's ``z_i`` (into the object) is
``(p - c) / |p - c|``, its ``x_i`` the tip frame's x made orthogonal to ``z_i`` and ``y_i = z_i x
x_i``. The gap is ``|c - p| - r``. The contact's place on the tip (the plates' ``uv``) is the
direction ``d = R_tip^T z_i`` as arc lengths from the cap centre (the tip frame's +z):
``uv = r (atan2(d_x, d_z), atan2(d_y, d_z))``, so "inside the plate" becomes "on the usable cap"
with the same box test (``plate_half_size`` is ``r`` times the cap's half-angle).

The finger's material point at the contact is the tip's surface point at ``p``: the hand
Jacobian of eq. 1 is the plates' formula at ``p`` unchanged (:func:`jaxmanip.kernels.contact.
hand_jacobian`). Pure, traceable functions of arrays, all fingers at once (leading F); for
jitted callers.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import shape as shapes
from .linalg import safe_normalize, spd_solve


def sphere_contacts(obj, x_O, R_O, centre, R_tip, r):
    """Contacts of F round tips with the object ``obj`` (an
    :class:`jaxmanip.kernels.shape.ObjectShape` or an ellipsoid's radii (3,)) posed at
    (x_O (3,), R_O (3, 3)).

    centre (F, 3), R_tip (F, 3, 3) ({U}), r (F,). Returns ``(point (F, 3), frame (F, 3, 3),
    gap (F,), uv (F, 2))`` as :class:`jaxmanip.kernels.contact.ContactState` holds them. A
    centre inside the object gives a negative gap (the penetration's size approximate).
    """
    y = jnp.einsum("ba,fb->fa", R_O, centre - x_O)  # R_O^T (c - x_O), (F, 3)
    p = shapes.closest_point(obj, y)
    inside = shapes.level(obj, y) < 1.0
    n_obj = shapes.outward_normal(obj, p)  # along y - p outside; robust at y = p
    dist = jnp.sqrt(jnp.sum(jnp.square(y - p), axis=-1))
    gap = jnp.where(inside, -dist, dist) - r
    point = x_O + jnp.einsum("ab,fb->fa", R_O, p)
    z = -jnp.einsum("ab,fb->fa", R_O, n_obj)
    frame = tangent_frame(R_tip, z)
    return point, frame, gap, cap_coordinates(R_tip, z, r)


def tangent_frame(R_tip, z):
    """Contact frames (F, 3, 3), columns x, y, z: ``z`` (F, 3) unit, ``x`` the tip frame's x axis
    (R_tip (F, 3, 3) column 0) made orthogonal to it, ``y = z x x`` (right-handed). Singular only
    where ``z`` is along the tip's x, a quarter turn off the cap centre, outside any usable cap."""
    xt = R_tip[:, :, 0]
    x = safe_normalize(xt - jnp.sum(xt * z, -1, keepdims=True) * z)
    return jnp.stack([x, jnp.cross(z, x), z], axis=-1)


def cap_coordinates(R_tip, z, r):
    """(F, 2) arc-length coordinates on the tip of the contact direction ``z`` (F, 3) ({U}):
    ``r (atan2(d_x, d_z), atan2(d_y, d_z))``, ``d = R_tip^T z``, 0 at the cap centre."""
    d = jnp.einsum("fba,fb->fa", R_tip, z)
    return r[:, None] * jnp.stack(
        [jnp.arctan2(d[:, 0], d[:, 2]), jnp.arctan2(d[:, 1], d[:, 2])], axis=-1
    )


def cap_coordinate_rates(obj, x_O, R_O, centre, R_tip, r, point, z, dc, omega_tip, vel, omega):
    """The rates of :func:`cap_coordinates` in closed form, for K motions at once
    (docs/kernels.md, "The round tip's contact").

    The contacts at (point (F, 3), z (F, 3)) of tips (centre (F, 3), R_tip (F, 3, 3), r (F,)) on
    the object ``obj`` (as :func:`sphere_contacts`') at (x_O, R_O); motion k moves each tip's centre at ``dc[:, k]`` (F, K, 3) and
    turns it at ``omega_tip[:, k]`` (F, K, 3), the object at ``vel[k]``, ``omega[k]`` (K, 3).
    In the object frame the nearest point moves by ``(I + s S) dp = P dy`` and the normal by
    ``dn = S dp`` (``S`` the shape operator, ``s = |y - p|``, ``P`` the tangent projector, ``dy``
    the centre's velocity relative to the object); ``z = -R_O n`` and the tip's direction
    ``d = R_tip^T z`` then move by ``dd = R_tip^T (dz - omega_tip x z)``. Returns d uv / dt
    (F, K, 2). Linear in the motion; equal to ``jax.jvp`` of :func:`sphere_contacts`' uv.
    """
    p_obj = jnp.einsum("ba,fb->fa", R_O, point - x_O)
    S = shapes.shape_operator(obj, p_obj)  # (F, 3, 3) object frame
    n = shapes.outward_normal(obj, p_obj)
    y = jnp.einsum("ba,fb->fa", R_O, centre - x_O)
    s = jnp.sqrt(jnp.sum(jnp.square(y - p_obj), -1))[:, None, None]
    nn = n[:, :, None] * n[:, None, :]
    eye = jnp.eye(3, dtype=point.dtype)
    # dn / dy = S (I + s S)^-1 P, the normal direction kept invertible by + n n^T (symmetric
    # positive definite on a convex object: no LAPACK in traced code, docs/kernels.md)
    dn_dy = S @ jax.vmap(spd_solve)(eye + s * S + nn, eye - nn)  # (F, 3, 3)
    rel = dc - vel[None] - jnp.cross(omega[None], (centre - x_O)[:, None, :])  # (F, K, 3)
    dn_obj = jnp.einsum("fab,fkb->fka", dn_dy, jnp.einsum("ba,fkb->fka", R_O, rel))
    zk = z[:, None, :]
    dz = jnp.cross(omega[None], zk) - jnp.einsum("ab,fkb->fka", R_O, dn_obj)
    dd = jnp.einsum("fba,fkb->fka", R_tip, dz - jnp.cross(omega_tip, zk))
    d = jnp.einsum("fba,fb->fa", R_tip, z)[:, None, :]
    du = (d[..., 2] * dd[..., 0] - d[..., 0] * dd[..., 2]) / (d[..., 0] ** 2 + d[..., 2] ** 2)
    dv = (d[..., 2] * dd[..., 1] - d[..., 1] * dd[..., 2]) / (d[..., 1] ** 2 + d[..., 2] ** 2)
    return r[:, None, None] * jnp.stack([du, dv], axis=-1)
