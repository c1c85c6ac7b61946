"""A solid superellipsoid: ``|x/a|^e + |y/b|^e + |z/c|^e <= 1`` with ``radii = (a, b, c)`` and
exponent ``e >= 2`` (docs/design.md, "Objects beyond ellipsoids"; the derivations:
docs/kernels.md, "The superellipsoid").

``e = 2`` is the ellipsoid of :mod:`jaxmanip.kernels.ellipsoid`; a larger ``e`` flattens the
faces and rounds the edges toward a box (at ``e = 4`` a cube's faces are nearly flat over half
their width). The surface is smooth and strictly convex for every finite ``e``, so the nearest
point to a round fingertip's centre is unique; its curvature vanishes at the face centres, where
a flat plate's contact point is not a smooth function of the plate's normal (plates plan on
ellipsoids only: :func:`jaxmanip.config` refuses the pair).

Object frame as for the ellipsoid (origin at the mass centre, axes along the semi-axes); the
exponent ``e`` is a Python float (static: it picks the formulas and never traces). Pure,
jittable, vmappable kernels computing in their inputs' dtype and broadcasting over leading axes
``*``; powers of ``|u|`` are guarded so that values and gradients stay finite at ``u = 0``.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
from jax.scipy.special import gammaln

from .linalg import safe_normalize

__all__ = [
    "closest_point",
    "inertia",
    "level",
    "mesh",
    "outward_normal",
    "second_moment",
    "shape_operator",
    "support_point",
    "support_reach",
    "surface_point",
    "volume",
]

CLOSEST_POINT_ITERATIONS = 32  # Newton steps of :func:`closest_point` (docs/kernels.md)


def _pow_abs(u: jax.Array, k: float) -> jax.Array:
    """``|u|^k`` for ``k > 0``, 0 at ``u = 0`` with a finite gradient there (double where)."""
    nz = u != 0
    au = jnp.abs(jnp.where(nz, u, jnp.ones_like(u)))
    return jnp.where(nz, jnp.exp(k * jnp.log(au)), jnp.zeros_like(u))


def _scale(u: jax.Array) -> jax.Array:
    """``max_i |u_i|`` (*, 1), 1 where ``u = 0``: the factor that keeps ``|u|^e`` in range."""
    m = jnp.max(jnp.abs(u), axis=-1, keepdims=True)
    return jnp.where(m > 0, m, jnp.ones_like(m))


def level(radii: jax.Array, e: float, p: jax.Array) -> jax.Array:
    """``(sum |p_i / a_i|^e)^(1/e)``: 1 on the surface, < 1 inside, > 1 outside; homogeneous of
    degree 1 in ``p`` like the ellipsoid's ``|A^-1 p|`` (0 at ``p = 0``, gradient finite).

    Shapes: ``radii (*, 3), p (*, 3) -> (*,)``.
    """
    u = p / radii
    m = _scale(u)
    s = jnp.sum(_pow_abs(u / m, e), axis=-1)
    return jnp.where(s > 0, m[..., 0] * jnp.exp(jnp.log(jnp.where(s > 0, s, 1.0)) / e), 0.0)


def _gradient(radii: jax.Array, e: float, p: jax.Array) -> jax.Array:
    """``grad F`` of ``F(p) = sum |p_i / a_i|^e`` (*, 3): ``e sgn(u_i) |u_i|^(e-1) / a_i``."""
    u = p / radii
    return e * jnp.sign(u) * _pow_abs(u, e - 1.0) / radii


def _hessian_diagonal(radii: jax.Array, e: float, p: jax.Array) -> jax.Array:
    """The diagonal (*, 3) of ``F``'s Hessian (``F`` is separable): ``e (e-1) |u_i|^(e-2) / a_i^2``."""
    u = p / radii
    return (
        e * (e - 1.0) * _pow_abs(u, e - 2.0) / jnp.square(radii)
        if e > 2
        else jnp.broadcast_to(e * (e - 1.0) / jnp.square(radii), p.shape)
    )


