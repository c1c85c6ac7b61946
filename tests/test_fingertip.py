"""Round fingertips: the ellipsoid's nearest point and shape operator, the sphere's contact,
the rolling constraint and the cap coordinates' rates on the Allegro hand, and the URDF reader's
fixed joints and round tips (docs/design.md, "Round fingertips"; docs/kernels.md, "The round
tip's contact").

Oracles: direct minimisation of the distance over the parametric surface (scipy;
``_oracles.nearest_on_ellipsoid``); the exact nearest point of a point built along a surface
normal; finite differences of the surface normal, and the closed-form curvatures of an
ellipsoid (at its vertices, the Gaussian curvature, a sphere's 1/R); finite differences of the
material points of the finger and of the object; Montana's contact kinematics for a sphere
rolling on the object; forward-mode autodiff of the cap coordinates; Pinocchio (merged
fixed-joint inertias, frame placements, joint Jacobians) on the Allegro URDF and on a synthetic
one.
"""

from __future__ import annotations

import math
from pathlib import Path

import hypothesis.extra.numpy as hnp
import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest
from _oracles import PinOracle, nearest_on_ellipsoid
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from jaxmanip.config import load_config, load_model
from jaxmanip.errors import ConfigError
from jaxmanip.kernels import ellipsoid, fingertip
from jaxmanip.kernels import shape as shapes
from jaxmanip.kernels.contact import (
    contact_state,
    grasp_map,
    hand_jacobian,
    plate_coordinate_rates,
)
from jaxmanip.kernels.hand import (
    angular_jacobian_from_frames,
    forward_kinematics,
    load_hand,
    plate_boxes,
    plate_half_size,
    with_hand_settings,
)

ROOT = Path(__file__).resolve().parents[1]
ALLEGRO_URDF = ROOT / "configs" / "hands" / "allegro_right_hand.urdf"
PLATE_URDF = ROOT / "configs" / "hands" / "yashima3f.urdf"
CFG = load_config(ROOT / "configs" / "allegro.toml")
MODEL = load_model(CFG)  # effort 0.7, tip_axis [1, 0, 1], tip_cap_deg 70
RADII = np.asarray(CFG.object.radii, float)
Q0 = np.deg2rad(np.asarray(CFG.grasp.q_guess_deg, float))
X0 = np.array([0.0893, 0.0041, 0.0336])  # the initial grasp's object centre (gaps ~1e-5 m)
TIP_LINKS = ("link_3.0_tip", "link_7.0_tip", "link_11.0_tip", "link_15.0_tip")

_closest = jax.jit(ellipsoid.closest_point)
_normal = jax.jit(ellipsoid.outward_normal)
_shape = jax.jit(ellipsoid.shape_operator)
_sphere = jax.jit(fingertip.sphere_contacts)
_tips = jax.jit(plate_boxes)
_omega_jac = jax.jit(angular_jacobian_from_frames)
_rates = jax.jit(plate_coordinate_rates)

seeds = st.integers(0, 2**32 - 1)


# ----------------------------------------------------------------------------- helpers


@pytest.fixture(scope="module")
def allegro():
    """The Allegro as its URDF gives it (no config settings), and Pinocchio on the same file."""
    hm = load_hand(ALLEGRO_URDF)
    return hm, PinOracle(hm, ALLEGRO_URDF)


def rot(w) -> np.ndarray:
    """exp([w]x) (3, 3) (scipy's rotation vector)."""
    return Rotation.from_rotvec(np.asarray(w, float)).as_matrix()


def surface(radii, az, el) -> np.ndarray:
    """The parametric surface point (object frame), numpy."""
    return np.asarray(radii) * np.array(
        [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
    )


def normal(radii, p) -> np.ndarray:
    """Unit outward normal (object frame): the gradient of |A^-1 p|^2, normalised."""
    g = np.asarray(p) / np.square(radii)
    return g / np.linalg.norm(g)


def tangent_basis(n) -> np.ndarray:
    """(3, 2) an orthonormal basis of the plane orthogonal to the unit ``n``."""
    e = np.eye(3)[np.argmin(np.abs(n))]
    t1 = np.cross(n, e)
    t1 /= np.linalg.norm(t1)
    return np.stack([t1, np.cross(n, t1)], axis=1)


# semi-axes 0.01-0.3 m each, the longest at most 10 times the shortest
radii_st = hnp.arrays(np.float64, 3, elements=st.floats(0.01, 0.3)).map(
    lambda r: np.maximum(r, r.max() / 10)
)
angle_st = st.floats(-math.pi, math.pi)
elev_st = st.floats(-math.pi / 2, math.pi / 2)


def unit3(lim=1.0):
    return hnp.arrays(np.float64, 3, elements=st.floats(-lim, lim))


# ----------------------------------------------------------------------------- 1. nearest point


@given(radii=radii_st, az=angle_st, el=elev_st, dist=st.floats(0.0, 2.0))
def test_closest_point_is_the_distance_minimiser(radii, az, el, dist):
    """closest_point(radii, y) for y outside (or on) the ellipsoid, up to twice its largest
    radius away: the minimiser of |p - y| over the surface (scipy, from a grid, to rounding),
    and the exact answer p0 of y = p0 + d n(p0) (a convex body's projection); y - p lies along
    the outward normal at p."""
    p0 = surface(radii, az, el)
    y = p0 + dist * radii.max() * normal(radii, p0)
    p = np.asarray(_closest(jnp.asarray(radii), jnp.asarray(y)))
    ref, ref_dist = nearest_on_ellipsoid(radii, y)
    tol = 1e-10 * radii.max()
    np.testing.assert_allclose(p, ref, rtol=0, atol=tol)
    np.testing.assert_allclose(p, p0, rtol=0, atol=tol)
    assert abs(np.linalg.norm(y - p) - ref_dist) <= tol
    assert abs(np.linalg.norm(p / radii) - 1.0) <= 1e-12  # on the surface
    n = np.asarray(_normal(jnp.asarray(radii), jnp.asarray(p)))
    d = y - p
    np.testing.assert_allclose(np.cross(n, d), 0.0, atol=tol)
    assert n @ d >= -tol  # outward, not inward


# ----------------------------------------------------------------------------- 2. sphere contact


def _random_tips(rng, radii, F=4):
    """F tip centres outside the ellipsoid (object frame) at 0.1 mm - 6 cm from it, radii
    0.005 - 0.03 m."""
    ys = []
    for _ in range(F):
        p0 = surface(radii, rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi / 2, np.pi / 2))
        ys.append(p0 + rng.uniform(1e-4, 0.06) * normal(radii, p0))
    return np.stack(ys), rng.uniform(0.005, 0.03, F)


