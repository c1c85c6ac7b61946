"""The object's shape: semi-axes and an exponent, the kernels every caller uses
(docs/design.md, "Objects beyond ellipsoids").

``ObjectShape(radii (3,), exponent)``: the solid ``sum |p_i / a_i|^e <= 1``. ``exponent = 2``
(the default) is the paper's ellipsoid and runs :mod:`jaxmanip.kernels.ellipsoid`'s closed forms
exactly as before (plans bit for bit); any other exponent runs
:mod:`jaxmanip.kernels.superellipsoid`. The exponent is static (it picks the formulas), the
semi-axes are traced. Every function also takes a bare ``radii`` array for an ellipsoid
(:func:`as_shape`), so kernels written for ellipsoids keep their callers.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import ellipsoid, superellipsoid
from ._pytree import pytree_dataclass, static

__all__ = [
    "ObjectShape",
    "as_shape",
    "closest_point",
    "inertia",
    "level",
    "of_config",
    "outward_normal",
    "shape_operator",
    "support_reach",
    "surface_point",
]


@pytree_dataclass
class ObjectShape:
    """radii (3,): the semi-axes [m]; exponent (static float >= 2): 2 an ellipsoid."""

    radii: jnp.ndarray
    exponent: float = static(default=2.0)

    @property
    def is_ellipsoid(self) -> bool:
        return float(self.exponent) == 2.0


def as_shape(shape, dtype=None) -> ObjectShape:
    """An :class:`ObjectShape` as is; an array of semi-axes as the ellipsoid of those radii;
    with ``dtype``, the semi-axes in that dtype (the kernels' inputs' own)."""
    s = shape if isinstance(shape, ObjectShape) else ObjectShape(jnp.asarray(shape))
    return s if dtype is None else ObjectShape(jnp.asarray(s.radii, dtype), s.exponent)


def of_config(obj, dtype=jnp.float64) -> ObjectShape:
    """The shape of a config's ``[object]`` section (``radii``, ``exponent``)."""
    return ObjectShape(jnp.asarray(obj.radii, dtype), float(obj.exponent))


def _call(name: str, shape, *args):
    """``ellipsoid.<name>(radii, *args)`` at exponent 2, else ``superellipsoid.<name>(radii,
    exponent, *args)``: the one place the family is chosen."""
    s = as_shape(shape)
    if s.is_ellipsoid:
        return getattr(ellipsoid, name)(s.radii, *args)
    return getattr(superellipsoid, name)(s.radii, s.exponent, *args)


def level(shape, p: jax.Array) -> jax.Array:
    """1 on the surface, < 1 inside, > 1 outside; degree 1 in ``p``. ``(*, 3) -> (*,)``."""
    return _call("level", shape, p)


def outward_normal(shape, p: jax.Array) -> jax.Array:
    """Unit outward normal at the surface point ``p`` (object frame). ``(*, 3) -> (*, 3)``."""
    return _call("outward_normal", shape, p)


def surface_point(shape, azimuth: jax.Array, elevation: jax.Array) -> jax.Array:
    """The surface point at (azimuth, elevation) [rad] (the grasp's parametrisation)."""
    return _call("surface_point", shape, azimuth, elevation)


def closest_point(shape, y: jax.Array) -> jax.Array:
    """The surface point nearest ``y`` outside (object frame); ``(*, 3) -> (*, 3)``."""
    return _call("closest_point", shape, y)


def shape_operator(shape, p: jax.Array) -> jax.Array:
    """The shape operator (3, 3) at the surface point ``p``: ``dn = S dp``."""
    return _call("shape_operator", shape, p)


def support_reach(shape, n: jax.Array) -> jax.Array:
    """``max over the body of n . p`` for directions ``n`` (*, 3) in the object frame (*,)."""
    s = as_shape(shape)
    if s.is_ellipsoid:
        return jnp.sqrt(jnp.sum(jnp.square(s.radii * n), -1))
    return superellipsoid.support_reach(s.radii, s.exponent, n)


def inertia(shape, mass) -> jax.Array:
    """Body-frame inertia (3, 3) about the mass centre of the uniform solid (eq. 10's I)."""
    return _call("inertia", shape, mass)
