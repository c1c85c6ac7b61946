"""Tests for jaxmanip.kernels.geometry: SO(3) helpers, rho (eq. 12), the edge trajectory (13-18),
subgoal sampling. Oracles are independent numpy formulas and finite differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxmanip.kernels import geometry as g

BATCHES = [(), (1,), (3, 2)]
seeds = st.integers(min_value=0, max_value=2**32 - 1)

# Jitted entry points (one compile per shape instead of op-by-op dispatch; also the path the
# planner uses). Tests of eager behaviour call `g.*` directly.
hat = jax.jit(g.hat)
so3_exp = jax.jit(g.so3_exp)
so3_log = jax.jit(g.so3_log)
quat_wxyz_from_matrix = jax.jit(g.quat_wxyz_from_matrix)
matrix_from_quat_wxyz = jax.jit(g.matrix_from_quat_wxyz)
rotation_angle = jax.jit(g.rotation_angle)
rho = jax.jit(g.rho)
angles_from = jax.jit(jax.vmap(g.rotation_angle, (None, 0)))  # (3,3), (n,3,3) -> (n,)


# ----------------------------------------------------------------------------------------------
# Independent numpy oracles and random inputs.


def np_hat(v):
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = np.zeros_like(x)
    return np.stack(
        [np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2
    )


def np_rodrigues(omega):
    """exp(hat(omega)) by Rodrigues' formula (angle > 0 assumed)."""
    theta = np.linalg.norm(omega, axis=-1)[..., None, None]
    K = np_hat(omega) / theta
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + np.sin(theta) * K + (1 - np.cos(theta)) * (K @ K)


def np_quat_to_matrix(q):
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


def rand_unit(rng, shape):
    v = rng.normal(size=(*shape, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rand_rot(rng, shape):
    return np_quat_to_matrix(rng.normal(size=(*shape, 4)))


def rand_rotvec(rng, shape, max_angle):
    return rand_unit(rng, shape) * rng.uniform(0.01, max_angle, size=(*shape, 1))


def assert_orthonormal(R, atol=1e-12):
    R = np.asarray(R)
    eye = np.broadcast_to(np.eye(3), R.shape)
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, eye, atol=atol)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=atol)


def all_finite(tree):
    return all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(tree))


# ----------------------------------------------------------------------------------------------
# SO(3).


@pytest.mark.parametrize("batch", BATCHES)
@given(seed=seeds)
def test_hat_is_cross_product(batch, seed):
    rng = np.random.default_rng(seed)
    v, u = rng.normal(size=(*batch, 3)), rng.normal(size=(*batch, 3))
    H = hat(jnp.asarray(v))
    assert H.shape == (*batch, 3, 3)
    np.testing.assert_allclose((H @ u[..., None])[..., 0], np.cross(v, u), atol=1e-14)
    np.testing.assert_allclose(H, -np.swapaxes(np.asarray(H), -1, -2), atol=0)


@pytest.mark.parametrize("batch", BATCHES)
@given(seed=seeds)
def test_so3_exp_matches_rodrigues_and_log_inverts_it(batch, seed):
    rng = np.random.default_rng(seed)
    omega = rand_rotvec(rng, batch, np.pi - 1e-3)
    R = so3_exp(jnp.asarray(omega))
    assert R.shape == (*batch, 3, 3)
    np.testing.assert_allclose(R, np_rodrigues(omega), atol=1e-12)
    assert_orthonormal(R)
    back = so3_log(R)
    assert back.shape == (*batch, 3)
    np.testing.assert_allclose(back, omega, atol=1e-9)


def test_so3_exp_log_at_identity_and_gradients_finite():
    z = jnp.zeros(3)
    np.testing.assert_allclose(so3_exp(z), np.eye(3), atol=0)
    np.testing.assert_allclose(so3_log(jnp.eye(3)), np.zeros(3), atol=0)
    assert all_finite(jax.jit(jax.jacfwd(g.so3_exp))(z))
    assert all_finite(jax.jit(jax.jacrev(g.so3_exp))(z))
    assert all_finite(jax.jit(jax.jacrev(g.so3_log))(jnp.eye(3)))