def outward_normal(radii: jax.Array, e: float, p: jax.Array) -> jax.Array:
    """Unit outward normal at the surface point ``p`` (object frame): ``grad F / |grad F|``, the
    normal of the level set through ``p`` off the surface; ``0`` at ``p = 0``.

    Shapes: ``radii (*, 3), p (*, 3) -> (*, 3)``.
    """
    u = p / radii
    m = _scale(u)  # grad F / m^(e-1): the same direction, in range
    return safe_normalize(jnp.sign(u) * _pow_abs(u / m, e - 1.0) / radii)


def surface_point(
    radii: jax.Array, e: float, azimuth: jax.Array, elevation: jax.Array
) -> jax.Array:
    """The superquadric parametrisation ``a sgn(c_el c_az) |c_el c_az|^(2/e)``, ``b sgn(c_el s_az)
    |c_el s_az|^(2/e)``, ``c sgn(s_el) |s_el|^(2/e)``: the ellipsoid's
    :func:`jaxmanip.kernels.ellipsoid.surface_point` at ``e = 2``. Angles in radians.

    Shapes: ``radii (*, 3), azimuth (*,), elevation (*,) -> (*, 3)``.
    """
    ce = jnp.cos(elevation)
    w = jnp.stack([ce * jnp.cos(azimuth), ce * jnp.sin(azimuth), jnp.sin(elevation)], axis=-1)
    return radii * jnp.sign(w) * _pow_abs(w, 2.0 / e)


def support_reach(radii: jax.Array, e: float, n: jax.Array) -> jax.Array:
    """``max over the body of n . p`` (*,): the dual norm ``|a o n|_q``, ``1/q + 1/e = 1``
    (Hoelder's inequality, attained at :func:`support_point`); any scale of ``n``.

    Shapes: ``radii (*, 3), n (*, 3) -> (*,)``.
    """
    q = e / (e - 1.0)
    w = radii * n
    m = _scale(w)
    s = jnp.sum(_pow_abs(w / m, q), axis=-1)
    return jnp.where(s > 0, m[..., 0] * jnp.exp(jnp.log(jnp.where(s > 0, s, 1.0)) / q), 0.0)


def support_point(radii: jax.Array, e: float, n: jax.Array) -> jax.Array:
    """The surface point whose outward normal is along ``n`` (object frame): ``p_i = a_i sgn(w_i)
    |w_i|^(q-1) / |w|_q^(q-1)``, ``w = a o n``; invariant to the scale of ``n``, 0 at ``n = 0``.

    Shapes: ``radii (*, 3), n (*, 3) -> (*, 3)``.
    """
    q = e / (e - 1.0)
    w = radii * n
    h = support_reach(jnp.ones_like(radii), e, w)[..., None]
    wn = w / jnp.where(h > 0, h, 1.0)
    return radii * jnp.sign(wn) * _pow_abs(wn, q - 1.0)


def closest_point(
    radii: jax.Array, e: float, y: jax.Array, iterations: int = CLOSEST_POINT_ITERATIONS
) -> jax.Array:
    """The surface point nearest ``y`` (object frame), for ``y`` outside or on the surface.

    Newton's method on the optimality conditions ``p - y + lam grad F(p) = 0``, ``F(p) = 1``
    (``lam >= 0`` outside), from the radial projection ``y / level(y)``; ``F``'s Hessian is
    diagonal, so a step is a few divisions (docs/kernels.md, "The superellipsoid");
    ``iterations`` steps (a ``fori_loop``), ``lam`` kept >= 0 (so ``I + lam H`` stays positive
    definite) and every step cut to a quarter of the smallest semi-axis; the last iterate is
    scaled onto the surface, and is NaN where its tangential residual exceeds ``sqrt(eps)`` times
    the largest semi-axis. For ``y`` inside (a penetrating tip) the radial projection is returned:
    approximate, used only to report the penetration. Derivatives (in ``y`` and ``radii``) by
    the implicit function theorem on the same conditions, not through the iterations.

    Shapes: ``radii (*, 3), y (*, 3) -> (*, 3)``.
    """
    return _closest(float(e), int(iterations), radii, y)