@given(radii=radii_st, seed=seeds)
def test_sphere_contacts_vs_distance_minimisation(radii, seed):
    """sphere_contacts on a posed ellipsoid (random rotation and position) and four tips of
    random frames: the contact point is the surface point nearest each centre (scipy over the
    posed surface), the gap that distance less r, z_i the unit (p - c); the frame orthonormal,
    right-handed, x_i orthogonal to z_i in the plane of z_i and the tip's x axis."""
    rng = np.random.default_rng(seed)
    R_O = Rotation.random(random_state=rng).as_matrix()
    x_O = rng.uniform(-0.2, 0.2, 3)
    y, r = _random_tips(rng, radii)
    c = x_O + y @ R_O.T
    R_tip = np.stack([Rotation.random(random_state=rng).as_matrix() for _ in range(4)])
    point, frame, gap, uv = (
        np.asarray(a) for a in _sphere(*(jnp.asarray(v) for v in (radii, x_O, R_O, c, R_tip, r)))
    )
    tol = 1e-10 * radii.max()
    for i in range(4):
        ref, dist = nearest_on_ellipsoid(radii, c[i], R=R_O, x=x_O)
        np.testing.assert_allclose(point[i], ref, rtol=0, atol=tol)
        assert abs(gap[i] - (dist - r[i])) <= tol
        z_ref = (ref - c[i]) / dist
        np.testing.assert_allclose(frame[i][:, 2], z_ref, rtol=0, atol=1e-9)
        E = frame[i]
        np.testing.assert_allclose(E.T @ E, np.eye(3), atol=1e-12)
        assert abs(np.linalg.det(E) - 1.0) < 1e-12
        x_tip = R_tip[i][:, 0]
        x, z = E[:, 0], E[:, 2]
        assert abs(x @ z) < 1e-12
        if abs(x_tip @ z) < 0.99:  # (x_i is undefined where z_i is along the tip's x)
            assert abs(np.linalg.det(np.stack([x, z, x_tip]))) < 1e-12  # coplanar
            assert x @ x_tip > 0  # the projection of the tip's x, not its opposite
            np.testing.assert_allclose(
                x, (x_tip - (x_tip @ z) * z) / np.linalg.norm(x_tip - (x_tip @ z) * z), atol=1e-12
            )
        # uv: the direction d = R_tip^T z_i as arc lengths r atan2(d_x, d_z), r atan2(d_y, d_z)
        d = R_tip[i].T @ z
        ang = uv[i] / r[i]
        assert np.all(np.abs(ang) <= math.pi + 1e-12)
        for k in range(2):
            rho = math.hypot(d[k], d[2])
            np.testing.assert_allclose(
                [math.sin(ang[k]), math.cos(ang[k])], [d[k] / rho, d[2] / rho], atol=1e-12
            )