@pytest.mark.parametrize("batch", BATCHES)
@given(seed=seeds)
def test_quaternion_round_trip(batch, seed):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(*batch, 4))
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., :1] < 0, -q, q)  # canonical sign w >= 0
    R = matrix_from_quat_wxyz(jnp.asarray(q))
    assert R.shape == (*batch, 3, 3)
    np.testing.assert_allclose(R, np_quat_to_matrix(q), atol=1e-13)
    q_back = quat_wxyz_from_matrix(R)
    assert q_back.shape == (*batch, 4)
    np.testing.assert_allclose(q_back, q, atol=1e-12)
    assert np.all(np.asarray(q_back)[..., 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q_back, axis=-1), 1.0, atol=1e-13)
    np.testing.assert_allclose(matrix_from_quat_wxyz(q_back), R, atol=1e-13)


@pytest.mark.parametrize("batch", BATCHES)
@given(seed=seeds)
def test_rotation_angle_matches_arccos_away_from_0_and_pi(batch, seed):
    rng = np.random.default_rng(seed)
    R_A = rand_rot(rng, batch)
    angle = rng.uniform(0.05, np.pi - 0.05, size=batch)
    R_B = R_A @ np_rodrigues(rand_unit(rng, batch) * angle[..., None])
    got = rotation_angle(jnp.asarray(R_A), jnp.asarray(R_B))
    assert got.shape == batch
    M = np.swapaxes(R_A, -1, -2) @ R_B
    arccos = np.arccos(np.clip((np.trace(M, axis1=-2, axis2=-1) - 1) / 2, -1, 1))
    np.testing.assert_allclose(got, arccos, atol=1e-10)
    np.testing.assert_allclose(got, angle, atol=1e-10)
    np.testing.assert_allclose(got, np.linalg.norm(so3_log(jnp.asarray(M)), axis=-1), atol=1e-10)


@given(seed=seeds, log_delta=st.floats(min_value=-9, max_value=-2))
def test_rotation_angle_exact_at_zero_and_accurate_near_pi(seed, log_delta):
    rng = np.random.default_rng(seed)
    R_A = jnp.asarray(rand_rot(rng, ()))
    assert float(rotation_angle(R_A, R_A)) < 1e-15
    k = rand_unit(rng, ())
    delta = 10.0**log_delta
    # Small angles: arccos would lose half the digits here.
    R_small = R_A @ so3_exp(jnp.asarray(delta * k))
    np.testing.assert_allclose(rotation_angle(R_A, R_small), delta, rtol=1e-6)
    # Near pi.
    R_B = R_A @ so3_exp(jnp.asarray((np.pi - delta) * k))
    np.testing.assert_allclose(rotation_angle(R_A, R_B), np.pi - delta, atol=1e-12)
    np.testing.assert_allclose(rotation_angle(R_B, R_A), np.pi - delta, atol=1e-12)


def test_rotation_angle_exactly_pi_and_gradients_finite():
    flip = jnp.diag(jnp.array([1.0, -1.0, -1.0]))
    assert float(rotation_angle(jnp.eye(3), flip)) == pytest.approx(np.pi, abs=1e-15)
    for R_B in (jnp.eye(3), flip):
        grad = jax.jit(jax.grad(g.rotation_angle, argnums=(0, 1)))(jnp.eye(3), R_B)
        assert all_finite(grad)


# ----------------------------------------------------------------------------------------------
# rho, eq. (12).


def _pose(rng, batch):
    return jnp.asarray(rng.normal(size=(*batch, 3))), jnp.asarray(rand_rot(rng, batch))


