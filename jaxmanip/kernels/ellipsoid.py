"""The object: a solid ellipsoid, its surface, normals, inertia and plate contact
(docs/design.md, "Contact kinematics").

Object frame {O}: origin at the mass centre, axes along the semi-axes ``radii = (a, b, c)``;
``A = diag(radii)``. The surface is ``{p : |A^-1 p| = 1}``. A pose ``(x_O, R_O)`` maps
object-frame points to the palm frame: ``x = x_O + R_O p``.

Every kernel is pure, jittable and vmappable, computes in its inputs' dtype and broadcasts
over leading batch axes ``*``; square roots and divisions are guarded with the double
``jnp.where`` so that gradients stay finite at degenerate inputs (zero direction, the centre).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .linalg import safe_normalize as _safe_normalize
from .linalg import safe_sqrt as _safe_sqrt

__all__ = [
    "closest_point",
    "contact_point_world",
    "distance_to_plane",
    "inertia",
    "level",
    "outward_normal",
    "shape_operator",
    "support_point",
    "surface_point",
]


def _matvec(R: jax.Array, v: jax.Array) -> jax.Array:
    """``R v`` with broadcasting leading axes: ``(*, 3, 3), (*, 3) -> (*, 3)``."""
    return (R @ v[..., None])[..., 0]


def support_point(radii: jax.Array, n: jax.Array) -> jax.Array:
    """The surface point whose outward normal is along ``n`` (object frame; docs/design.md,
    "Contact kinematics").

    ``p = A^2 n / sqrt(n^T A^2 n)``: the maximiser of ``n . p`` over the ellipsoid. The formula
    is invariant to the scale of ``n``, so ``n`` need not be unit; ``n = 0`` gives ``0``.

    Shapes: ``radii (*, 3), n (*, 3) -> (*, 3)``.
    """
    a2n = jnp.square(radii) * n
    return a2n * _inv_sqrt(jnp.sum(n * a2n, axis=-1, keepdims=True))


def _inv_sqrt(x: jax.Array) -> jax.Array:
    """``1 / sqrt(x)`` for ``x > 0``; ``0`` (finite gradient) at ``x <= 0``."""
    pos = x > 0
    return jnp.where(pos, 1.0 / jnp.sqrt(jnp.where(pos, x, jnp.ones_like(x))), jnp.zeros_like(x))


def outward_normal(radii: jax.Array, p: jax.Array) -> jax.Array:
    """Unit outward normal at the surface point ``p`` (object frame): ``A^-2 p / |A^-2 p|``.

    (For a point off the surface it is the normal of the level set through ``p``.) ``p = 0``
    gives ``0``.

    Shapes: ``radii (*, 3), p (*, 3) -> (*, 3)``.
    """
    return _safe_normalize(p / jnp.square(radii))


def surface_point(radii: jax.Array, azimuth: jax.Array, elevation: jax.Array) -> jax.Array:
    """Parametric surface point ``(a cos(el) cos(az), b cos(el) sin(az), c sin(el))``.

    ``elevation`` is the "ellipse angle" of docs/design.md, "The system" (the initial contacts
    sit at -50 deg).
    Angles in radians.

    Shapes: ``radii (*, 3), azimuth (*,), elevation (*,) -> (*, 3)``.
    """
    ce = jnp.cos(elevation)
    u = jnp.stack([ce * jnp.cos(azimuth), ce * jnp.sin(azimuth), jnp.sin(elevation)], axis=-1)
    return radii * u


def level(radii: jax.Array, p: jax.Array) -> jax.Array:
    """``|A^-1 p|``: 1 on the surface, < 1 inside, > 1 outside (gradient finite at 0).

    Shapes: ``radii (*, 3), p (*, 3) -> (*,)``.
    """
    return _safe_sqrt(jnp.sum(jnp.square(p / radii), axis=-1))


def inertia(radii: jax.Array, mass: jax.Array | float) -> jax.Array:
    """Body-frame inertia about the mass centre of a uniform solid ellipsoid (eq. 10's I).

    ``I = m / 5 diag(b^2 + c^2, a^2 + c^2, a^2 + b^2)``.

    Shapes: ``radii (*, 3), mass scalar or (*,) -> (*, 3, 3)``.
    """
    r2 = jnp.square(radii)
    diag = jnp.stack(
        [r2[..., 1] + r2[..., 2], r2[..., 0] + r2[..., 2], r2[..., 0] + r2[..., 1]], axis=-1
    )
    m = jnp.asarray(mass, dtype=diag.dtype)
    diag = (m / 5.0)[..., None] * diag
    return diag[..., :, None] * jnp.eye(3, dtype=diag.dtype)


def distance_to_plane(
    radii: jax.Array,
    x_O: jax.Array,
    R_O: jax.Array,
    plane_point: jax.Array,
    plane_normal: jax.Array,
) -> jax.Array:
    """Signed distance from the plane ``{x : n . (x - plane_point) = 0}`` to the posed ellipsoid.

    ``n = plane_normal / |plane_normal|`` points from the plane toward the object (for a plate,
    its face normal). The result is ``min over the ellipsoid of n . (x - plane_point)
    = n . (x_O - plane_point) - |A R_O^T n|``: positive when separated, 0 when touching,
    negative when penetrating (then ``-result`` is the depth past the plane).

    Shapes: ``radii (*, 3), x_O (*, 3), R_O (*, 3, 3), plane_point (*, 3),
    plane_normal (*, 3) -> (*,)``; all palm frame.
    """
    n = _safe_normalize(plane_normal)
    n_obj = _matvec(jnp.swapaxes(R_O, -1, -2), n)
    reach = _safe_sqrt(jnp.sum(jnp.square(radii * n_obj), axis=-1))
    return jnp.sum(n * (x_O - plane_point), axis=-1) - reach


def contact_point_world(
    radii: jax.Array, x_O: jax.Array, R_O: jax.Array, plane_normal: jax.Array
) -> jax.Array:
    """Palm-frame ellipsoid point closest to (or deepest past) a plane of normal ``n``.

    ``n`` points from the plane toward the object; the point is the one whose outward normal
    is ``-n``: ``x_O + R_O support_point(radii, -R_O^T n)``, the contact point of a flat plate
    (docs/design.md, "Contact kinematics"). Scale of ``n`` irrelevant.

    Shapes: ``radii (*, 3), x_O (*, 3), R_O (*, 3, 3), plane_normal (*, 3) -> (*, 3)``.
    """
    n_obj = _matvec(jnp.swapaxes(R_O, -1, -2), plane_normal)
    return x_O + _matvec(R_O, support_point(radii, -n_obj))


CLOSEST_POINT_ITERATIONS = 16  # Newton steps of :func:`closest_point` (docs/kernels.md)


def closest_point(
    radii: jax.Array, y: jax.Array, iterations: int = CLOSEST_POINT_ITERATIONS
) -> jax.Array:
    """The surface point nearest ``y`` (object frame), for ``y`` outside or on the surface.

    The nearest point is ``p = A^2 y / (A^2 + t)`` (componentwise) at the root ``t >= 0`` of
    ``g(t) = sum (a_i y_i / (a_i^2 + t))^2 - 1``, which is convex and decreasing for ``t > -a_min^2``;
    Newton's method from ``t = 0`` climbs to the root monotonically for a point outside
    (``g(0) > 0``); ``iterations`` steps, unrolled (docs/kernels.md, "The round tip's contact").
    For a point inside (a penetrating tip) the same steps give the point of the level-set
    normal through ``y``, ``t`` kept above ``-a_min^2``: approximate, used only to report the
    penetration. The outward normal at ``p`` is along ``y - p``.

    Shapes: ``radii (*, 3), y (*, 3) -> (*, 3)``.
    """
    a2 = jnp.square(radii)
    floor = -0.9 * jnp.min(a2, axis=-1)
    ay2 = jnp.square(radii * y)
    t = jnp.zeros_like(y[..., 0])
    for _ in range(iterations):
        d = a2 + t[..., None]
        g = jnp.sum(ay2 / jnp.square(d), axis=-1) - 1.0
        dg = -2.0 * jnp.sum(ay2 / (d * jnp.square(d)), axis=-1)  # < 0 unless y = 0
        step = jnp.where(dg < 0, g / jnp.where(dg < 0, dg, -1.0), 0.0)
        t = jnp.maximum(t - step, floor)
    return a2 * y / (a2 + t[..., None])


def shape_operator(radii: jax.Array, p: jax.Array) -> jax.Array:
    """The surface's shape operator (Weingarten map) at the surface point ``p`` (object frame):
    ``S = P A^-2 P / |A^-2 p|`` with ``P = I - n n^T``, ``n`` the outward normal, a symmetric
    (3, 3) map of tangent vectors whose eigenvalues on the tangent plane are the principal
    curvatures (positive: convex) and whose ``n`` direction is 0; ``d n = S d p`` along the
    surface (Montana's curvature form K of the object).

    Shapes: ``radii (*, 3), p (*, 3) -> (*, 3, 3)``.
    """
    grad = p / jnp.square(radii)
    norm = _safe_sqrt(jnp.sum(jnp.square(grad), axis=-1))[..., None, None]
    n = _safe_normalize(grad)
    P = jnp.eye(3, dtype=p.dtype) - n[..., :, None] * n[..., None, :]
    H = (1.0 / jnp.square(radii))[..., None, :] * jnp.eye(3, dtype=p.dtype)
    return P @ H @ P / jnp.where(norm > 0, norm, 1.0)
