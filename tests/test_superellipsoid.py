"""The superellipsoid object (jaxmanip.kernels.superellipsoid), its dispatch (kernels/shape.py)
and round fingertips on it (kernels/fingertip.py); docs/design.md, "Objects beyond ellipsoids".

Oracles: the ellipsoid's kernels at exponent 2 (to rounding; bit for bit through
``ObjectShape``); the gauge ``(sum |p_i / a_i|^e)^(1/e)``, its gradient (jax.grad of an
independent ``F``), the superquadric parametrisation and Goldman's Gaussian curvature of an
implicit surface, all written here in numpy; direct minimisation of the distance over the
surface (scipy, in a chart of the unit sphere mapped radially onto the surface: independent of
the kernel's Lagrange-multiplier Newton); the exact nearest point of a point built along a
surface normal (a convex body's projection); central finite differences; quadrature of the
solid's slices (scipy) and a midpoint grid of its (x, y) columns; dense samples of the surface;
forward-mode autodiff of the cap coordinates; Montana's contact kinematics for a sphere rolling
on the object (the Allegro hand of tests/test_fingertip.py).
"""

from __future__ import annotations

import functools
import math

import hypothesis.extra.numpy as hnp
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate
from scipy.optimize import least_squares, root
from scipy.spatial.transform import Rotation
from test_fingertip import (
    MODEL,
    RADII,
    _near_grasp,
    _rates,
    _skew,
    _tips,
    _uv_jacobians,
    assert_rolls_by_montana,
    tangent_basis,
)

from jaxmanip.kernels import ellipsoid, fingertip, shape
from jaxmanip.kernels import superellipsoid as se
from jaxmanip.kernels.contact import contact_state
from jaxmanip.kernels.shape import ObjectShape

seeds = st.integers(0, 2**32 - 1)
exponents = st.floats(2.0, 10.0)
exponents_above_two = st.floats(2.0, 10.0, exclude_min=True)
# For the tests whose kernels compile once per exponent (the static e: seconds each), a few
# exponents across the range, each compiled once per session, and the geometry drawn freely.
compiled_exponents = st.sampled_from([2.0, 3.5, 10.0])
compiled_exponents_above_two = st.sampled_from([3.0, 10.0])
# semi-axes 0.01-0.08 m each, the longest at most 4 times the shortest
radii_st = hnp.arrays(np.float64, 3, elements=st.floats(0.01, 0.08)).map(
    lambda r: np.maximum(r, r.max() / 4)
)

# jitted kernels (the exponent static: one compile per exponent)
_closest = jax.jit(se.closest_point, static_argnums=1)
_sphere = jax.jit(fingertip.sphere_contacts)


# ----------------------------------------------------------------------------- numpy oracles


def np_level(radii, e, p) -> np.ndarray:
    """``(sum |p_i / a_i|^e)^(1/e)`` (*,), scaled by ``max |p_i / a_i|`` to stay in range."""
    u = np.abs(np.asarray(p, float) / radii)
    m = u.max(-1, keepdims=True)
    m = np.where(m > 0, m, 1.0)
    return m[..., 0] * np.sum((u / m) ** e, -1) ** (1.0 / e)


def np_grad_level(radii, e, p) -> np.ndarray:
    """grad of :func:`np_level` (*, 3): ``L^(1-e) sgn(u) |u|^(e-1) / a``, ``u = p / a``."""
    u = np.asarray(p, float) / radii
    L = np_level(radii, e, p)[..., None]
    return np.sign(u) * np.abs(u / L) ** (e - 1.0) / radii


def np_normal(radii, e, p) -> np.ndarray:
    """Unit outward normal (*, 3): the normalised gradient of the gauge."""
    g = np_grad_level(radii, e, p)
    return g / np.linalg.norm(g, axis=-1, keepdims=True)


def np_surface(radii, e, az, el) -> np.ndarray:
    """The superquadric surface point (*, 3): ``a_i sgn(w_i) |w_i|^(2/e)``, ``w`` the unit
    sphere's point at (az, el)."""
    az, el = np.asarray(az, float), np.asarray(el, float)
    w = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
    return np.asarray(radii) * np.sign(w) * np.abs(w) ** (2.0 / e)


def unit_vectors(rng, n) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


_AZ, _EL = np.meshgrid(np.linspace(-np.pi, np.pi, 121), np.linspace(-np.pi / 2, np.pi / 2, 61))
_SPHERE = np.stack([np.cos(_EL) * np.cos(_AZ), np.cos(_EL) * np.sin(_AZ), np.sin(_EL)], -1).reshape(
    -1, 3
)


def nearest_on_superellipsoid(radii, e, y, R=None, x=None, starts=3):
    """``(point (3,), distance)``: the surface point nearest ``y`` (3,) of the superellipsoid
    posed at ``(x, R)`` (default the object frame), by direct minimisation of the distance: the
    unit sphere's directions ``s`` mapped radially onto the surface, ``x + R s / L(s)`` (a
    smooth chart of the convex surface, no parametrisation singularity at the faces), from the
    ``starts`` nearest of a 121 x 61 grid, each refined in a tangent chart of the sphere
    (Levenberg-Marquardt on the residual with its analytic Jacobian, polished by a root of the
    squared distance's gradient), the chart re-centred once. For ``y`` outside or on the
    surface."""
    radii, y = np.asarray(radii, float), np.asarray(y, float)
    R = np.eye(3) if R is None else np.asarray(R, float)
    x = np.zeros(3) if x is None else np.asarray(x, float)
    P = x + (_SPHERE / np_level(radii, e, _SPHERE)[:, None]) @ R.T
    best = None
    for i in np.argsort(np.sum((P - y) ** 2, -1))[:starts]:
        s = _SPHERE[i]
        for _ in range(2):
            s = _refine(radii, e, y, R, x, s)
        p = x + R @ (s / np_level(radii, e, s))
        dist = float(np.linalg.norm(p - y))
        if best is None or dist < best[1]:
            best = (p, dist)
    return best