@pytest.mark.parametrize("batch", BATCHES)
@given(seed=seeds, w_p=st.floats(0.1, 10.0), w_phi=st.floats(0.1, 10.0))
def test_rho_is_a_metric(batch, seed, w_p, w_phi):
    rng = np.random.default_rng(seed)
    (pA, RA), (pB, RB), (pC, RC) = _pose(rng, batch), _pose(rng, batch), _pose(rng, batch)
    ab = rho(pA, RA, pB, RB, w_p, w_phi)
    assert ab.shape == batch
    # Oracle: eq. (12) literally.
    M = np.swapaxes(np.asarray(RA), -1, -2) @ np.asarray(RB)
    lit = w_p * np.linalg.norm(pB - pA, axis=-1) + w_phi * np.arccos(
        np.clip((np.trace(M, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    )
    np.testing.assert_allclose(ab, lit, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(ab, rho(pB, RB, pA, RA, w_p, w_phi), atol=1e-12)
    assert np.all(np.asarray(ab) > 0)
    assert np.all(np.asarray(rho(pA, RA, pA, RA, w_p, w_phi)) < 1e-14)
    ac = rho(pA, RA, pC, RC, w_p, w_phi)
    bc = rho(pB, RB, pC, RC, w_p, w_phi)
    assert np.all(np.asarray(ac) <= np.asarray(ab + bc) + 1e-12)
    # Zero only at equal poses: a pure rotation or a pure translation is positive.
    assert np.all(np.asarray(rho(pA, RA, pA, RB, w_p, w_phi)) > 0)
    assert np.all(np.asarray(rho(pA, RA, pB, RA, w_p, w_phi)) > 0)


def test_rho_gradient_finite_at_equal_poses():
    p, R = jnp.array([0.1, -0.2, 0.3]), jnp.eye(3)
    grad = jax.jit(jax.grad(g.rho, argnums=(0, 1, 2, 3)))(p, R, p, R, 1.0, 0.5)
    assert all_finite(grad)


# ----------------------------------------------------------------------------------------------
# The edge trajectory, eqs. (13)-(18).


def _edge(rng, max_angle=np.pi - 1e-2):
    pA, pB = rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.1
    RA = rand_rot(rng, ())
    RB = RA @ np_rodrigues(rand_rotvec(rng, (), max_angle))
    dT = rng.uniform(0.3, 2.0)
    return tuple(jnp.asarray(x) for x in (pA, RA, pB, RB)), dT


traj = jax.jit(g.edge_trajectory)
traj_pose_ad = jax.jit(  # d(pos, rot)/dt by forward-mode AD
    jax.jacfwd(lambda *a: (lambda x: (x.pos, x.rot))(g.edge_trajectory(*a)), argnums=4)
)
edge_times_31 = jax.jit(lambda dT: g.edge_times(31, dT))
sampled_edge = jax.jit(jax.vmap(g.edge_trajectory, (None, None, None, None, 0, None)))


def test_smoothstep_values_and_derivatives():
    s = jnp.linspace(-0.2, 1.2, 29)
    d, d_s, d_ss = g.smoothstep(s)
    np.testing.assert_allclose(d, 3 * s**2 - 2 * s**3, atol=1e-15)
    d_fn = jax.grad(lambda x: g.smoothstep(x)[0])
    np.testing.assert_allclose(d_s, jax.jit(jax.vmap(d_fn))(s), atol=1e-14)
    np.testing.assert_allclose(d_ss, jax.jit(jax.vmap(jax.grad(d_fn)))(s), atol=1e-13)
    ends = g.smoothstep(jnp.array([0.0, 1.0]))
    np.testing.assert_array_equal(ends[0], [0.0, 1.0])
    np.testing.assert_array_equal(ends[1], [0.0, 0.0])


@given(seed=seeds)
def test_edge_boundary_conditions_17_18(seed):
    rng = np.random.default_rng(seed)
    (pA, RA, pB, RB), dT = _edge(rng)
    s0, s1 = traj(pA, RA, pB, RB, 0.0, dT), traj(pA, RA, pB, RB, dT, dT)
    np.testing.assert_allclose(s0.pos, pA, atol=1e-15)
    np.testing.assert_allclose(s1.pos, pB, atol=1e-14)
    np.testing.assert_allclose(s0.rot, RA, atol=1e-14)
    np.testing.assert_allclose(s1.rot, RB, atol=1e-10)
    for s in (s0, s1):
        np.testing.assert_allclose(s.vel, 0.0, atol=1e-14)
        np.testing.assert_allclose(s.omega, 0.0, atol=1e-14)
    # Accelerations are nonzero at the ends (d'' = +-6/dT^2): the cubic has no jerk limit.
    np.testing.assert_allclose(s0.acc, 6 / dT**2 * (pB - pA), atol=1e-12)


def _vee_log(R):
    return so3_log(R)


@given(seed=seeds, s=st.floats(0.02, 0.98))
def test_edge_derivatives_match_finite_differences(seed, s):
    rng = np.random.default_rng(seed)
    (pA, RA, pB, RB), dT = _edge(rng)
    t, h = s * dT, 1e-5

    def at(tt):
        return traj(pA, RA, pB, RB, tt, dT)

    x0, xp, xm = (jax.tree_util.tree_map(np.asarray, at(tt)) for tt in (t, t + h, t - h))
    # Central differences: truncation h^2/6 |x'''| (up to ~1e-7 at 15 rad/s), round-off ~1e-11.
    fd = dict(rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(x0.vel, (xp.pos - xm.pos) / (2 * h), **fd)
    np.testing.assert_allclose(x0.acc, (xp.vel - xm.vel) / (2 * h), **fd)
    np.testing.assert_allclose(x0.acc, (xp.pos - 2 * x0.pos + xm.pos) / h**2, atol=1e-4)
    # Palm-frame angular velocity: R(t+h) R(t-h)^T = exp(2 h hat(omega)) + O(h^3).
    omega_fd = _vee_log(xp.rot @ xm.rot.T) / (2 * h)
    np.testing.assert_allclose(x0.omega, omega_fd, **fd)
    # And dR/dt = hat(omega) R (palm frame, left multiplication).
    np.testing.assert_allclose((xp.rot - xm.rot) / (2 * h), hat(x0.omega) @ x0.rot, **fd)
    np.testing.assert_allclose(x0.alpha, (xp.omega - xm.omega) / (2 * h), **fd)
    # Forward-mode derivatives through the pose agree with the analytic ones to round-off.
    pos_dot, rot_dot = traj_pose_ad(pA, RA, pB, RB, jnp.asarray(t), dT)
    np.testing.assert_allclose(x0.vel, pos_dot, atol=1e-12)
    np.testing.assert_allclose(rot_dot, hat(x0.omega) @ x0.rot, atol=1e-10)


@given(seed=seeds)
def test_edge_rotation_orthonormal_and_on_the_geodesic(seed):
    rng = np.random.default_rng(seed)
    (pA, RA, pB, RB), dT = _edge(rng)
    ts = edge_times_31(dT)
    xs = sampled_edge(pA, RA, pB, RB, ts, dT)
    assert_orthonormal(xs.rot)
    # The rotation angle from R_A grows as d(t) phi_E (eq. 14).
    d = np.asarray(g.smoothstep(ts / dT)[0])
    phi_E = float(rotation_angle(RA, RB))
    angles = angles_from(RA, xs.rot)
    np.testing.assert_allclose(angles, d * phi_E, atol=1e-9)
    # Positions on the segment, also at d(t).
    np.testing.assert_allclose(xs.pos, pA + d[:, None] * (pB - pA), atol=1e-14)


def test_edge_identical_endpoints_constant_and_differentiable():
    rng = np.random.default_rng(0)
    p, R = jnp.asarray(rng.normal(size=3)), jnp.asarray(rand_rot(rng, ()))
    ts = g.edge_times(11, 1.0)
    xs = jax.jit(jax.vmap(lambda t: g.edge_trajectory(p, R, p, R, t, 1.0)))(ts)
    assert all_finite(xs)
    np.testing.assert_allclose(xs.pos, np.broadcast_to(p, (11, 3)), atol=0)
    np.testing.assert_allclose(xs.rot, np.broadcast_to(R, (11, 3, 3)), atol=1e-15)
    for field in (xs.vel, xs.omega, xs.acc, xs.alpha):
        np.testing.assert_allclose(field, 0.0, atol=0)

    def scalar(pA, RA, pB, RB, t):
        x = g.edge_trajectory(pA, RA, pB, RB, t, 1.0)
        return (
            jnp.sum(x.pos) + jnp.sum(x.rot) + jnp.sum(x.vel)
            + jnp.sum(x.omega) + jnp.sum(x.acc) + jnp.sum(x.alpha)
        )  # fmt: skip

    grad_fn = jax.jit(jax.grad(scalar, argnums=(0, 1, 2, 3, 4)))
    for t in (0.0, 0.3, 1.0):
        grad = grad_fn(p, R, p, R, jnp.asarray(t))
        assert all_finite(grad)


def test_edge_times():
    ts = g.edge_times(51, 1.3)
    assert ts.shape == (51,)
    assert float(ts[0]) == 0.0 and float(ts[-1]) == 1.3
    np.testing.assert_allclose(np.diff(ts), 1.3 / 50, rtol=1e-12)
    assert g.edge_times(5, jnp.float32(2.0)).dtype == jnp.float32
    assert float(jax.jit(g.edge_times, static_argnums=0)(3, 2.0)[-1]) == 2.0
    with pytest.raises(ValueError, match="steps"):
        g.edge_times(1, 1.0)


@pytest.mark.parametrize("batch", BATCHES)
def test_edge_trajectory_broadcasts_over_leading_axes(batch):
    rng = np.random.default_rng(1)
    pA, pB = rng.normal(size=(*batch, 3)), rng.normal(size=(*batch, 3))
    RA = rand_rot(rng, batch)
    RB = RA @ np_rodrigues(rand_rotvec(rng, batch, 2.0))
    t = rng.uniform(0, 1.5, size=batch)
    args = [jnp.asarray(x) for x in (pA, RA, pB, RB, t)]
    got = traj(*args, 1.5)
    assert got.pos.shape == (*batch, 3) and got.rot.shape == (*batch, 3, 3)
    for idx in np.ndindex(*batch):  # each element equals the single (unbatched) call
        want = traj(*(a[idx] for a in args), 1.5)
        jax.tree_util.tree_map(
            lambda a, b, idx=idx: np.testing.assert_allclose(a[idx], b, atol=1e-14), got, want
        )


def test_edge_trajectory_vmap_equals_stacked_calls_and_no_recompile():
    rng = np.random.default_rng(2)
    (pA, RA, pB, RB), dT = _edge(rng)
    ts = g.edge_times(7, dT)
    batched = sampled_edge(pA, RA, pB, RB, ts, dT)
    stacked = jax.tree_util.tree_map(
        lambda *xs: jnp.stack(xs), *[traj(pA, RA, pB, RB, t, dT) for t in ts]
    )
    jax.tree_util.tree_map(
        lambda a, b: np.testing.assert_allclose(a, b, atol=1e-14), batched, stacked
    )

    traces = []

    def counted(*args):
        traces.append(1)
        return g.edge_trajectory(*args)

    f = jax.jit(counted)  # a fresh wrapper: jit caches are shared per wrapped function
    f(pA, RA, pB, RB, ts[3], dT)
    (pA2, RA2, pB2, RB2), dT2 = _edge(rng)
    f(pA2, RA2, pB2, RB2, ts[5], dT2)
    assert len(traces) == 1
    assert f._cache_size() == 1


def test_edge_trajectory_is_dtype_generic():
    rng = np.random.default_rng(3)
    (pA, RA, pB, RB), dT = _edge(rng, max_angle=2.0)
    args32 = [x.astype(jnp.float32) for x in (pA, RA, pB, RB)]
    x32 = traj(*args32, 0.4 * dT, dT)
    x64 = traj(pA, RA, pB, RB, 0.4 * dT, dT)
    for a, b in zip(jax.tree_util.tree_leaves(x32), jax.tree_util.tree_leaves(x64), strict=True):
        assert a.dtype == jnp.float32
        np.testing.assert_allclose(a, b, atol=2e-5, rtol=1e-4)
    assert rotation_angle(args32[1], args32[3]).dtype == jnp.float32
    assert rho(args32[0], args32[1], args32[2], args32[3], 1.0, 1.0).dtype == jnp.float32


# ----------------------------------------------------------------------------------------------
# Subgoal sampling (section III.A; docs/design.md, "The global planner").


def test_sample_subgoal_inside_ball_angle_in_range_and_deterministic():
    p_mid = jnp.array([0.01, 0.01, 0.365])
    R_init = jnp.asarray(rand_rot(np.random.default_rng(4), ()))
    radius, angle_range = 0.05, 0.7
    keys = jax.random.split(jax.random.key(0), 2000)
    sample = jax.jit(jax.vmap(g.sample_subgoal, in_axes=(0, None, None, None, None)))
    pos, rot = sample(keys, p_mid, radius, R_init, angle_range)
    assert pos.shape == (2000, 3) and rot.shape == (2000, 3, 3)
    r = np.linalg.norm(np.asarray(pos - p_mid), axis=-1)
    assert np.all(r <= radius * (1 + 1e-12))
    # Uniform in the ball: P(r < radius / 2) = 1/8 (binomial sd ~ 0.0074 at n = 2000).
    assert abs(np.mean(r < radius / 2) - 1 / 8) < 0.03
    assert_orthonormal(rot)
    angles = np.asarray(angles_from(R_init, rot))
    assert np.all(angles <= angle_range + 1e-12)
    # |phi| uniform on [0, angle_range]: mean angle_range / 2.
    assert abs(np.mean(angles) / angle_range - 0.5) < 0.03
    # Same key, same sample; changing the traced settings does not recompile.
    pos2, rot2 = sample(keys, p_mid, radius, R_init, angle_range)
    np.testing.assert_array_equal(pos, pos2)
    np.testing.assert_array_equal(rot, rot2)
    sample(keys, p_mid + 0.1, 2 * radius, R_init, np.pi)
    assert sample._cache_size() == 1
    # vmap equals stacked single calls.
    single = jax.jit(g.sample_subgoal)
    singles = [single(k, p_mid, radius, R_init, angle_range) for k in keys[:4]]
    np.testing.assert_allclose(pos[:4], np.stack([s[0] for s in singles]), atol=1e-15)
    np.testing.assert_allclose(rot[:4], np.stack([s[1] for s in singles]), atol=1e-15)


def test_sample_subgoal_is_the_documented_composition():
    key = jax.random.key(7)
    p_mid, R_init = jnp.array([0.0, 0.1, 0.2]), jnp.asarray(rand_rot(np.random.default_rng(5), ()))
    pos, rot = g.sample_subgoal(key, p_mid, 0.03, R_init, np.pi)
    k_pos, k_rot = jax.random.split(key)
    k, phi = g.sample_axis_angle(k_rot, np.pi)
    np.testing.assert_allclose(pos, g.sample_ball(k_pos, p_mid, 0.03), atol=0)
    np.testing.assert_allclose(rot, R_init @ so3_exp(phi * k), atol=1e-15)


def test_sample_axis_angle_on_hemisphere_and_in_range():
    keys = jax.random.split(jax.random.key(1), 4000)
    k, phi = jax.jit(jax.vmap(g.sample_axis_angle, in_axes=(0, None)))(keys, np.pi)
    k, phi = np.asarray(k), np.asarray(phi)
    np.testing.assert_allclose(np.linalg.norm(k, axis=-1), 1.0, atol=1e-14)
    assert np.all(k[:, 2] >= 0)
    assert np.all(np.abs(phi) <= np.pi)
    # Uniform on the hemisphere: k_z uniform on [0, 1] (Archimedes), azimuth uniform.
    assert abs(np.mean(k[:, 2]) - 0.5) < 0.02
    assert abs(np.mean(k[:, 2] < 0.25) - 0.25) < 0.03
    assert abs(np.mean(k[:, 0])) < 0.03 and abs(np.mean(k[:, 1])) < 0.03
    assert abs(np.mean(phi)) < 0.1 and abs(np.mean(phi > np.pi / 2) - 0.25) < 0.03


def test_sample_subgoal_is_dtype_generic():
    p_mid = jnp.zeros(3, dtype=jnp.float32)
    pos, rot = g.sample_subgoal(jax.random.key(0), p_mid, 0.1, jnp.eye(3, dtype=jnp.float32), 1.0)
    assert pos.dtype == jnp.float32 and rot.dtype == jnp.float32