def _radial(radii, e, y):
    lvl = level(radii, e, y)[..., None]
    return y / jnp.where(lvl > 0, lvl, 1.0), lvl


def _multiplier(radii, e, p, y):
    """``lam`` of the optimality conditions at ``p``: ``(y - p) . g / |g|^2`` (>= 0 outside)."""
    g = _gradient(radii, e, p)
    tiny = jnp.finfo(y.dtype).tiny
    return jnp.maximum(jnp.sum((y - p) * g, -1) / jnp.maximum(jnp.sum(g * g, -1), tiny), 0.0)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _closest(e: float, iterations: int, radii, y):
    x, lvl = _radial(radii, e, y)
    cap = 0.25 * jnp.min(radii, axis=-1, keepdims=True)

    def step(_, carry):
        p, lam = carry
        g = _gradient(radii, e, p)
        M = 1.0 + lam[..., None] * _hessian_diagonal(radii, e, p)
        r1 = p - y + lam[..., None] * g
        r2 = jnp.sum(_pow_abs(p / radii, e), -1) - 1.0
        dlam = (r2 - jnp.sum(g * r1 / M, -1)) / jnp.sum(g * g / M, -1)
        dp = -(r1 + g * dlam[..., None]) / M
        size = jnp.sqrt(jnp.sum(dp * dp, -1, keepdims=True))
        cut = jnp.where(size > cap, cap / jnp.where(size > cap, size, 1.0), 1.0)
        return p + cut * dp, jnp.maximum(lam + cut[..., 0] * dlam, 0.0)

    p, _ = jax.lax.fori_loop(0, iterations, step, (x, _multiplier(radii, e, x, y)))
    lp = level(radii, e, p)[..., None]
    p = p / jnp.where(lp > 0, lp, 1.0)
    # unconverged (never seen over the configs' range, docs/kernels.md): NaN, so that no check
    # passes it; the residual is the tangential part of y - p, 0 at the nearest point
    n = outward_normal(radii, e, p)
    d = y - p
    res = jnp.sqrt(jnp.sum(jnp.square(d - jnp.sum(d * n, -1, keepdims=True) * n), -1))
    tol = jnp.sqrt(jnp.finfo(y.dtype).eps) * jnp.max(radii, axis=-1)
    p = jnp.where((res <= tol)[..., None], p, jnp.nan)
    return jnp.where(lvl < 1.0, x, p)


@_closest.defjvp
def _closest_jvp(e, iterations, primals, tangents):
    """Outside: ``[[I + lam H, g], [g^T, 0]] [dp; dlam] = [dy - lam dg_a; -dF_a]`` (``dg_a``,
    ``dF_a``: the changes of ``grad F`` and ``F`` at fixed ``p`` with the semi-axes), solved
    as a Newton step is (``H`` diagonal); inside: the radial projection's derivative."""
    radii, y = primals
    da, dy = tangents
    p = _closest(e, iterations, radii, y)
    lam = _multiplier(radii, e, p, y)[..., None]

    def at_p(a):
        return _gradient(a, e, p), jnp.sum(_pow_abs(p / a, e), -1)

    (g, _), (dg_a, dF_a) = jax.jvp(at_p, (radii,), (da,))
    M = 1.0 + lam * _hessian_diagonal(radii, e, p)
    b = dy - lam * dg_a
    dlam = (jnp.sum(g * b / M, -1) + dF_a) / jnp.sum(g * g / M, -1)
    dp = (b - g * dlam[..., None]) / M
    (x, lvl), (dx, _) = jax.jvp(lambda a, v: _radial(a, e, v), (radii, y), (da, dy))
    return p, jnp.where(lvl < 1.0, dx, dp)