def _refine(radii, e, y, R, x, s0):
    t1 = np.cross(s0, [1.0, 0.0, 0.0] if abs(s0[0]) < 0.9 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    T = np.stack([t1, np.cross(s0, t1)], axis=1)

    def res(a):
        s = s0 + T @ a
        return x + R @ (s / np_level(radii, e, s)) - y

    def jac(a):
        s = s0 + T @ a
        L = np_level(radii, e, s)
        return R @ ((np.eye(3) / L - np.outer(s, np_grad_level(radii, e, s)) / L**2) @ T)

    sol = least_squares(res, np.zeros(2), jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    sol = root(lambda a: jac(a).T @ res(a), sol.x, method="hybr", options={"xtol": 1e-15})
    s = s0 + T @ sol.x
    return s / np.linalg.norm(s)


def _special_angles():
    """(az, el) of the vertices (face centres), edge midpoints and corners' directions."""
    az = np.arange(8) * np.pi / 4
    el = np.array([-np.pi / 2, -np.pi / 4, 0.0, np.pi / 4, np.pi / 2])
    A, E = np.meshgrid(az, el)
    return A.ravel(), E.ravel()


def _surface_batch(rng, radii, e, n):
    """n random surface points and the special ones (face centres, edges, corners)."""
    sa, sel = _special_angles()
    az = np.concatenate([sa, rng.uniform(-np.pi, np.pi, n)])
    el = np.concatenate([sel, rng.uniform(-np.pi / 2, np.pi / 2, n)])
    return np_surface(radii, e, az, el)


# ----------------------------------------------------------------------------- 1. e = 2


@given(radii=radii_st, seed=seeds)
def test_exponent_two_reduces_to_the_ellipsoid(radii, seed):
    """At e = 2 the superellipsoid kernels equal kernels/ellipsoid.py's closed forms to
    rounding: level, outward_normal, surface_point, support_point, shape_operator, inertia,
    closest_point (outside points 0-3 cm off the surface), support_reach = |a o n| and the
    volume 4/3 pi a b c."""
    rng = np.random.default_rng(seed)
    r = jnp.asarray(radii)
    az, el = rng.uniform(-np.pi, np.pi, 64), rng.uniform(-np.pi / 2, np.pi / 2, 64)
    P = jnp.asarray(ellipsoid.surface_point(r, jnp.asarray(az), jnp.asarray(el)))
    Q = jnp.asarray(rng.normal(size=(64, 3)) * 0.05)
    n = jnp.asarray(unit_vectors(rng, 64))
    R = radii.max()
    np.testing.assert_allclose(
        se.surface_point(r, 2.0, jnp.asarray(az), jnp.asarray(el)), P, rtol=0, atol=1e-15 * R
    )
    np.testing.assert_allclose(se.level(r, 2.0, Q), ellipsoid.level(r, Q), rtol=1e-13)
    np.testing.assert_allclose(
        se.outward_normal(r, 2.0, Q), ellipsoid.outward_normal(r, Q), rtol=0, atol=1e-14
    )
    np.testing.assert_allclose(
        se.support_point(r, 2.0, n), ellipsoid.support_point(r, n), rtol=0, atol=1e-14 * R
    )
    np.testing.assert_allclose(
        se.support_reach(r, 2.0, n), np.linalg.norm(radii * np.asarray(n), axis=-1), rtol=1e-13
    )
    S_ref = np.asarray(ellipsoid.shape_operator(r, P))
    np.testing.assert_allclose(
        se.shape_operator(r, 2.0, P), S_ref, rtol=0, atol=1e-12 * np.abs(S_ref).max()
    )
    np.testing.assert_allclose(se.inertia(r, 2.0, 0.3), ellipsoid.inertia(r, 0.3), rtol=1e-14)
    np.testing.assert_allclose(se.volume(r, 2.0), 4 / 3 * np.pi * np.prod(radii), rtol=1e-14)
    d = rng.uniform(0.0, 0.03, 64)[:, None]
    y = P + d * ellipsoid.outward_normal(r, P)
    np.testing.assert_allclose(
        _closest(r, 2.0, y), ellipsoid.closest_point(r, y), rtol=0, atol=1e-12 * R
    )


@jax.jit
def _shape_calls(obj, P, Q, n, az, el):
    """shape.*'s kernels on ``obj`` (jitted, as the planners call them)."""
    return (
        shape.level(obj, Q),
        shape.outward_normal(obj, Q),
        shape.surface_point(obj, az, el),
        shape.closest_point(obj, Q),
        shape.shape_operator(obj, P),
        shape.support_reach(obj, n),
        shape.inertia(obj, 0.3),
    )


@jax.jit
def _ellipsoid_calls(r, P, Q, n, az, el):
    return (
        ellipsoid.level(r, Q),
        ellipsoid.outward_normal(r, Q),
        ellipsoid.surface_point(r, az, el),
        ellipsoid.closest_point(r, Q),
        ellipsoid.shape_operator(r, P),
        jnp.sqrt(jnp.sum(jnp.square(r * n), -1)),
        ellipsoid.inertia(r, 0.3),
    )


@functools.partial(jax.jit, static_argnums=1)
def _superellipsoid_calls(r, e, P, Q, n, az, el):
    return (
        se.level(r, e, Q),
        se.outward_normal(r, e, Q),
        se.surface_point(r, e, az, el),
        se.closest_point(r, e, Q),
        se.shape_operator(r, e, P),
        se.support_reach(r, e, n),
        se.inertia(r, e, 0.3),
    )


@jax.jit
def _tip_calls(obj, x_O, R_O, c, R_tip, r, dc, w_tip, vel, om):
    point, frame, gap, uv = fingertip.sphere_contacts(obj, x_O, R_O, c, R_tip, r)
    rates = fingertip.cap_coordinate_rates(
        obj, x_O, R_O, c, R_tip, r, point, frame[:, :, 2], dc, w_tip, vel, om
    )
    return point, frame, gap, uv, rates


@settings(max_examples=10)
@given(radii=radii_st, seed=seeds)
def test_object_shape_dispatch_is_bit_identical(radii, seed):
    """shape.ObjectShape(radii, 2.0) (also exponent 2, the default, or a bare radii array)
    runs the ellipsoid's kernels bit for bit, jitted as the planners run them (level, normal,
    surface point, nearest point, shape operator, |a o n|, inertia), and so do sphere_contacts
    and cap_coordinate_rates; another exponent (3.7) runs the superellipsoid's kernels of
    that exponent."""
    rng = np.random.default_rng(seed)
    r = jnp.asarray(radii)
    az = jnp.asarray(rng.uniform(-np.pi, np.pi, 16))
    el = jnp.asarray(rng.uniform(-np.pi / 2, np.pi / 2, 16))
    P = ellipsoid.surface_point(r, az, el)
    Q = P * jnp.asarray(rng.uniform(1.0, 2.0, (16, 1)))
    n = jnp.asarray(unit_vectors(rng, 16))
    want = _ellipsoid_calls(r, P, Q, n, az, el)
    for obj in (ObjectShape(r, 2.0), ObjectShape(r), ObjectShape(r, 2), r):
        for got, ref in zip(_shape_calls(obj, P, Q, n, az, el), want, strict=True):
            np.testing.assert_array_equal(got, ref)
    e = 3.7
    Pe = se.surface_point(r, e, az, el)
    want = _superellipsoid_calls(r, e, Pe, Q, n, az, el)
    for got, ref in zip(_shape_calls(ObjectShape(r, e), Pe, Q, n, az, el), want, strict=True):
        np.testing.assert_array_equal(got, ref)
    F, K = 3, 2
    args = (
        jnp.asarray(rng.uniform(-0.1, 0.1, 3)),
        jnp.asarray(Rotation.random(random_state=rng).as_matrix()),
        jnp.asarray(rng.uniform(-0.2, 0.2, (F, 3))),
        jnp.asarray(Rotation.random(F, random_state=rng).as_matrix()),
        jnp.asarray(rng.uniform(0.005, 0.02, F)),
        jnp.asarray(rng.normal(size=(F, K, 3))),
        jnp.asarray(rng.normal(size=(F, K, 3))),
        jnp.asarray(rng.normal(size=(K, 3))),
        jnp.asarray(rng.normal(size=(K, 3))),
    )
    for got, ref in zip(_tip_calls(ObjectShape(r, 2.0), *args), _tip_calls(r, *args), strict=True):
        np.testing.assert_array_equal(got, ref)


# ----------------------------------------------------------------------------- 2. level, normal


@given(radii=radii_st, e=exponents, seed=seeds)
def test_surface_point_is_the_superquadric_parametrisation(radii, e, seed):
    """surface_point equals the superquadric parametrisation a_i sgn(w_i) |w_i|^(2/e) (numpy),
    lies in the octant of the sphere's direction w(az, el), is the vertex a_i on each axis, and
    is the ellipsoid's surface_point at e = 2."""
    rng = np.random.default_rng(seed)
    r = jnp.asarray(radii)
    az, el = _special_angles()
    az = np.concatenate([az, rng.uniform(-np.pi, np.pi, 64)])
    el = np.concatenate([el, rng.uniform(-np.pi / 2, np.pi / 2, 64)])
    P = np.asarray(se.surface_point(r, e, jnp.asarray(az), jnp.asarray(el)))
    np.testing.assert_allclose(P, np_surface(radii, e, az, el), rtol=0, atol=1e-15 * radii.max())
    w = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
    big = np.abs(w) > 1e-12
    np.testing.assert_array_equal(np.sign(P)[big], np.sign(w)[big])
    np.testing.assert_allclose(np_level(radii, e, P), 1.0, rtol=0, atol=1e-14)
    vertices = se.surface_point(r, e, jnp.asarray([0.0, np.pi / 2, np.pi, 0.0]),
                                jnp.asarray([0.0, 0.0, 0.0, -np.pi / 2]))  # fmt: skip
    # (cos(pi/2), sin(pi) are ~1e-16, not 0: raised to 2/e, ~1e-16^(2/e) of the radius)
    np.testing.assert_allclose(
        vertices, [[radii[0], 0, 0], [0, radii[1], 0], [-radii[0], 0, 0], [0, 0, -radii[2]]],
        rtol=0, atol=1.3e-16 ** (2 / e) * radii.max(),
    )  # fmt: skip
    np.testing.assert_allclose(
        se.surface_point(r, 2.0, jnp.asarray(az), jnp.asarray(el)),
        ellipsoid.surface_point(r, jnp.asarray(az), jnp.asarray(el)),
        rtol=0, atol=1e-15 * radii.max(),
    )  # fmt: skip


@settings(max_examples=10)
@given(radii=radii_st, e=exponents, seed=seeds)
def test_level_is_the_gauge(radii, e, seed):
    """level equals (sum |p_i/a_i|^e)^(1/e) (numpy); it is 1 at surface_point and at
    support_point, homogeneous of degree 1 (level(t p) = t level(p)), < 1 inside and > 1
    outside; 0 at p = 0 with a finite gradient, its gradient the numpy one where components
    vanish."""
    rng = np.random.default_rng(seed)
    r, R = jnp.asarray(radii), radii.max()
    Q = rng.normal(size=(64, 3)) * 0.05
    Q[np.arange(8), rng.integers(0, 3, 8)] = 0.0  # some components exactly 0
    np.testing.assert_allclose(se.level(r, e, jnp.asarray(Q)), np_level(radii, e, Q), rtol=1e-13)
    az, el = rng.uniform(-np.pi, np.pi, 64), rng.uniform(-np.pi / 2, np.pi / 2, 64)
    P = se.surface_point(r, e, jnp.asarray(az), jnp.asarray(el))
    np.testing.assert_allclose(se.level(r, e, P), 1.0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(np_level(radii, e, np.asarray(P)), 1.0, rtol=0, atol=1e-14)
    sp = se.support_point(r, e, jnp.asarray(unit_vectors(rng, 64)))
    np.testing.assert_allclose(se.level(r, e, sp), 1.0, rtol=0, atol=1e-14)
    t = rng.uniform(0.0, 5.0, (64, 1))
    np.testing.assert_allclose(
        se.level(r, e, jnp.asarray(t * Q)), t[:, 0] * se.level(r, e, jnp.asarray(Q)), rtol=1e-13
    )
    s = rng.uniform(0.01, 0.999, (64, 1))
    assert np.all(np.asarray(se.level(r, e, s * P)) < 1.0)
    assert np.all(np.asarray(se.level(r, e, P / s)) > 1.0)
    z = jnp.zeros(3)
    assert float(se.level(r, e, z)) == 0.0
    Q[8] = [0.0, 0.02, 0.0]
    gl = np.asarray(jax.vmap(jax.grad(lambda p: se.level(r, e, p)))(jnp.asarray(Q)))
    np.testing.assert_allclose(gl, np_grad_level(radii, e, Q), rtol=1e-12, atol=1e-12 / R)
    assert np.all(np.isfinite(jax.grad(lambda p: se.level(r, e, p))(z)))


@given(radii=radii_st, e=exponents, seed=seeds)
def test_outward_normal_is_the_normalised_gradient(radii, e, seed):
    """outward_normal equals jax.grad of an independent F(p) = sum |p_i/a_i|^e, normalised, at
    surface points and off the surface; unit, outward (n . p > 0), constant along rays (degree
    0), and 0 at p = 0."""
    rng = np.random.default_rng(seed)
    r = jnp.asarray(radii)
    az, el = rng.uniform(-np.pi, np.pi, 64), rng.uniform(-np.pi / 2, np.pi / 2, 64)
    P = np_surface(radii, e, az, el)
    Q = np.concatenate([P, P * rng.uniform(0.2, 3.0, (64, 1))])
    gF = jax.vmap(jax.grad(lambda p: jnp.sum(jnp.abs(p / r) ** e)))(jnp.asarray(Q))
    ref = np.asarray(gF) / np.linalg.norm(gF, axis=-1, keepdims=True)
    n = np.asarray(se.outward_normal(r, e, jnp.asarray(Q)))
    np.testing.assert_allclose(n, ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(n, np_normal(radii, e, Q), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-15)
    assert np.all(np.sum(n * Q, -1) > 0)
    np.testing.assert_allclose(n[64:], n[:64], rtol=0, atol=1e-14)
    np.testing.assert_array_equal(se.outward_normal(r, e, jnp.zeros(3)), 0.0)


@given(radii=radii_st, e=exponents, seed=seeds, scale=st.floats(1e-3, 1e3))
def test_support_point_inverts_the_gauss_map(radii, e, seed, scale):
    """support_point(n) lies on the surface with outward normal n (the Gauss map's inverse),
    is invariant to the scale of n, and support_point(outward_normal(p)) = p on the surface;
    along an axis it is that axis' vertex."""
    rng = np.random.default_rng(seed)
    r = jnp.asarray(radii)
    n = unit_vectors(rng, 64)
    p = np.asarray(se.support_point(r, e, jnp.asarray(n)))
    R = radii.max()
    np.testing.assert_allclose(np_level(radii, e, p), 1.0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(np_normal(radii, e, p), n, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        se.support_point(r, e, jnp.asarray(scale * n)), p, rtol=0, atol=1e-15 * R
    )
    P = _surface_batch(rng, radii, e, 64)
    np.testing.assert_allclose(
        se.support_point(r, e, jnp.asarray(np_normal(radii, e, P))), P, rtol=0, atol=1e-13 * R
    )
    for i in range(3):
        np.testing.assert_allclose(
            se.support_point(r, e, jnp.eye(3)[i]), radii[i] * np.eye(3)[i], atol=1e-16
        )
    np.testing.assert_array_equal(se.support_point(r, e, jnp.zeros(3)), 0.0)


def _dense_surface(radii, e):
    """(2 x 240 x 480, 3) surface points: the superquadric grid (crowded toward the edges) and
    a sphere's latitude-longitude grid projected radially (spread over the faces)."""
    az, el = np.meshgrid(np.linspace(-np.pi, np.pi, 480), np.linspace(-np.pi / 2, np.pi / 2, 240))
    az, el = az.ravel(), el.ravel()
    s = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
    return np.concatenate([np_surface(radii, e, az, el), s / np_level(radii, e, s)[:, None]])


@settings(max_examples=15)
@given(radii=radii_st, e=exponents, seed=seeds)
def test_support_reach_is_the_max_of_n_dot_p(radii, e, seed):
    """support_reach(n) = max over the surface of n . p: no point of a dense sample of the
    surface (a 240 x 480 grid of the superquadric angles and a sphere's grid projected radially)
    exceeds it, the sample's best is within its resolution; it is n . support_point(n),
    Hoelder's |a o n|_q (numpy), positively homogeneous, and a_i along the axes."""
    rng = np.random.default_rng(seed)
    r = jnp.asarray(radii)
    n = unit_vectors(rng, 32)
    h = np.asarray(se.support_reach(r, e, jnp.asarray(n)))
    best = (_dense_surface(radii, e) @ n.T).max(0)
    R = radii.max()
    assert np.all(best <= h + 1e-15 * R)
    assert np.all(best >= h - 2e-4 * R), (h - best).max() / R
    sp = np.asarray(se.support_point(r, e, jnp.asarray(n)))
    np.testing.assert_allclose(np.sum(n * sp, -1), h, rtol=1e-14)
    q = e / (e - 1.0)
    np.testing.assert_allclose(h, np.sum(np.abs(radii * n) ** q, -1) ** (1 / q), rtol=1e-13)
    np.testing.assert_allclose(se.support_reach(r, e, jnp.asarray(7.5 * n)), 7.5 * h, rtol=1e-14)
    np.testing.assert_allclose(se.support_reach(r, e, -jnp.eye(3)), radii, rtol=1e-15)


# ----------------------------------------------------------------------------- 3. nearest point


@settings(max_examples=5)
@given(radii=radii_st, e=exponents, seed=seeds)
def test_closest_point_is_the_distance_minimiser(radii, e, seed):
    """closest_point(radii, e, y) for y outside, 0-3 cm off the surface in random directions:
    the minimiser of |p - y| over the surface (scipy in a radial chart, to rounding), on the
    surface (level 1), with y - p along the outward normal at p (the optimality condition)."""
    rng = np.random.default_rng(seed)
    s = unit_vectors(rng, 4)
    base = s / np_level(radii, e, s)[:, None]
    y = base + rng.uniform(0.0, 0.03, (4, 1)) * unit_vectors(rng, 4)
    y = np.where((np_level(radii, e, y) < 1.0)[:, None], 2 * base - y, y)  # reflect inside ones
    assert np.all(np_level(radii, e, y) >= 1.0 - 1e-15)
    p = np.asarray(_closest(jnp.asarray(radii), e, jnp.asarray(y)))
    tol = 1e-11 * radii.max()
    for i in range(4):
        ref, dist = nearest_on_superellipsoid(radii, e, y[i])
        np.testing.assert_allclose(p[i], ref, rtol=0, atol=tol)
        assert abs(np.linalg.norm(y[i] - p[i]) - dist) <= tol
    np.testing.assert_allclose(np_level(radii, e, p), 1.0, rtol=0, atol=1e-13)
    n, d = np_normal(radii, e, p), y - p
    np.testing.assert_allclose(np.cross(n, d), 0.0, rtol=0, atol=1e-12 * radii.max())
    assert np.all(np.sum(n * d, -1) >= -1e-15)


@settings(max_examples=8)
@given(radii=radii_st, e=exponents, seed=seeds)
def test_closest_point_of_points_along_normals_and_inside(radii, e, seed):
    """Over the domain (e in [2, 10], aspect <= 4, 0-3 cm off the surface; face centres,
    edges and corners included): y = p0 + d n(p0) has nearest point p0 (a convex body's
    projection, any d >= 0) to 1e-12 of the size, never NaN; a point inside, y = t p0 with
    0 < t < 1, gives the radial projection y / level(y) = p0."""
    rng = np.random.default_rng(seed)
    p0 = _surface_batch(rng, radii, e, 400)
    m = len(p0)
    d = np.concatenate([np.zeros(8), np.full(8, 0.03), rng.uniform(0.0, 0.03, m - 16)])
    y_out = p0 + d[:, None] * np_normal(radii, e, p0)
    y_in = p0 * rng.uniform(0.05, 0.999, (m, 1))
    p = np.asarray(_closest(jnp.asarray(radii), e, jnp.asarray(np.concatenate([y_out, y_in]))))
    assert not np.any(np.isnan(p)), y_out[np.isnan(p[:m]).any(-1)]
    tol = 1e-12 * radii.max()
    np.testing.assert_allclose(p[:m], p0, rtol=0, atol=tol)
    np.testing.assert_allclose(p[m:], p0, rtol=0, atol=tol)


@functools.partial(jax.jit, static_argnums=0)
def _closest_derivatives(e, a, y, A, Y):
    """jacfwd and jacrev of closest_point in (radii, y) at the points y (2, 3), and
    closest_point at the pairs (A (N, 3), Y (N, 3)) (the finite differences' points)."""
    return (
        jax.jacfwd(se.closest_point, argnums=(0, 2))(a, e, y),
        jax.jacrev(se.closest_point, argnums=(0, 2))(a, e, y),
        se.closest_point(A, e, Y),
    )


@settings(max_examples=10)
@given(radii=radii_st, e=compiled_exponents, seed=seeds, d=st.floats(1e-3, 0.03))
def test_closest_point_derivatives_vs_finite_differences(radii, e, seed, d):
    """The implicit-function derivatives of closest_point (jacfwd and jacrev, in y and in the
    radii) equal central differences of closest_point, outside (y = p0 + d n(p0)) and inside
    (the radial projection's derivative); forward and reverse mode agree to rounding."""
    rng = np.random.default_rng(seed)
    p0 = np_surface(radii, e, rng.uniform(-np.pi, np.pi), rng.uniform(-1.5, 1.5))
    ys = np.stack([p0 + d * np_normal(radii, e, p0), p0 * rng.uniform(0.3, 0.95)])
    h = 1e-6
    A, Y = [], []  # point k, argument (radii, y), axis i, sign: the central differences' pairs
    for y in ys:
        for which in range(2):
            for i in range(3):
                for sgn in (1.0, -1.0):
                    step = sgn * h * np.eye(3)[i]
                    A.append(radii + step if which == 0 else radii)
                    Y.append(y if which == 0 else y + step)
    fwd, rev, moved = _closest_derivatives(
        e, jnp.asarray(radii), jnp.asarray(ys), jnp.asarray(np.stack(A)), jnp.asarray(np.stack(Y))
    )
    moved = np.asarray(moved).reshape(2, 2, 3, 2, 3)
    fd = np.swapaxes((moved[..., 0, :] - moved[..., 1, :]) / (2 * h), -1, -2)  # (k, which, 3, 3)
    assert not np.any(np.isnan(fd))
    for k in range(2):
        # jacfwd / jacrev over the batch of 2 points: radii (2, 3, 3), y (2, 3, 2, 3)
        for which, got, rv in (
            (0, np.asarray(fwd[0])[k], np.asarray(rev[0])[k]),
            (1, np.asarray(fwd[1])[k, :, k], np.asarray(rev[1])[k, :, k]),
        ):
            ref = fd[k, which]
            scale = np.abs(ref).max()
            np.testing.assert_allclose(got, ref, rtol=0, atol=2e-6 * scale)
            np.testing.assert_allclose(rv, got, rtol=0, atol=1e-12 * scale)
        # and the other point's block of the y Jacobian is 0 (the points are independent)
        np.testing.assert_array_equal(np.asarray(fwd[1])[k, :, 1 - k], 0.0)


# ----------------------------------------------------------------------------- 4. shape operator


def _goldman_gauss(radii, e, p):
    """The Gaussian curvature of the level set F = 1 at p (Goldman's formula for an implicit
    surface with a diagonal Hessian H): (sum_i g_i^2 prod_{j != i} H_j) / |g|^4."""
    u = p / radii
    g = e * np.sign(u) * np.abs(u) ** (e - 1) / radii
    H = e * (e - 1) * np.abs(u) ** (e - 2) / radii**2
    adj = np.array([H[1] * H[2], H[0] * H[2], H[0] * H[1]])
    return np.sum(g**2 * adj) / np.sum(g**2) ** 2


@given(
    radii=radii_st,
    e=exponents,
    az=st.floats(0.05, np.pi / 2 - 0.05),
    quadrant=st.integers(0, 3),
    el=st.floats(-1.45, 1.45).filter(lambda v: abs(v) > 0.05),
)
def test_shape_operator_is_the_normals_derivative(radii, e, az, quadrant, el):
    """dn = S dp along the surface (central differences of the numpy normal along the
    superquadric angles); S symmetric, S n = 0, positive semi-definite on the tangent plane
    (convex), its tangent determinant Goldman's Gaussian curvature of the implicit surface."""
    az = az + quadrant * np.pi / 2
    p = np_surface(radii, e, az, el)
    n = np_normal(radii, e, p)
    S = np.asarray(se.shape_operator(jnp.asarray(radii), e, jnp.asarray(p)))
    h = 1e-6
    for dp_fn in (
        lambda t: np_surface(radii, e, az + t, el),
        lambda t: np_surface(radii, e, az, el + t),
    ):
        dp = (dp_fn(h) - dp_fn(-h)) / (2 * h)
        dn = (np_normal(radii, e, dp_fn(h)) - np_normal(radii, e, dp_fn(-h))) / (2 * h)
        scale = np.linalg.norm(S, 2) * np.linalg.norm(dp)
        np.testing.assert_allclose(S @ dp, dn, rtol=0, atol=1e-6 * scale)
    big = np.abs(S).max()
    np.testing.assert_allclose(S, S.T, rtol=0, atol=1e-14 * big)
    np.testing.assert_allclose(S @ n, 0.0, rtol=0, atol=1e-13 * big)
    T = tangent_basis(n)
    kappa = np.linalg.eigvalsh(T.T @ S @ T)
    assert kappa.min() >= -1e-12 * big
    np.testing.assert_allclose(np.prod(kappa), _goldman_gauss(radii, e, p), rtol=1e-9)


@given(radii=radii_st, e=exponents_above_two, R=st.floats(0.01, 0.08), seed=seeds)
def test_shape_operator_at_face_centres_and_at_two(radii, e, R, seed):
    """At a face centre (a vertex +-a_i on an axis) the curvature is 0 for e > 2; at e = 2
    the ellipsoid's vertex curvatures a_i / a_j^2, and a sphere's (I - n n^T) / R anywhere."""
    r = jnp.asarray(radii)
    for i in range(3):
        for sign in (1.0, -1.0):
            v = np.zeros(3)
            v[i] = sign * radii[i]
            np.testing.assert_allclose(
                se.shape_operator(r, e, jnp.asarray(v)), 0.0, atol=1e-12 / radii.min()
            )
            ref = np.array([radii[i] / radii[j] ** 2 if j != i else 0.0 for j in range(3)])
            np.testing.assert_allclose(
                se.shape_operator(r, 2.0, jnp.asarray(v)), np.diag(ref), rtol=0,
                atol=1e-12 * ref.max(),
            )  # fmt: skip
    rng = np.random.default_rng(seed)
    n = unit_vectors(rng, 16)
    S = np.asarray(se.shape_operator(jnp.full(3, R), 2.0, jnp.asarray(R * n)))
    ref = (np.eye(3) - n[:, :, None] * n[:, None, :]) / R
    np.testing.assert_allclose(S, ref, rtol=0, atol=1e-12 / R)


# ----------------------------------------------------------------------------- 5. mass, mesh


def _unit_moments(e):
    """(volume, <u_3^2>) of the unit solid sum |u_i|^e <= 1 by quadrature of its slices:
    the height w(x, y) = (1 - x^e - y^e)^(1/e) over the positive quadrant."""

    def w(y, x):
        return max(1.0 - x**e - y**e, 0.0) ** (1.0 / e)

    def top(x):
        return max(1.0 - x**e, 0.0) ** (1.0 / e)

    opts = dict(epsabs=0.0, epsrel=1e-11)
    v, _ = integrate.dblquad(w, 0.0, 1.0, 0.0, top, **opts)
    m, _ = integrate.dblquad(lambda y, x: w(y, x) ** 3 / 3.0, 0.0, 1.0, 0.0, top, **opts)
    return 8 * v, m / v


@settings(max_examples=10)
@given(radii=radii_st, e=exponents)
def test_volume_and_second_moment_vs_quadrature(radii, e):
    """volume() and second_moment() equal the quadrature of the solid's slices (scipy, to
    1e-8); at e = 2, 4/3 pi a b c and 1/5."""
    v, m2 = _unit_moments(e)
    np.testing.assert_allclose(se.volume(jnp.asarray(radii), e), v * np.prod(radii), rtol=1e-8)
    np.testing.assert_allclose(se.second_moment(e), m2, rtol=1e-8)
    assert se.second_moment(2.0) == pytest.approx(0.2, rel=1e-15)
    np.testing.assert_allclose(
        se.volume(jnp.asarray(radii), 2.0), 4 / 3 * np.pi * np.prod(radii), rtol=1e-15
    )


@given(radii=radii_st, e=exponents, mass=st.floats(0.01, 1.0))
def test_inertia_vs_column_integration(radii, e, mass):
    """inertia() is the uniform solid's I = rho int (|x|^2 1 - x x^T) dV, integrated over a
    600 x 600 midpoint grid of (x, y) columns, each z-extent +-c (1 - |x/a|^e - |y/b|^e)^(1/e)
    in closed form (rho = mass / volume()), to 1e-3; the columns' volume is volume() to 1e-3."""
    a, b, c = radii
    N = 600
    g = (np.arange(N) + 0.5) / N * 2 - 1
    X, Y = np.meshgrid(a * g, b * g, indexing="ij")
    w = c * np.clip(1.0 - np.abs(X / a) ** e - np.abs(Y / b) ** e, 0.0, None) ** (1.0 / e)
    dA = 4 * a * b / N**2
    z0, z2 = 2 * w * dA, 2 * w**3 / 3 * dA  # int dz, int z^2 dz over each column
    vol = float(se.volume(jnp.asarray(radii), e))
    np.testing.assert_allclose(z0.sum(), vol, rtol=1e-3)
    rho = mass / vol
    xx, yy, zz = (np.sum(X**2 * z0), np.sum(Y**2 * z0), np.sum(z2))
    ref = rho * np.diag([yy + zz, xx + zz, xx + yy])
    ref[0, 1] = ref[1, 0] = -rho * np.sum(X * Y * z0)  # 0 by symmetry, to rounding
    got = np.asarray(se.inertia(jnp.asarray(radii), e, mass))
    np.testing.assert_allclose(np.diag(got), np.diag(ref), rtol=1e-3)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-3 * np.abs(ref).max())
    np.testing.assert_array_equal(got - np.diag(np.diag(got)), 0.0)


@given(radii=radii_st, e=exponents)
def test_mesh_is_closed_outward_and_on_the_surface(radii, e):
    """mesh(): every vertex on the surface (level 1), the counts documented, every edge shared
    by exactly two faces traversed in opposite directions (closed, consistently oriented), each
    face counter-clockwise seen from outside (its normal along the outward normal), and the
    signed volume positive and within 1% of volume()."""
    rings, sectors = 24, 48
    verts, faces = se.mesh(radii, e, rings, sectors)
    assert verts.shape == (2 + (rings - 1) * sectors, 3)
    assert faces.shape == (2 * sectors * (rings - 1), 3)
    np.testing.assert_allclose(np_level(radii, e, verts), 1.0, rtol=0, atol=1e-14)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    directed = {tuple(x) for x in edges.tolist()}
    assert len(directed) == len(edges)  # no directed edge twice
    assert all((b, a) in directed for a, b in directed)  # each edge's twin, reversed
    v0, v1, v2 = (verts[faces[:, k]] for k in range(3))
    fn = np.cross(v1 - v0, v2 - v0)
    assert np.all(np.linalg.norm(fn, axis=-1) > 0)
    centroid = (v0 + v1 + v2) / 3
    assert np.all(np.sum(fn * np_normal(radii, e, centroid), -1) > 0)
    vol = np.sum(np.einsum("fi,fi->f", v0, np.cross(v1, v2))) / 6
    ref = float(se.volume(jnp.asarray(radii), e))
    assert 0 < vol <= ref * (1 + 1e-12)  # inscribed: the vertices on the convex surface
    assert vol >= 0.99 * ref


# ----------------------------------------------------------------------------- 6. round tips


def _tips_outside(rng, radii, e, F=4, d_range=(0.0, 0.03)):
    """F tip centres (object frame) d_range off the surface along its normals (their nearest
    points p0), and tip radii 0.005-0.02 m."""
    p0 = np_surface(radii, e, rng.uniform(-np.pi, np.pi, F), rng.uniform(-np.pi / 2, np.pi / 2, F))
    d = rng.uniform(*d_range, F)[:, None]
    return p0 + d * np_normal(radii, e, p0), p0, rng.uniform(0.005, 0.02, F)


@settings(max_examples=4)
@given(radii=radii_st, e=exponents_above_two, seed=seeds)
def test_sphere_contacts_on_a_superellipsoid_vs_distance_minimisation(radii, e, seed):
    """sphere_contacts on a posed superellipsoid (ObjectShape(radii, e)), four tips 0-3 cm off
    it: the contact point is the surface point nearest each centre (scipy over the posed
    surface), the gap that distance less r, the frame's z the inward normal -R_O n(p) (and
    along p - c), orthonormal and right-handed, uv the cap coordinates of z; a fifth centre
    inside, t p0: the contact its radial projection p0, the gap -|p0 - y| - r."""
    rng = np.random.default_rng(seed)
    R_O = Rotation.random(random_state=rng).as_matrix()
    x_O = rng.uniform(-0.2, 0.2, 3)
    y, p0, r = _tips_outside(rng, radii, e, F=5)
    y[4] = rng.uniform(0.2, 0.95) * p0[4]  # inside: a penetrating tip
    c = x_O + y @ R_O.T
    R_tip = Rotation.random(5, random_state=rng).as_matrix()
    obj = ObjectShape(jnp.asarray(radii), e)
    point, frame, gap, uv = (
        np.asarray(a) for a in _sphere(obj, *(jnp.asarray(v) for v in (x_O, R_O, c, R_tip, r)))
    )
    tol = 1e-11 * radii.max()
    for i in range(4):
        ref, dist = nearest_on_superellipsoid(radii, e, c[i], R=R_O, x=x_O)
        np.testing.assert_allclose(point[i], ref, rtol=0, atol=tol)
        np.testing.assert_allclose(point[i], x_O + R_O @ p0[i], rtol=0, atol=tol)
        assert abs(gap[i] - (dist - r[i])) <= tol
        E = frame[i]
        z_ref = -R_O @ np_normal(radii, e, R_O.T @ (ref - x_O))
        np.testing.assert_allclose(E[:, 2], z_ref, rtol=0, atol=1e-9)
        if dist > 1e-4:
            np.testing.assert_allclose(E[:, 2], (ref - c[i]) / dist, rtol=0, atol=1e-9)
        np.testing.assert_allclose(E.T @ E, np.eye(3), atol=1e-12)
        assert abs(np.linalg.det(E) - 1.0) < 1e-12
        d = R_tip[i].T @ E[:, 2]
        np.testing.assert_allclose(
            uv[i], r[i] * np.array([math.atan2(d[0], d[2]), math.atan2(d[1], d[2])]), atol=1e-12
        )
    np.testing.assert_allclose(point[4], x_O + R_O @ p0[4], rtol=0, atol=tol)
    assert abs(gap[4] - (-np.linalg.norm(p0[4] - y[4]) - r[4])) <= tol


def _skew_j(w):
    """[w]x (3, 3), traced."""
    z = jnp.zeros_like(w[0])
    return jnp.stack(
        [jnp.stack([z, -w[2], w[1]]), jnp.stack([w[2], z, -w[0]]), jnp.stack([-w[1], w[0], z])]
    )


@jax.jit
def _cap_rates_and_jvp(obj, x_O, R_O, c, R_tip, r, dc, w_tip, vel, om):
    """cap_coordinate_rates for the K motions, and jax.jvp of sphere_contacts' uv along each
    (vmapped over the motions): both (F, K, 2)."""
    point, frame, _, _ = fingertip.sphere_contacts(obj, x_O, R_O, c, R_tip, r)
    rates = fingertip.cap_coordinate_rates(
        obj, x_O, R_O, c, R_tip, r, point, frame[:, :, 2], dc, w_tip, vel, om
    )

    def uv(x, R, cc, Rt):
        return fingertip.sphere_contacts(obj, x, R, cc, Rt, r)[3]

    def jvp(v, w, dck, wk):
        tangents = (v, _skew_j(w) @ R_O, dck, jax.vmap(_skew_j)(wk) @ R_tip)
        return jax.jvp(uv, (x_O, R_O, c, R_tip), tangents)[1]

    return rates, jax.vmap(jvp, in_axes=(0, 0, 1, 1), out_axes=1)(vel, om, dc, w_tip)


@settings(max_examples=8)
@given(radii=radii_st, e=compiled_exponents_above_two, seed=seeds)
def test_cap_coordinate_rates_on_a_superellipsoid_match_jvp(radii, e, seed):
    """cap_coordinate_rates(ObjectShape(radii, e), ...) for three motions of four tips (centre
    velocities, tip and object twists) equals jax.jvp of sphere_contacts' uv along the same
    motions (x_O + t vel, expm(t [omega]x) R_O, c + t dc, expm(t [omega_tip]x) R_tip), for tip
    centres 0.1 mm - 3 cm off the surface."""
    rng = np.random.default_rng(seed)
    F, K = 4, 3
    R_O = Rotation.random(random_state=rng).as_matrix()
    x_O = rng.uniform(-0.2, 0.2, 3)
    y, _, r = _tips_outside(rng, radii, e, F, (1e-4, 0.03))
    c = x_O + y @ R_O.T
    R_tip = Rotation.random(F, random_state=rng).as_matrix()
    motion = (
        0.1 * rng.normal(size=(F, K, 3)),  # dc
        rng.normal(size=(F, K, 3)),  # omega_tip
        0.1 * rng.normal(size=(K, 3)),  # vel
        rng.normal(size=(K, 3)),  # omega
    )
    obj = ObjectShape(jnp.asarray(radii), e)
    rates, ref = (
        np.asarray(a)
        for a in _cap_rates_and_jvp(
            obj, *(jnp.asarray(a) for a in (x_O, R_O, c, R_tip, r, *motion))
        )
    )
    assert rates.shape == (F, K, 2)
    assert np.abs(ref).max() > 1e-3  # the caps' coordinates do move
    np.testing.assert_allclose(rates, ref, rtol=1e-9, atol=1e-11 * np.abs(ref).max())


# The Allegro of tests/test_fingertip.py around its initial grasp on a superellipsoid: a fixed
# exponent or two (each one compiles contact_state and its Jacobians).


def _allegro_object(e, q, x, R, shrink):
    """ObjectShape(RADII * s, e) with s = shrink times the largest scale keeping every tip
    centre of the Allegro at (q, x, R) outside (centres' level, homogeneous in the radii)."""
    cs = contact_state(
        MODEL, ObjectShape(jnp.asarray(RADII), e), *(jnp.asarray(a) for a in (q, x, R))
    )
    _, centre = _tips(MODEL, cs.link_R, cs.link_p)
    y = (np.asarray(centre) - x) @ R
    s = shrink * np_level(RADII, e, y).min()
    return ObjectShape(jnp.asarray(RADII * s), e)


@pytest.mark.parametrize("e", [4.0])
@settings(max_examples=8)
@given(
    seed=seeds,
    shrink=st.floats(0.8, 0.97),
    vel=hnp.arrays(np.float64, 3, elements=st.floats(-1, 1)),
    omega=hnp.arrays(np.float64, 3, elements=st.floats(-1, 1)),
)
def test_allegro_cap_rates_on_a_superellipsoid_match_autodiff(e, seed, shrink, vel, omega):
    """plate_coordinate_rates on the Allegro holding a superellipsoid (round tips, every tip
    centre outside): J_uv equals jax.jacfwd of contact_state's uv in q, duv_dt its jvp along
    the object's motion (vel, [omega]x R_O), and a finger's rows depend on its joints only."""
    rng = np.random.default_rng(seed)
    q, x, R = _near_grasp(rng, dq=0.02, dx=0.001, dw=0.2)
    obj = _allegro_object(e, q, x, R, shrink)
    args = [jnp.asarray(a) for a in (q, x, R)]
    cs = contact_state(MODEL, obj, *args)
    vel = 0.1 * vel
    J_uv, duv_dt = _rates(MODEL, obj, cs, args[1], args[2], jnp.asarray(vel), jnp.asarray(omega))
    J_q, J_x, J_R = (np.asarray(a) for a in _uv_jacobians(obj, *args))
    rate_ref = J_x @ vel + np.einsum("kab,ab->k", J_R, _skew(omega) @ R)
    scale = np.abs(J_q).max()
    np.testing.assert_allclose(J_uv, J_q, rtol=1e-8, atol=1e-10 * scale)
    np.testing.assert_allclose(duv_dt, rate_ref, rtol=1e-8, atol=1e-10 * scale)
    for f, joints in enumerate(MODEL.finger_joints):
        other = np.setdiff1d(np.arange(q.size), joints)
        np.testing.assert_array_equal(np.asarray(J_uv)[2 * f : 2 * f + 2, other], 0.0)


@pytest.mark.parametrize("e", [4.0, 10.0])
@settings(max_examples=8)
@given(seed=seeds, f=st.integers(0, 3), shrink=st.floats(0.8, 0.97))
def test_rolling_tip_on_a_superellipsoid_moves_by_montanas_kinematics(e, seed, f, shrink):
    """Finger f rolls on a fixed superellipsoid (qd in the null space of its rows of J, the gap
    made 0): the contact point moves over the object at (K_o + I / r)^-1 (omega x n) (Montana,
    K_o the superellipsoid's shape operator), the sphere's centre at omega x r n, the gap stays
    0 to first order, and the contact moves over the tip at the same velocity (no slip),
    staying on the sphere (central differences of contact_state along q + t qd)."""
    rng = np.random.default_rng(seed)
    q, x, R = _near_grasp(rng)
    obj = _allegro_object(e, q, x, R, shrink)
    cs, x = assert_rolls_by_montana(obj, f, q, x, R, rng, gap_tol=1e-13)
    # the kernels' normal at the contact is the independent numpy gradient's
    n = -np.asarray(cs.frame[f][:, 2])
    p_obj = R.T @ (np.asarray(cs.point[f]) - x)
    np.testing.assert_allclose(R @ np_normal(np.asarray(obj.radii), e, p_obj), n, atol=1e-10)
