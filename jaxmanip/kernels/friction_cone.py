"""The contact force sets (paper eqs. 6, 7) and their Euclidean projections, in closed form.

A contact's force ``v = (x, y, z)`` is in its contact frame: x, y tangent, z the normal into the
object. The sets: the friction cone ``K_mu = {|v_t| <= mu v_z}``; the truncated cone
``K_mu ∩ {f_min <= v_z <= f_max}`` of a rolling (or not slipping) contact; the segment
``{s u : f_min <= s <= f_max}``, ``u = (-mu d, 1)``, of a contact slipping along ``d``.

One closed form, :func:`cone_scale` (the projection onto the cone, then onto the planes that
truncate it), serves the ADMM loop and the public projections; these take its square root
NaN-safe so that their gradients stay finite at ``v_t = 0`` (docs/friction.md, "Projections").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .linalg import safe_div, safe_norm, safe_sqrt

__all__ = ["cone_scale", "contact_set_projection", "soc_projection"]


def _soc_part(x, y, z, mu, inv_1pmu2, grad_safe: bool):
    """``(k, z', t, 1 / t, 1)`` with ``P_{K_mu}(v) = (k x, k y, z')``, ``t = |v_t|``
    (``1 / t`` taken as 0 at ``t = 0``); elementwise. ``grad_safe`` (static): the square root
    with a finite gradient at 0."""
    s2 = x * x + y * y
    pos = s2 > 0
    t = safe_sqrt(s2) if grad_safe else jnp.sqrt(s2)  # |v_t|
    it = jnp.where(pos, t / jnp.where(pos, s2, jnp.ones_like(s2)), jnp.zeros_like(s2))
    one, zero = jnp.ones_like(t), jnp.zeros_like(t)
    inside = (t <= mu * z) & (z >= 0)  # z >= 0 matters only for mu = 0 (the ray)
    polar = mu * t <= -z
    a = (mu * t + z) * inv_1pmu2
    k = jnp.where(inside, one, jnp.where(polar, zero, mu * a * it))
    zp = jnp.where(inside, z, jnp.where(polar, zero, a))
    return k, zp, t, it, one


def cone_scale(
    x, y, z, mu, inv_1pmu2, f_min, f_max, grad_safe: bool = False
) -> tuple[jax.Array, jax.Array]:
    """``(k, z')`` with the projection of ``v = (x, y, z)`` onto the truncated cone
    ``{|v_t| <= mu v_z, f_min <= v_z <= f_max}`` equal to ``(k x, k y, z')`` (eq. 6); every
    argument elementwise (any common shape), ``inv_1pmu2 = 1 / (1 + mu^2)``, ``mu >= 0``
    (``mu = 0``: the segment on the normal, a slipping contact's set in the solver's variables).

    The projection onto ``K_mu``, then, where its ``z'`` leaves ``[f_min, f_max]``, the plane
    ``z = f_min`` (or ``f_max``) with the tangential part clipped to the disc ``mu z``
    (docs/friction.md, "Projections"). ``grad_safe`` (static): the square root NaN-safe, so
    gradients are finite at ``v_t = 0`` (the public projections); without it, one operation
    fewer (the ADMM loop). 0-safe at ``v_t = 0`` (``k`` finite, the tangential part 0); NaN
    stays NaN."""
    k, zp, t, it, one = _soc_part(x, y, z, mu, inv_1pmu2, grad_safe)
    below = zp < f_min
    on_plane = below | (zp > f_max)
    z_plane = jnp.where(below, f_min, f_max)
    r = mu * z_plane
    k_plane = jnp.where(t > r, r * it, one)
    return jnp.where(on_plane, k_plane, k), jnp.where(on_plane, z_plane, zp)


def _assemble(v: jax.Array, k: jax.Array, z: jax.Array) -> jax.Array:
    """``(k v_t, z)`` for ``v`` of shape (..., 3), by masks instead of concatenation."""
    t_mask = jnp.asarray([1, 1, 0], v.dtype)
    z_mask = jnp.asarray([0, 0, 1], v.dtype)
    return v * (k[..., None] * t_mask) + z[..., None] * z_mask


def soc_projection(v: jax.Array, mu: jax.Array | float) -> jax.Array:
    """Euclidean projection onto the friction cone ``K_mu = {x : |x_xy| <= mu x_z}`` (eq. 6).

    ``P(v) = argmin_{x in K_mu} |x - v|^2``: ``v`` inside; 0 in the polar cone
    ``-K_{1/mu}``; else ``(mu a v_xy / t, a)``, ``t = |v_xy|``, ``a = (mu t + v_z) / (1 + mu^2)``.

    Args:
      v:  (..., 3) points; x, y tangent, z the cone axis.
      mu: scalar friction coefficient, ``mu >= 0``.

    Returns:
      (..., 3) projections, dtype of ``v``; NaN-safe (value and gradient) at ``v_xy = 0``.
    """
    mu = jnp.asarray(mu, v.dtype)
    k, zp, *_ = _soc_part(v[..., 0], v[..., 1], v[..., 2], mu, 1 / (1 + mu * mu), True)
    return _assemble(v, k, zp)


def contact_set_projection(
    v: jax.Array,
    mu: jax.Array | float,
    f_min: jax.Array | float,
    f_max: jax.Array | float,
    sliding_slipping: jax.Array | bool,
    slip_dir: jax.Array,
) -> jax.Array:
    """Euclidean projection onto one contact's force set ``C_i`` (eqs. 6, 7).

    Rolling, or sliding without slipping: the truncated cone ``K_mu ∩ {f_min <= x_z <= f_max}``
    (:func:`cone_scale`). Sliding and slipping: the segment ``{s u : f_min <= s <= f_max}``,
    ``u = (-mu d, 1)``, ``P(v) = s u`` with ``s = clip(v . u / |u|^2, f_min, f_max)``.

    Args:
      v:        (3,) point in the contact frame.
      mu:       scalar friction coefficient ``>= 0``.
      f_min, f_max: scalar normal-force bounds, ``0 <= f_min <= f_max``.
      sliding_slipping: scalar bool; ``True`` selects the segment of a slipping contact.
      slip_dir: (2,) slip direction ``d`` (object relative to finger, contact-frame x, y);
        normalised here, NaN-safe (a zero vector gives the segment on the normal).

    Returns:
      (3,) the projection, dtype of ``v``; gradients finite at ``v_xy = 0``.
    """
    dt = v.dtype
    mu, f_min, f_max = (jnp.asarray(x, dt) for x in (mu, f_min, f_max))
    k, z = cone_scale(v[0], v[1], v[2], mu, 1 / (1 + mu * mu), f_min, f_max, grad_safe=True)
    cone = _assemble(v, k, z)
    slip_dir = jnp.asarray(slip_dir, dt)
    d = safe_div(slip_dir, safe_norm(slip_dir))
    u = jnp.concatenate([-mu * d, jnp.ones((1,), dt)])
    s = jnp.clip(jnp.dot(v, u) / jnp.dot(u, u), f_min, f_max)
    return jnp.where(jnp.asarray(sliding_slipping, bool), s * u, cone)