def shape_operator(radii: jax.Array, e: float, p: jax.Array) -> jax.Array:
    """The shape operator at the surface point ``p`` (object frame): ``S = P H P / |grad F|``,
    ``H`` the (diagonal) Hessian of ``F``, ``P = I - n n^T``; symmetric, its tangent eigenvalues
    the principal curvatures (0 at a face centre when ``e > 2``), ``S n = 0``.

    Shapes: ``radii (*, 3), p (*, 3) -> (*, 3, 3)``.
    """
    g = _gradient(radii, e, p)
    norm = jnp.sqrt(jnp.sum(g * g, -1))[..., None, None]
    n = safe_normalize(g)
    P = jnp.eye(3, dtype=p.dtype) - n[..., :, None] * n[..., None, :]
    H = _hessian_diagonal(radii, e, p)[..., None, :] * jnp.eye(3, dtype=p.dtype)
    return P @ H @ P / jnp.where(norm > 0, norm, 1.0)


def second_moment(e: float) -> float:
    """``<u_1^2>`` over the unit solid ``sum |u_i|^e <= 1`` (Dirichlet's integral):
    ``Gamma(3/e) Gamma(1 + 3/e) / (Gamma(1/e) Gamma(1 + 5/e))``; 1/5 at ``e = 2``."""
    lg = math.lgamma
    return math.exp(lg(3.0 / e) + lg(1.0 + 3.0 / e) - lg(1.0 / e) - lg(1.0 + 5.0 / e))


def volume(radii: jax.Array, e: float) -> jax.Array:
    """``8 a b c Gamma(1 + 1/e)^3 / Gamma(1 + 3/e)`` (*,); ``4/3 pi a b c`` at ``e = 2``."""
    k = jnp.exp(3.0 * gammaln(1.0 + 1.0 / e) - gammaln(1.0 + 3.0 / e))
    return 8.0 * jnp.prod(radii, axis=-1) * k.astype(radii.dtype)


def inertia(radii: jax.Array, e: float, mass: jax.Array | float) -> jax.Array:
    """Body-frame inertia about the mass centre of the uniform solid (eq. 10's I):
    ``I = m k diag(b^2 + c^2, a^2 + c^2, a^2 + b^2)``, ``k`` = :func:`second_moment`.

    Shapes: ``radii (*, 3), mass scalar or (*,) -> (*, 3, 3)``.
    """
    r2 = jnp.square(radii)
    diag = jnp.stack(
        [r2[..., 1] + r2[..., 2], r2[..., 0] + r2[..., 2], r2[..., 0] + r2[..., 1]], axis=-1
    )
    m = jnp.asarray(mass, dtype=diag.dtype)
    diag = (m * second_moment(e))[..., None] * diag
    return diag[..., :, None] * jnp.eye(3, dtype=diag.dtype)


def mesh(radii, e: float, rings: int = 24, sectors: int = 48):
    """A closed triangle mesh of the surface (numpy, for MuJoCo and the views): vertices
    ``(2 + (rings - 1) sectors, 3)`` at :func:`surface_point` of a latitude-longitude grid (the
    superquadric angles crowd the vertices toward the rounded edges), the two poles, and
    faces ``(2 sectors (rings - 1), 3)`` of vertex indices, counter-clockwise seen from outside.
    """
    import numpy as np

    el = np.linspace(-np.pi / 2, np.pi / 2, rings + 1)[1:-1]
    az = np.linspace(0.0, 2 * np.pi, sectors, endpoint=False)
    A, E = np.meshgrid(az, el)
    ce = np.cos(E.ravel())
    w = np.stack([ce * np.cos(A.ravel()), ce * np.sin(A.ravel()), np.sin(E.ravel())], -1)
    ring = np.asarray(radii, np.float64) * np.sign(w) * np.abs(w) ** (2.0 / e)  # surface_point
    verts = np.concatenate([[[0.0, 0.0, -radii[2]]], ring, [[0.0, 0.0, radii[2]]]])
    faces = []
    idx = lambda i, j: 1 + i * sectors + (j % sectors)  # noqa: E731
    top = len(verts) - 1
    for j in range(sectors):
        faces.append((0, idx(0, j + 1), idx(0, j)))
        faces.append((top, idx(rings - 2, j), idx(rings - 2, j + 1)))
        for i in range(rings - 2):
            faces.append((idx(i, j), idx(i, j + 1), idx(i + 1, j + 1)))
            faces.append((idx(i, j), idx(i + 1, j + 1), idx(i + 1, j)))
    return verts, np.asarray(faces, dtype=np.int64)
