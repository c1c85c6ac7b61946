"""Tests for jaxmanip.kernels.ellipsoid: support point, normal, level, inertia, plane distance.

Oracles: brute force over sampled surface points, the gradient of the level function,
Monte-Carlo integration of a uniform solid ellipsoid, the sphere formula 2/5 m r^2."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxmanip.kernels import ellipsoid as el

BATCHES = [(), (1,), (3, 2)]
seeds = st.integers(min_value=0, max_value=2**32 - 1)

support_point = jax.jit(el.support_point)
outward_normal = jax.jit(el.outward_normal)
surface_point = jax.jit(el.surface_point)
level = jax.jit(el.level)
inertia = jax.jit(el.inertia)
distance_to_plane = jax.jit(el.distance_to_plane)
contact_point_world = jax.jit(el.contact_point_world)
# The normal as the normalised gradient of level^2 (an autodiff oracle for outward_normal).
grad_level = jax.jit(
    jnp.vectorize(
        jax.grad(lambda r, p: jnp.sum(jnp.square(p / r)), argnums=1), signature="(3),(3)->(3)"
    )
)

# A fixed grid of (azimuth, elevation) for brute-force searches over the surface.
_AZ, _EL = np.meshgrid(
    np.linspace(-np.pi, np.pi, 241), np.linspace(-np.pi / 2, np.pi / 2, 121), indexing="ij"
)
AZ, EL = jnp.asarray(_AZ.ravel()), jnp.asarray(_EL.ravel())


def rand_radii(rng, shape):
    return rng.uniform(0.05, 1.0, size=(*shape, 3))


def rand_unit(rng, shape):
    v = rng.normal(size=(*shape, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rand_rot(rng, shape):
    q = rng.normal(size=(*shape, 4))
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def all_finite(tree):
    return all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(tree))


@jax.jit
def _surface_grid(radii):
    """(N, 3) object-frame surface points on the fixed grid."""
    return el.surface_point(radii, AZ, EL)


# ----------------------------------------------------------------------------------------------
# Surface, normal, support point.


@pytest.mark.parametrize("batch", BATCHES)
@given(seed=seeds, scale=st.floats(1e-3, 1e3))
def test_support_point_on_surface_with_normal_n(batch, seed, scale):
    rng = np.random.default_rng(seed)
    radii, n = jnp.asarray(rand_radii(rng, batch)), jnp.asarray(rand_unit(rng, batch))
    p = support_point(radii, n)
    assert p.shape == (*batch, 3)
    np.testing.assert_allclose(level(radii, p), 1.0, atol=1e-13)
    np.testing.assert_allclose(outward_normal(radii, p), n, atol=1e-12)
    # Invariant to the scale of n.
    np.testing.assert_allclose(support_point(radii, scale * n), p, atol=1e-13)


@pytest.mark.parametrize("batch", BATCHES)
@given(seed=seeds)
def test_surface_point_level_and_normal_is_gradient_of_level(batch, seed):
    rng = np.random.default_rng(seed)
    radii = jnp.asarray(rand_radii(rng, batch))
    az = jnp.asarray(rng.uniform(-np.pi, np.pi, size=batch))
    elev = jnp.asarray(rng.uniform(-np.pi / 2, np.pi / 2, size=batch))
    p = surface_point(radii, az, elev)
    assert p.shape == (*batch, 3)
    np.testing.assert_allclose(level(radii, p), 1.0, atol=1e-13)
    gl = np.asarray(grad_level(radii, p))
    np.testing.assert_allclose(
        outward_normal(radii, p), gl / np.linalg.norm(gl, axis=-1, keepdims=True), atol=1e-12
    )
    # Inside / outside.
    s = jnp.asarray(rng.uniform(0.0, 0.99, size=(*batch, 1)))
    assert np.all(np.asarray(level(radii, s * p)) < 1.0)
    assert np.all(np.asarray(level(radii, p / s.clip(0.01))) > 1.0)
    # The support point of the outward normal is the point itself.
    np.testing.assert_allclose(support_point(radii, outward_normal(radii, p)), p, atol=1e-12)


def test_surface_point_parametrisation():
    radii = jnp.array([0.2, 0.2, 0.16])
    np.testing.assert_allclose(surface_point(radii, 0.0, 0.0), [0.2, 0.0, 0.0], atol=1e-16)
    np.testing.assert_allclose(surface_point(radii, np.pi / 2, 0.0), [0.0, 0.2, 0.0], atol=1e-16)
    np.testing.assert_allclose(surface_point(radii, 0.3, np.pi / 2), [0.0, 0.0, 0.16], atol=1e-16)
    # docs/design.md, "The system": the contact at "ellipse angle -50 deg" has radius 0.1286 m
    # and lies 0.1226 m below the centre (0.3546 - 0.2320).
    p = surface_point(radii, 0.0, np.deg2rad(-50.0))
    np.testing.assert_allclose(p, [0.12856, 0.0, -0.12257], atol=1e-5)
    # ... and its inward normal is about -0.557 radial + 0.830 up.
    np.testing.assert_allclose(-outward_normal(radii, p), [-0.557, 0.0, 0.830], atol=1e-3)


@given(seed=seeds)
def test_support_point_maximises_n_dot_p(seed):
    rng = np.random.default_rng(seed)
    radii, n = jnp.asarray(rand_radii(rng, ())), jnp.asarray(rand_unit(rng, ()))
    best = float(jnp.dot(n, support_point(radii, n)))
    grid = np.asarray(_surface_grid(radii)) @ np.asarray(n)
    assert grid.max() <= best + 1e-12
    assert grid.max() >= best - 1e-3 * float(jnp.max(radii))  # grid resolution
    np.testing.assert_allclose(best, np.linalg.norm(np.asarray(radii) * np.asarray(n)), rtol=1e-13)


def test_degenerate_inputs_are_nan_free_with_finite_gradients():
    radii, z = jnp.array([0.2, 0.3, 0.1]), jnp.zeros(3)
    np.testing.assert_array_equal(support_point(radii, z), z)
    np.testing.assert_array_equal(outward_normal(radii, z), z)
    assert float(level(radii, z)) == 0.0
    for f in (el.support_point, el.outward_normal, el.level):
        assert all_finite(jax.jit(jax.jacrev(f, argnums=(0, 1)))(radii, z))
    # Planes given by a zero normal: a finite value and finite gradients.
    args = (radii, jnp.zeros(3), jnp.eye(3), jnp.zeros(3), jnp.zeros(3))
    assert all_finite(distance_to_plane(*args))
    assert all_finite(jax.jit(jax.grad(el.distance_to_plane, argnums=(0, 1, 2, 3, 4)))(*args))


# ----------------------------------------------------------------------------------------------
# Inertia.


def test_inertia_matches_monte_carlo_and_sphere_formula():
    rng = np.random.default_rng(12345)
    radii, mass = np.array([0.2, 0.2, 0.16]), 1.0
    for r in (radii, np.array([0.3, 0.12, 0.07])):
        x = rng.uniform(-1.0, 1.0, size=(400_000, 3))
        x = x[np.sum(x * x, axis=1) <= 1.0] * r  # uniform in the ellipsoid
        # I = m E[|x|^2 1 - x x^T] for a uniform body.
        mc = mass * (np.mean(np.sum(x * x, axis=1)) * np.eye(3) - (x.T @ x) / len(x))
        got = np.asarray(inertia(jnp.asarray(r), mass))
        assert got.shape == (3, 3)
        np.testing.assert_allclose(np.diag(got), np.diag(mc), rtol=0.02)
        np.testing.assert_allclose(got - np.diag(np.diag(got)), 0.0, atol=0)
        assert np.all(np.abs(mc - np.diag(np.diag(mc))) < 0.02 * np.max(np.diag(mc)))
    np.testing.assert_allclose(
        inertia(jnp.full(3, 0.25), 2.0), 2.0 / 5.0 * 2.0 * 0.25**2 * np.eye(3), rtol=1e-14
    )
    assert el.inertia(jnp.full(3, 0.25, dtype=jnp.float32), 2.0).dtype == jnp.float32


@pytest.mark.parametrize("batch", BATCHES)
def test_inertia_batches(batch):
    rng = np.random.default_rng(3)
    radii, mass = rand_radii(rng, batch), rng.uniform(0.1, 3.0, size=batch)
    got = inertia(jnp.asarray(radii), jnp.asarray(mass))
    assert got.shape == (*batch, 3, 3)
    want = jax.numpy.vectorize(el.inertia, signature="(3),()->(3,3)")(radii, mass)
    np.testing.assert_allclose(got, want, rtol=1e-14)


# ----------------------------------------------------------------------------------------------
# Plane distance and plate contact point.


def _posed(rng, batch):
    radii = jnp.asarray(rand_radii(rng, batch))
    x_O = jnp.asarray(rng.normal(size=(*batch, 3)))
    R_O = jnp.asarray(rand_rot(rng, batch))
    return radii, x_O, R_O


@pytest.mark.parametrize("batch", BATCHES)
@given(seed=seeds, shift=st.floats(-0.05, 0.05))
def test_distance_zero_for_tangent_plane_and_signed_when_shifted(batch, seed, shift):
    rng = np.random.default_rng(seed)
    radii, x_O, R_O = _posed(rng, batch)
    az = jnp.asarray(rng.uniform(-np.pi, np.pi, size=batch))
    elev = jnp.asarray(rng.uniform(-1.5, 1.5, size=batch))
    p = surface_point(radii, az, elev)
    x = x_O + (R_O @ p[..., None])[..., 0]  # palm-frame surface point
    n_out = (R_O @ outward_normal(radii, p)[..., None])[..., 0]
    n = -n_out  # the tangent plane's normal pointing toward the object
    d = distance_to_plane(radii, x_O, R_O, x, n)
    assert d.shape == batch
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    # Moving the plane away from the object (along -n) separates; toward it penetrates.
    d_shift = distance_to_plane(radii, x_O, R_O, x - shift * n, n)
    np.testing.assert_allclose(d_shift, shift, atol=1e-12)
    # The scale of the normal does not matter.
    np.testing.assert_allclose(distance_to_plane(radii, x_O, R_O, x, 7.0 * n), d, atol=1e-12)
    # The plate's contact point is the tangent point.
    np.testing.assert_allclose(contact_point_world(radii, x_O, R_O, n), x, atol=1e-12)


@given(seed=seeds, offset=st.floats(-0.5, 1.5))
def test_distance_and_contact_point_match_brute_force(seed, offset):
    rng = np.random.default_rng(seed)
    radii, x_O, R_O = _posed(rng, ())
    n = jnp.asarray(rand_unit(rng, ()))
    q = x_O - offset * n + jnp.asarray(rng.normal(size=3)) * 0.1  # any point on the plane
    d = float(distance_to_plane(radii, x_O, R_O, q, n))
    pts = np.asarray(x_O) + np.asarray(_surface_grid(radii)) @ np.asarray(R_O).T
    heights = (pts - np.asarray(q)) @ np.asarray(n)
    tol = 1e-3 * float(jnp.max(radii))
    assert heights.min() >= d - 1e-12
    assert heights.min() <= d + tol
    c = np.asarray(contact_point_world(radii, x_O, R_O, n))
    np.testing.assert_allclose((c - np.asarray(q)) @ np.asarray(n), d, atol=1e-12)
    # c is on the surface, with outward normal -n (the plate's face normal reversed).
    c_obj = np.asarray(R_O).T @ (c - np.asarray(x_O))
    np.testing.assert_allclose(level(radii, jnp.asarray(c_obj)), 1.0, atol=1e-12)
    n_out = np.asarray(R_O) @ np.asarray(outward_normal(radii, jnp.asarray(c_obj)))
    np.testing.assert_allclose(n_out, -np.asarray(n), atol=1e-10)
    # Sign: separated when the centre's height exceeds the ellipsoid's reach along n.
    reach = np.linalg.norm(np.asarray(radii) * (np.asarray(R_O).T @ np.asarray(n)))
    assert (d > 0) == (float(np.dot(np.asarray(x_O - q), np.asarray(n))) > reach)


# ----------------------------------------------------------------------------------------------
# vmap, jit, dtype.


def test_vmap_equals_stacked_calls_and_no_recompile():
    rng = np.random.default_rng(9)
    radii, x_O, R_O = _posed(rng, (5,))
    n, q = jnp.asarray(rand_unit(rng, (5,))), jnp.asarray(rng.normal(size=(5, 3)))
    cases = [
        (el.support_point, (radii, n)),
        (el.outward_normal, (radii, x_O)),
        (el.level, (radii, x_O)),
        (el.surface_point, (radii, x_O[:, 0], x_O[:, 1])),
        (el.inertia, (radii, x_O[:, 0])),
        (el.distance_to_plane, (radii, x_O, R_O, q, n)),
        (el.contact_point_world, (radii, x_O, R_O, n)),
    ]
    for f, args in cases:
        batched = jax.jit(jax.vmap(f))(*args)
        single = jax.jit(f)
        stacked = jnp.stack([single(*(a[i] for a in args)) for i in range(5)])
        np.testing.assert_allclose(batched, stacked, rtol=1e-14, atol=1e-15)
        # Direct broadcasting over the leading axis agrees too.
        np.testing.assert_allclose(f(*args), stacked, rtol=1e-14, atol=1e-15)

    traces = []

    def counted(*a):
        traces.append(1)
        return el.distance_to_plane(*a)

    f = jax.jit(counted)
    f(radii[0], x_O[0], R_O[0], q[0], n[0])
    f(radii[1], x_O[1], R_O[1], q[1], n[1])
    assert len(traces) == 1 and f._cache_size() == 1


def test_float32_in_float32_out():
    args = [
        jnp.asarray(a, dtype=jnp.float32)
        for a in ([0.2, 0.2, 0.16], [0.0, 0.0, 0.35], np.eye(3), [0.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    ]
    radii, x_O, R_O, q, n = args
    assert el.support_point(radii, n).dtype == jnp.float32
    assert el.outward_normal(radii, n).dtype == jnp.float32
    assert el.level(radii, n).dtype == jnp.float32
    assert el.surface_point(radii, jnp.float32(0.1), jnp.float32(0.2)).dtype == jnp.float32
    d = el.distance_to_plane(radii, x_O, R_O, q, n)
    assert d.dtype == jnp.float32 and abs(float(d) - 0.19) < 1e-6
    c = el.contact_point_world(radii, x_O, R_O, n)
    assert c.dtype == jnp.float32
    np.testing.assert_allclose(c, [0.0, 0.0, 0.19], atol=1e-6)