def test_sphere_contact_of_a_centre_inside_has_negative_gap():
    """A centre inside the object (a penetrating tip): the gap is below -r; just under a vertex
    (depth below the radius of curvature there) the contact is the vertex and the depth the
    distance to it."""
    radii = np.array([0.05, 0.04, 0.03])
    c = np.array([[0.01, -0.005, 0.002], [0.0, 0.0, 0.0291], [0.0488, 0.0, 0.0]])
    r = np.full(3, 0.01)
    point, _, gap, _ = (
        np.asarray(a)
        for a in _sphere(
            jnp.asarray(radii), jnp.zeros(3), jnp.eye(3), jnp.asarray(c),
            jnp.tile(jnp.eye(3), (3, 1, 1)), jnp.asarray(r),
        )
    )  # fmt: skip
    assert np.all(gap < -r), gap
    # (deep inside, c[0], the point is only the level-set normal's foot: not asserted)
    np.testing.assert_allclose(np.linalg.norm(point[1:] / radii, axis=-1), 1.0, atol=1e-9)
    np.testing.assert_allclose(point[1:], [[0.0, 0.0, 0.03], [0.05, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(-gap[1:] - r[1:], [0.03 - 0.0291, 0.05 - 0.0488], atol=1e-12)


# ----------------------------------------------------------------------------- 3. shape operator


@given(radii=radii_st, az=angle_st, el=st.floats(-1.4, 1.4))
def test_shape_operator_is_the_normals_derivative(radii, az, el):
    """dn = S dp along the surface: S times the surface's tangents along the azimuth and the
    elevation equals the central differences of the outward normal along them; S is symmetric,
    kills the normal, is positive on the tangent plane, and its tangent determinant is the
    ellipsoid's Gaussian curvature 1 / (a b c)^2 / |A^-2 p|^4."""
    p = surface(radii, az, el)
    n = normal(radii, p)
    S = np.asarray(_shape(jnp.asarray(radii), jnp.asarray(p)))
    h = 1e-6
    for dp_fn in (
        lambda t: surface(radii, az + t, el),
        lambda t: surface(radii, az, el + t),
    ):
        dp = (dp_fn(h) - dp_fn(-h)) / (2 * h)
        dn = (normal(radii, dp_fn(h)) - normal(radii, dp_fn(-h))) / (2 * h)
        scale = np.linalg.norm(S, 2) * np.linalg.norm(dp)
        np.testing.assert_allclose(S @ dp, dn, rtol=0, atol=1e-6 * scale)
    np.testing.assert_allclose(S, S.T, atol=1e-12 * np.abs(S).max())
    np.testing.assert_allclose(S @ n, 0.0, atol=1e-12 * np.abs(S).max())
    T = tangent_basis(n)
    St = T.T @ S @ T
    kappa = np.linalg.eigvalsh(St)
    assert kappa.min() > 0
    gauss = 1.0 / np.prod(radii) ** 2 / np.sum(np.square(p / radii**2)) ** 2
    np.testing.assert_allclose(np.prod(kappa), gauss, rtol=1e-9)


@given(radii=radii_st, axis=st.integers(0, 2), sign=st.sampled_from([-1.0, 1.0]))
def test_shape_operator_at_the_vertices(radii, axis, sign):
    """At the vertex on axis i the principal curvatures are a_i / a_j^2 along the other axes
    j (the osculating ellipses' curvatures), the normal direction 0."""
    p = np.zeros(3)
    p[axis] = sign * radii[axis]
    S = np.asarray(_shape(jnp.asarray(radii), jnp.asarray(p)))
    ref = np.zeros(3)
    for j in range(3):
        if j != axis:
            ref[j] = radii[axis] / radii[j] ** 2
    np.testing.assert_allclose(S, np.diag(ref), rtol=0, atol=1e-12 * ref.max())


@given(R=st.floats(0.005, 0.5), az=angle_st, el=elev_st)
def test_shape_operator_of_a_sphere(R, az, el):
    """Equal radii: the tangent eigenvalues are both 1 / R, the normal's 0."""
    p = surface(np.full(3, R), az, el)
    S = np.asarray(_shape(jnp.full(3, R), jnp.asarray(p)))
    np.testing.assert_allclose(np.linalg.eigvalsh(S), [0.0, 1 / R, 1 / R], rtol=0, atol=1e-10 / R)
    n = p / R
    np.testing.assert_allclose(S, (np.eye(3) - np.outer(n, n)) / R, rtol=0, atol=1e-10 / R)


# ----------------------------------------------------------------------------- 4. rolling constraint


def _near_grasp(rng, dq=0.02, dx=0.002, dw=0.05):
    """(q, x_O, R_O) near the Allegro's initial grasp."""
    q = Q0 + dq * rng.uniform(-1, 1, Q0.size)
    x = X0 + dx * rng.uniform(-1, 1, 3)
    R = rot(dw * rng.uniform(-1, 1, 3))
    return q, x, R


def _fk(q):
    R, p = forward_kinematics(MODEL, jnp.asarray(q))
    return np.asarray(R), np.asarray(p)


@settings(max_examples=15)
@given(seed=seeds)
def test_rolling_constraint_is_the_material_point_velocities(allegro, seed):
    """Eq. 1 on the Allegro: J qd (hand_jacobian) is the velocity of the point fixed in each
    finger's leaf link at the contact (central differences of the forward kinematics along
    q + t qd), and G^T V (grasp_map) that of the object's material point there (the pose moved
    by x + t v, exp(t [omega]x) R), both in the contact frames; J also equals Pinocchio's joint
    Jacobians shifted to the contact points."""
    rng = np.random.default_rng(seed)
    q, x, R = _near_grasp(rng)
    qd = rng.uniform(-1, 1, Q0.size)
    v, om = 0.1 * rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    cs = contact_state(MODEL, jnp.asarray(RADII), jnp.asarray(q), jnp.asarray(x), jnp.asarray(R))
    point, frame = np.asarray(cs.point), np.asarray(cs.frame)
    J = np.asarray(hand_jacobian(MODEL, cs))
    G = np.asarray(grasp_map(cs.point, cs.frame, jnp.asarray(x)))
    leaf = list(MODEL.leaf)
    Rl, pl = _fk(q)
    local = np.einsum("fba,fb->fa", Rl[leaf], point - pl[leaf])  # leaf-frame material points
    h = 1e-6

    def finger(t):
        Rq, pq = _fk(q + t * qd)
        return pq[leaf] + np.einsum("fab,fb->fa", Rq[leaf], local)

    fd = (finger(h) - finger(-h)) / (2 * h)  # (F, 3) {U}
    np.testing.assert_allclose(J @ qd, np.einsum("fab,fa->fb", frame, fd).ravel(), atol=1e-9)
    body = (R.T @ (point - x).T).T  # object-frame material points

    def obj(t):
        return x + t * v + body @ (rot(t * om) @ R).T

    fd = (obj(h) - obj(-h)) / (2 * h)
    V = np.concatenate([v, om])
    np.testing.assert_allclose(G.T @ V, np.einsum("fab,fa->fb", frame, fd).ravel(), atol=1e-9)
    # Pinocchio's Jacobians (another URDF reader) at the same points
    Jpin = allegro[1].point_jacobians(q, point)  # (F, 3, J) {U}
    np.testing.assert_allclose(
        J, np.einsum("fak,faj->fkj", frame, Jpin).reshape(J.shape), atol=1e-12
    )


# ----------------------------------------------------------------------------- 5. Montana


def assert_rolls_by_montana(obj, f, q, x, R, rng, gap_tol=1e-14):
    """Finger f of the Allegro, touching ``obj`` (an ObjectShape or radii) after the object is
    moved along its contact normal, rolls on the fixed object (qd in the null space of its
    three rows of J, its own joints only): the contact point moves over the object at
    (K_o + I / r)^-1 (omega x n) (Montana's contact kinematics for a sphere of radius r: its
    centre c = p + r n turns about the contact at omega x (c - p), whose tangent part is
    (I + r K_o) dp), with K_o the object's shape operator at the contact, n its outward normal,
    omega the leaf's angular velocity; the gap stays 0 to first order, and the contact moves
    over the tip (relative to the leaf link) at the same velocity (no slip), staying on the
    sphere. Central differences of contact_state along q + t qd. Returns the touching state
    (cs, x)."""
    cs = contact_state(MODEL, obj, jnp.asarray(q), jnp.asarray(x), jnp.asarray(R))
    x = x - float(cs.gap[f]) * np.asarray(cs.frame[f][:, 2])  # toward the tip by the gap
    cs = contact_state(MODEL, obj, jnp.asarray(q), jnp.asarray(x), jnp.asarray(R))
    assert abs(float(cs.gap[f])) < gap_tol
    joints = list(MODEL.finger_joints[f])
    leaf = MODEL.leaf[f]
    J = np.asarray(hand_jacobian(MODEL, cs))
    _, s, Vt = np.linalg.svd(J[3 * f : 3 * f + 3][:, joints])
    assert s[-1] > 1e-3 * s[0]  # three independent rows: a one-dimensional null space
    qd = np.zeros(q.size)
    qd[joints] = Vt[-1] * (1.0 if rng.uniform() < 0.5 else -1.0)
    np.testing.assert_allclose(J[3 * f : 3 * f + 3] @ qd, 0.0, atol=1e-14)

    def state(t):
        c = contact_state(MODEL, obj, jnp.asarray(q + t * qd), jnp.asarray(x), jnp.asarray(R))
        Rk, pk = np.asarray(c.link_R), np.asarray(c.link_p)
        _, centre = _tips(MODEL, c.link_R, c.link_p)
        p = np.asarray(c.point[f])
        return p, float(c.gap[f]), np.asarray(centre[f]), Rk[leaf].T @ (p - pk[leaf])

    h = 1e-6
    (pp, gp, cp, lp), (pm, gm, cm, lm) = state(h), state(-h)
    dp, dgap, dc = (pp - pm) / (2 * h), (gp - gm) / (2 * h), (cp - cm) / (2 * h)
    # Montana's prediction
    p = np.asarray(cs.point[f])
    n = -np.asarray(cs.frame[f][:, 2])  # the object's outward normal
    K = R @ np.asarray(shapes.shape_operator(obj, jnp.asarray(R.T @ (p - x)))) @ R.T
    omega = np.asarray(_omega_jac(MODEL, cs.link_R, leaf)) @ qd
    r = float(MODEL.tip_radius[f])
    T = tangent_basis(n)
    ref = T @ np.linalg.solve(T.T @ (K + np.eye(3) / r) @ T, T.T @ np.cross(omega, n))
    assert np.linalg.norm(ref) > 1e-3  # it does move
    np.testing.assert_allclose(dp, ref, rtol=0, atol=1e-6 * np.linalg.norm(ref))
    np.testing.assert_allclose(dc, np.cross(omega, r * n), rtol=0, atol=1e-6 * np.linalg.norm(dc))
    assert abs(dgap) <= 1e-7 * np.linalg.norm(dc)
    # over the tip: the leaf-frame contact point, its velocity seen in {U}, and on the sphere
    Rl = np.asarray(cs.link_R[leaf])
    np.testing.assert_allclose(Rl @ ((lp - lm) / (2 * h)), ref, atol=1e-6 * np.linalg.norm(ref))
    tip_centre = np.asarray(MODEL.plate_p[f])
    for loc in (lp, lm):
        assert abs(np.linalg.norm(loc - tip_centre) - r) < 1e-12
    return cs, x


@pytest.mark.parametrize("f", range(4))
@settings(max_examples=8)
@given(seed=seeds)
def test_rolling_tip_moves_by_montanas_kinematics(f, seed):
    """Montana's contact kinematics on the Allegro's ellipsoid (:func:`assert_rolls_by_montana`)."""
    rng = np.random.default_rng(seed)
    q, x, R = _near_grasp(rng)
    assert_rolls_by_montana(jnp.asarray(RADII), f, q, x, R, rng)


# ----------------------------------------------------------------------------- 6. cap-coordinate rates


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


@jax.jit
def _uv_jacobians(radii, q, x, R):
    """jax.jacfwd of contact_state's uv (2F,) in q, x_O and R_O (one compile: the three
    Jacobians at once, (2F, J), (2F, 3), (2F, 3, 3))."""
    return jax.jacfwd(
        lambda q, x, R: contact_state(MODEL, radii, q, x, R).uv.reshape(-1), argnums=(0, 1, 2)
    )(q, x, R)


@settings(max_examples=20)
@given(seed=seeds, shrink=st.floats(0.7, 0.9), vel=unit3(), omega=unit3())
def test_cap_coordinate_rates_match_autodiff(seed, shrink, vel, omega):
    """plate_coordinate_rates on the Allegro (round tips: the closed form of the caps), with
    every tip centre outside the object (the ellipsoid shrunk: gaps of mm): J_uv equals
    jax.jacfwd of contact_state's uv in q, duv_dt its jvp along the object's motion x_O + t vel,
    expm(t [omega]x) R_O, whose tangent at t = 0 is (vel, [omega]x R_O) (the jvp taken as the
    forward-mode Jacobians in x_O, R_O contracted with it: one compile, not two)."""
    rng = np.random.default_rng(seed)
    q, x, R = _near_grasp(rng, dq=0.02, dx=0.001, dw=0.2)
    radii = jnp.asarray(RADII * shrink)
    args = [jnp.asarray(a) for a in (q, x, R)]
    cs = contact_state(MODEL, radii, *args)
    gap = np.asarray(cs.gap)
    assert np.all(gap > 1e-4), gap
    _, centre = _tips(MODEL, cs.link_R, cs.link_p)
    y = (np.asarray(centre) - x) @ R  # object frame
    assert np.all(np.linalg.norm(y / np.asarray(radii), axis=-1) > 1)
    vel, omega = 0.1 * vel, omega
    J_uv, duv_dt = _rates(MODEL, radii, cs, args[1], args[2], jnp.asarray(vel), jnp.asarray(omega))
    J_q, J_x, J_R = (np.asarray(a) for a in _uv_jacobians(radii, *args))
    rate_ref = J_x @ vel + np.einsum("kab,ab->k", J_R, _skew(omega) @ R)
    scale = np.abs(J_q).max()
    np.testing.assert_allclose(J_uv, J_q, rtol=1e-8, atol=1e-10 * scale)
    np.testing.assert_allclose(duv_dt, rate_ref, rtol=1e-8, atol=1e-10 * scale)
    # the rows of a finger's u, v depend on its own joints only
    for f, joints in enumerate(MODEL.finger_joints):
        other = np.setdiff1d(np.arange(Q0.size), joints)
        np.testing.assert_array_equal(np.asarray(J_uv)[2 * f : 2 * f + 2, other], 0.0)


# ----------------------------------------------------------------------------- 7. URDF vs Pinocchio


def test_allegro_bodies_are_pinocchios_merged_inertias(allegro):
    """Each moving body's mass, centre of mass and inertia about it (the leaves with their
    fixed tip links welded on) equal Pinocchio's merged body inertias."""
    hm, orc = allegro
    assert hm.n_joints == 16 and hm.leaf == (3, 7, 11, 15)
    assert hm.round_tips == (True,) * 4
    np.testing.assert_array_equal(hm.tip_radius, 0.012)
    for j in range(hm.n_joints):
        m, c, I = orc.body_inertial(j)
        assert abs(hm.mass[j] - m) <= 1e-15 * m, hm.link_names[j]
        np.testing.assert_allclose(hm.com[j], c, rtol=0, atol=1e-15)
        np.testing.assert_allclose(hm.inertia[j], I, rtol=0, atol=1e-12 * np.abs(I).max())
    # the tips' mass is in the leaves': 0.0096 + 0.0168 (index), 0.0388 + 0.0168 (thumb)
    np.testing.assert_allclose(hm.mass[[3, 15]], [0.0264, 0.0556], rtol=1e-12)


@settings(max_examples=10)
@given(seed=seeds)
def test_allegro_tip_frames_vs_pinocchio(allegro, seed):
    """At random q within the limits: the link frames equal Pinocchio's joint placements, and
    the tips' frames and sphere centres (plate_boxes) the placements of the link_*_tip frames
    (the URDF's spheres sit at those links' origins); with the config's tip_axis, the same
    centres and the tip z along the axis in the tip link's frame."""
    hm, orc = allegro
    rng = np.random.default_rng(seed)
    q = rng.uniform(hm.lower, hm.upper)
    R, p = forward_kinematics(hm, jnp.asarray(q))
    Rp, pp = orc.link_poses(q)
    np.testing.assert_allclose(R, Rp, atol=1e-14)
    np.testing.assert_allclose(p, pp, atol=1e-14)
    R_tip, centre = (np.asarray(a) for a in _tips(hm, R, p))
    Rf, pf = orc.frame_poses(TIP_LINKS, q)
    np.testing.assert_allclose(centre, pf, atol=1e-14)
    np.testing.assert_allclose(R_tip, Rf, atol=1e-14)
    R_set, centre_set = (np.asarray(a) for a in _tips(MODEL, R, p))
    np.testing.assert_allclose(centre_set, pf, atol=1e-14)
    axis = np.array([1.0, 0.0, 1.0]) / math.sqrt(2)
    np.testing.assert_allclose(R_set[:, :, 2], Rf @ axis, atol=1e-14)


# ----------------------------------------------------------------------------- 8. synthetic URDF


def _inertial(m, xyz="0 0 0", rpy="0 0 0", I=(2e-5, 3e-5, 4e-5, 1e-6, -2e-6, 3e-6)):
    ixx, iyy, izz, ixy, ixz, iyz = I
    return (
        f'<inertial><origin xyz="{xyz}" rpy="{rpy}"/><mass value="{m}"/>'
        f'<inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="{ixy}" ixz="{ixz}" iyz="{iyz}"/>'
        "</inertial>"
    )


def _coll(geom, xyz="0 0 0", rpy="0 0 0"):
    return f'<collision><origin xyz="{xyz}" rpy="{rpy}"/><geometry>{geom}</geometry></collision>'


SPHERE_A = _coll('<sphere radius="0.01"/>', "0.001 0.002 0.003", "0.5 0.1 -0.2")
SPHERE_B = _coll('<sphere radius="0.008"/>', "0 0.001 0.004", "0 0 0")
BOX = _coll('<box size="0.02 0.03 0.01"/>', "0 0 0.01")


def _synthetic_urdf(a2=BOX, a2_tip=SPHERE_A) -> str:
    """Three fingers: a (two revolute joints, then a fixed tip link with a sphere: the leaf
    a2 also carries a box), b (one revolute joint hung on a link welded to the palm, then two
    fixed joints in a chain to the link with the sphere, and a fixed sibling with mass only)
    and c (a plate). ``a2``, ``a2_tip``: the collisions of finger a's last two links."""
    rev = '<limit lower="-2" upper="2" effort="3" velocity="4"/>'

    def joint(name, kind, parent, child, xyz, rpy, axis=None):
        ax = f'<axis xyz="{axis}"/>' if axis else ""
        lim = rev if kind == "revolute" else ""
        return (
            f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/>{ax}{lim}</joint>'
        )

    links = [
        f'<link name="palm">{_inertial(0.3)}</link>',
        f'<link name="mount">{_inertial(0.02, "0.001 0 0")}</link>',
        f'<link name="a1">{_inertial(0.05, "0 0.002 0.02", "0.3 0 0.1")}</link>',
        f'<link name="a2">{_inertial(0.04, "0.001 0 0.015", "0 0.2 0")}{a2}</link>',
        f'<link name="a2_tip">{_inertial(0.015, "0.001 -0.002 0.003", "0.1 0.2 0.3", (1e-6, 2e-6, 3e-6, 1e-7, 0, -1e-7))}{a2_tip}</link>',
        f'<link name="b1">{_inertial(0.03, "0 0 0.01")}</link>',
        f'<link name="b1_x">{_inertial(0.01, "0.002 0 0.001", "0.4 -0.1 0.2")}</link>',
        f'<link name="b1_y">{_inertial(0.012, "0 0.003 0", "0 0 0.7", (4e-6, 3e-6, 2e-6, 0, 1e-7, 0))}{SPHERE_B}</link>',
        f'<link name="b1_s">{_inertial(0.005, "0.004 0.004 0")}</link>',
        f'<link name="c1">{_inertial(0.06, "0 0 0.02")}{BOX}</link>',
    ]
    joints = [
        joint("j_mount", "fixed", "palm", "mount", "0.01 -0.02 0.005", "0.3 -0.2 0.5"),
        joint("j_a1", "revolute", "palm", "a1", "0 0.03 0.01", "0.1 0.2 -0.3", "0 1 0"),
        joint("j_a2", "revolute", "a1", "a2", "0 0 0.05", "0 0 0", "1 0 0.5"),
        joint("j_a2_tip", "fixed", "a2", "a2_tip", "0.002 0.001 0.04", "0.2 -0.4 0.1"),
        joint("j_b1", "revolute", "mount", "b1", "0.02 0 0.01", "0 0.4 0", "0 0 1"),
        joint("j_b1_x", "fixed", "b1", "b1_x", "0 0 0.03", "0.3 0 0.2"),
        joint("j_b1_y", "fixed", "b1_x", "b1_y", "0.005 0 0.02", "0 -0.5 0.1"),
        joint("j_b1_s", "fixed", "b1", "b1_s", "0.01 0.01 0", "0 0 1.0"),
        joint("j_c1", "revolute", "palm", "c1", "-0.02 0 0.01", "0 0 0.2", "1 0 0"),
    ]
    return (
        '<?xml version="1.0"?>\n<robot name="synthetic">\n'
        + "\n".join(links + joints)
        + "\n</robot>\n"
    )


def test_synthetic_fixed_joints_vs_pinocchio(tmp_path):
    """Fixed joints on a synthetic URDF, against Pinocchio: welded links' inertias merged into
    their bodies (a chain of two fixed joints and a sibling), a revolute joint hung on a link
    welded to the palm, the tips' frames (the collision origin composed with the fixed
    joints') and sphere centres, and a plate finger beside the round ones."""
    path = tmp_path / "synthetic.urdf"
    path.write_text(_synthetic_urdf())
    hm = load_hand(path)
    orc = PinOracle(hm, path)
    assert hm.joint_names == ("j_a1", "j_a2", "j_b1", "j_c1")
    assert hm.link_names == ("a1", "a2", "b1", "c1")
    assert hm.leaf == (1, 2, 3) and hm.finger_joints == ((0, 1), (2,), (3,))
    assert hm.round_tips == (True, True, False)
    np.testing.assert_array_equal(hm.tip_radius, [0.01, 0.008, 0.0])
    np.testing.assert_allclose(hm.plate_size, [[0.02] * 3, [0.016] * 3, [0.02, 0.03, 0.01]])
    np.testing.assert_allclose(hm.tip_cap, [math.pi / 2, math.pi / 2, 0.0])
    for j in range(hm.n_joints):
        m, c, I = orc.body_inertial(j)
        assert abs(hm.mass[j] - m) <= 1e-14 * m, hm.link_names[j]
        np.testing.assert_allclose(hm.com[j], c, rtol=0, atol=1e-15)
        np.testing.assert_allclose(hm.inertia[j], I, rtol=0, atol=1e-12 * np.abs(I).max())
    np.testing.assert_allclose(hm.mass[[1, 2]], [0.055, 0.057], rtol=1e-12)
    # the collision frames in the tip links' frames (independent of the reader)
    colls = {
        0: ("a2_tip", [0.001, 0.002, 0.003], [0.5, 0.1, -0.2]),
        1: ("b1_y", [0.0, 0.001, 0.004], [0.0, 0.0, 0.0]),
        2: ("c1", [0.0, 0.0, 0.01], [0.0, 0.0, 0.0]),
    }
    rng = np.random.default_rng(4)
    for q in rng.uniform(-2, 2, (5, hm.n_joints)):
        R, p = forward_kinematics(hm, jnp.asarray(q))
        Rp, pp = orc.link_poses(q)
        np.testing.assert_allclose(R, Rp, atol=1e-14)
        np.testing.assert_allclose(p, pp, atol=1e-14)
        R_tip, centre = (np.asarray(a) for a in _tips(hm, R, p))
        Rf, pf = orc.frame_poses([colls[f][0] for f in range(3)], q)
        for f in range(3):
            _, xyz, rpy = colls[f]
            np.testing.assert_allclose(R_tip[f], Rf[f] @ pin.rpy.rpyToMatrix(*rpy), atol=1e-14)
            np.testing.assert_allclose(centre[f], pf[f] + Rf[f] @ xyz, atol=1e-14)


def test_synthetic_mixed_hand_contacts_and_settings(tmp_path):
    """A hand with round tips and a plate: contact_state gives each finger its own kind (the
    round tips' contacts the nearest points of the posed ellipsoid to the sphere centres placed
    by Pinocchio, the plate's the support point of its face normal and the plane distance),
    and the tip settings change the round tips only."""
    path = tmp_path / "synthetic.urdf"
    path.write_text(_synthetic_urdf())
    hm = load_hand(path)
    orc = PinOracle(hm, path)
    q = np.array([0.4, -0.3, 0.7, 0.2])
    Rf, pf = orc.frame_poses(["a2_tip", "b1_y", "c1"], q)
    centres = [pf[0] + Rf[0] @ [0.001, 0.002, 0.003], pf[1] + Rf[1] @ [0.0, 0.001, 0.004]]
    n_plate = Rf[2][:, 2]  # the box's +z, its face normal (toward the object)
    face = pf[2] + Rf[2] @ [0.0, 0.0, 0.01 + 0.005]
    radii = np.array([0.02, 0.015, 0.012])
    R_O = rot([0.3, -0.5, 0.8])
    x_O = np.mean([*centres, face], axis=0) + np.array([0.01, -0.02, 0.03])
    for c in centres:  # the oracle's domain: centres outside
        assert np.linalg.norm(R_O.T @ (c - x_O) / radii) > 1
    cs = contact_state(hm, jnp.asarray(radii), jnp.asarray(q), jnp.asarray(x_O), jnp.asarray(R_O))
    point, frame, gap = np.asarray(cs.point), np.asarray(cs.frame), np.asarray(cs.gap)
    for f, (c, r) in enumerate(zip(centres, (0.01, 0.008), strict=True)):
        ref, dist = nearest_on_ellipsoid(radii, c, R=R_O, x=x_O)
        np.testing.assert_allclose(point[f], ref, atol=1e-12)
        assert abs(gap[f] - (dist - r)) < 1e-12
        np.testing.assert_allclose(frame[f][:, 2], (ref - c) / dist, atol=1e-10)
    m = -R_O.T @ n_plate  # the outward normal at the plate's contact, object frame
    support = x_O + R_O @ (radii**2 * m / np.linalg.norm(radii * m))
    np.testing.assert_allclose(point[2], support, atol=1e-14)
    np.testing.assert_allclose(frame[2], Rf[2], atol=1e-14)
    assert abs(gap[2] - (n_plate @ (x_O - face) - np.linalg.norm(radii * m))) < 1e-14
    # the tip settings: the round tips' frames and caps, never the plate's
    hs = with_hand_settings(hm, tip_axis=[0.0, 1.0, 1.0], tip_cap_deg=40.0)
    np.testing.assert_allclose(hs.plate_R[:2, :, 2], np.tile([0, 1, 1], (2, 1)) / math.sqrt(2))
    np.testing.assert_array_equal(hs.plate_R[2], hm.plate_R[2])
    np.testing.assert_allclose(hs.tip_cap, [math.radians(40.0)] * 2 + [0.0])
    np.testing.assert_allclose(
        plate_half_size(hs), [[0.01 * math.radians(40.0)] * 2, [0.008 * math.radians(40.0)] * 2,
                              [0.01, 0.015]],
    )  # fmt: skip


@pytest.mark.parametrize(
    ("a2", "a2_tip", "found"),
    [
        (BOX, SPHERE_A + SPHERE_A, "2 spheres"),  # two spheres on the tip link
        (SPHERE_A, SPHERE_A, "2 spheres"),  # one each on the leaf and its welded tip
        ("", "", "0 spheres and 0 boxes"),  # neither
        (_coll('<cylinder radius="0.01" length="0.02"/>'), "", "0 spheres and 0 boxes"),
        (BOX, BOX, "0 spheres and 2 boxes"),  # two plates
    ],
)
def test_synthetic_tip_geometry_errors(tmp_path, a2, a2_tip, found):
    """A finger's last body must carry one sphere, or else one box: the error names the leaf
    link (its collisions, with those of the links welded to it) and what it found."""
    path = tmp_path / "bad.urdf"
    path.write_text(_synthetic_urdf(a2=a2, a2_tip=a2_tip))
    with pytest.raises(ConfigError) as err:
        load_hand(path)
    assert err.value.key == "link[a2].collision"
    assert str(path) in str(err.value) and found in str(err.value)


def test_synthetic_sphere_radius_must_be_positive(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text(_synthetic_urdf(a2_tip=_coll('<sphere radius="0"/>')))
    with pytest.raises(ConfigError, match=r"link\[a2_tip\]\.collision\.sphere\.radius"):
        load_hand(path)


# ----------------------------------------------------------------------------- 9. hand settings


@given(axis=unit3().filter(lambda a: np.linalg.norm(a) > 1e-3), cap=st.floats(1.0, 90.0))
def test_with_hand_settings_on_round_tips(axis, cap):
    """tip_axis sets every round tip's frame z to the normalised axis (an orthonormal,
    right-handed frame; the sphere centre unchanged), tip_cap_deg the caps' half-angle, and
    plate_half_size is r times it; the rest of the model unchanged."""
    raw = load_hand(ALLEGRO_URDF)
    hm = with_hand_settings(raw, tip_axis=axis.tolist(), tip_cap_deg=cap)
    z = axis / np.linalg.norm(axis)
    for f in range(hm.n_fingers):
        E = hm.plate_R[f]
        np.testing.assert_allclose(E[:, 2], z, atol=1e-15)
        np.testing.assert_allclose(E.T @ E, np.eye(3), atol=1e-14)
        assert abs(np.linalg.det(E) - 1) < 1e-14
    np.testing.assert_array_equal(hm.plate_p, raw.plate_p)
    np.testing.assert_allclose(hm.tip_cap, math.radians(cap))
    np.testing.assert_allclose(plate_half_size(hm), np.full((4, 2), 0.012 * math.radians(cap)))
    np.testing.assert_array_equal(hm.effort, raw.effort)
    for name in ("mass", "com", "inertia", "origin_R", "origin_p", "axis", "tip_radius"):
        np.testing.assert_array_equal(getattr(hm, name), getattr(raw, name))


def test_with_hand_settings_effort_and_defaults():
    raw = load_hand(ALLEGRO_URDF)
    np.testing.assert_array_equal(raw.effort, 15.0)
    np.testing.assert_allclose(raw.tip_cap, math.pi / 2)
    np.testing.assert_array_equal(raw.plate_R, np.tile(np.eye(3), (4, 1, 1)))  # the URDF's
    assert with_hand_settings(raw) is raw
    hm = with_hand_settings(raw, effort=0.7)
    assert hm.effort.shape == (16,)
    np.testing.assert_array_equal(hm.effort, 0.7)
    per_joint = np.linspace(0.1, 1.6, 16)
    np.testing.assert_array_equal(with_hand_settings(raw, effort=per_joint).effort, per_joint)
    # the config's settings
    np.testing.assert_array_equal(MODEL.effort, 0.7)
    np.testing.assert_allclose(MODEL.tip_cap, math.radians(70.0))
    np.testing.assert_allclose(MODEL.plate_R[:, :, 2], np.tile([1, 0, 1], (4, 1)) / math.sqrt(2))


def test_with_hand_settings_leaves_plates_alone():
    """A plate hand: the tip settings change nothing (no round tips), effort still applies."""
    raw = load_hand(PLATE_URDF)
    assert raw.round_tips == (False,) * raw.n_fingers
    np.testing.assert_array_equal(raw.tip_radius, 0.0)
    np.testing.assert_array_equal(raw.tip_cap, 0.0)
    np.testing.assert_array_equal(plate_half_size(raw), raw.plate_size[:, :2] / 2)
    hm = with_hand_settings(raw, tip_axis=[1.0, 0.0, 1.0], tip_cap_deg=70.0)
    for name in ("plate_R", "plate_p", "plate_size", "tip_radius", "tip_cap", "effort"):
        np.testing.assert_array_equal(getattr(hm, name), getattr(raw, name))
    np.testing.assert_array_equal(plate_half_size(hm), raw.plate_size[:, :2] / 2)
    np.testing.assert_array_equal(plate_half_size(hm, 0.001), raw.plate_size[:, :2] / 2 - 0.001)
    hm = with_hand_settings(raw, effort=2.0, tip_axis=[0.0, 0.0, 1.0], tip_cap_deg=30.0)
    np.testing.assert_array_equal(hm.effort, 2.0)
    np.testing.assert_array_equal(hm.plate_R, raw.plate_R)


@pytest.mark.parametrize("exponent", [2.0, 4.0])
@settings(max_examples=10)
@given(seed=seeds, lift=st.floats(0.0, 0.02))
def test_lifted_round_tip_gap_is_the_spheres_distance(exponent, seed, lift):
    """collision.plate_object_gap (a lifted finger's clearance in finger gaiting and in
    ``jaxmanip check``) of a round tip is its sphere's distance to the object, here the tip
    moved ``lift`` off a touching state along its normal: ``lift`` itself (the sphere's bounding
    box would reach into the object while the sphere touches it: negative)."""
    from jaxmanip.kernels.collision import plate_object_gap
    from jaxmanip.kernels.shape import ObjectShape

    obj = ObjectShape(jnp.asarray(RADII), exponent)
    rng = np.random.default_rng(seed)
    q, x, R = _near_grasp(rng)
    f = int(rng.integers(4))
    cs = contact_state(MODEL, obj, jnp.asarray(q), jnp.asarray(x), jnp.asarray(R))
    n = np.asarray(cs.frame[f][:, 2])  # into the object
    x = x - float(cs.gap[f]) * n + lift * n  # touching, then the object moved off by lift
    cs = contact_state(MODEL, obj, jnp.asarray(q), jnp.asarray(x), jnp.asarray(R))
    gap = np.asarray(
        plate_object_gap(MODEL, obj, jnp.asarray(x), jnp.asarray(R), cs.link_R, cs.link_p)
    )
    np.testing.assert_allclose(gap, np.asarray(cs.gap), atol=1e-12)
    # moving the object straight away along the normal opens the gap by lift (to first order
    # in the object's curvature over the small offset; exact for the touching point's plane)
    assert abs(gap[f] - lift) <= 1e-3 * lift + 1e-9
