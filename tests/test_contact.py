"""Contact kinematics: G_A and J_A against finite differences of contact-point velocities,
modes by rule (19) = Table I, rank conditions (8)-(9)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxmanip import (
    admissible_modes,
    contact_state,
    forward_kinematics,
    grasp_map,
    hand_jacobian,
    load_config,
    load_model,
    mode_name,
)
from jaxmanip.kernels import geometry
from jaxmanip.kernels.contact import (
    mode_from_name,
    plate_coordinate_rates,
    rank_margins,
    rank_margins_batch,
    relative_velocity,
    row_mask,
)

CFG = load_config()
MODEL = load_model(CFG)
RADII = jnp.asarray(CFG.object.radii)
Q0 = jnp.deg2rad(jnp.asarray(CFG.grasp.q_guess_deg))
X0 = jnp.asarray(CFG.task.init_position)

vec3 = st.lists(st.floats(-1, 1), min_size=3, max_size=3).map(np.array)


def _state(dq, dx, w):
    q = Q0 + 0.1 * jnp.asarray(dq.tolist() * 3)
    x = X0 + 0.02 * jnp.asarray(dx)
    R = geometry.so3_exp(0.3 * jnp.asarray(w))
    return q, x, R


@given(vec3, vec3, vec3, vec3, vec3)
def test_grasp_map_is_object_point_velocity(dq, dx, w, v, om):
    """G^T V_O = velocity of the object's material point at each contact, contact frames (eq. 1)."""
    q, x, R = _state(dq, dx, w)
    cs = contact_state(MODEL, RADII, q, x, R)
    G = grasp_map(cs.point, cs.frame, x)
    V = jnp.concatenate([jnp.asarray(v), jnp.asarray(om)])
    local = jnp.einsum("ba,fb->fa", R, cs.point - x)  # material points in the object frame
    h = 1e-6

    def pos(eps):
        Re = geometry.so3_exp(eps * V[3:]) @ R
        return x + eps * V[:3] + jnp.einsum("ab,fb->fa", Re, local)

    fd = (pos(h) - pos(-h)) / (2 * h)  # (F, 3) in {U}
    fd_c = jnp.einsum("fab,fa->fb", cs.frame, fd).reshape(-1)
    np.testing.assert_allclose(G.T @ V, fd_c, atol=1e-7)


@given(vec3, vec3, vec3, st.lists(st.floats(-1, 1), min_size=9, max_size=9).map(np.array))
def test_hand_jacobian_is_finger_point_velocity(dq, dx, w, qd):
    """J qd = velocity of the finger's material point at each contact, contact frames (eq. 1)."""
    q, x, R = _state(dq, dx, w)
    cs = contact_state(MODEL, RADII, q, x, R)
    J = hand_jacobian(MODEL, cs)
    qd = jnp.asarray(qd)
    leaf = np.asarray(MODEL.leaf)
    Rl, pl = cs.link_R[leaf], cs.link_p[leaf]
    local = jnp.einsum("fba,fb->fa", Rl, cs.point - pl)
    h = 1e-6

    def pos(eps):
        Rq, pq = forward_kinematics(MODEL, q + eps * qd)
        return pq[leaf] + jnp.einsum("fab,fb->fa", Rq[leaf], local)

    fd = (pos(h) - pos(-h)) / (2 * h)
    fd_c = jnp.einsum("fab,fa->fb", cs.frame, fd).reshape(-1)
    np.testing.assert_allclose(J @ qd, fd_c, atol=1e-7)
    # relative velocity is the difference of the two
    V = jnp.zeros(6)
    np.testing.assert_allclose(
        relative_velocity(grasp_map(cs.point, cs.frame, x), J, V, qd), -fd_c, atol=1e-7
    )


@given(vec3, vec3, vec3)
def test_contact_geometry(dq, dx, w):
    """The contact point is on the ellipsoid, its outward normal opposes the plate normal, the
    frame is orthonormal and the gap is the plate-plane distance of that point."""
    q, x, R = _state(dq, dx, w)
    cs = contact_state(MODEL, RADII, q, x, R)
    local = jnp.einsum("ba,fb->fa", R, cs.point - x)
    np.testing.assert_allclose(jnp.linalg.norm(local / RADII, axis=-1), 1.0, atol=1e-12)
    n_out = local / RADII**2
    n_out = n_out / jnp.linalg.norm(n_out, axis=-1, keepdims=True)
    np.testing.assert_allclose(jnp.einsum("ab,fb->fa", R, n_out), -cs.frame[:, :, 2], atol=1e-10)
    np.testing.assert_allclose(
        jnp.einsum("fab,fac->fbc", cs.frame, cs.frame),
        np.broadcast_to(np.eye(3), (3, 3, 3)),
        atol=1e-12,
    )


def test_modes_are_table_one():
    """Rule (19) with n_C = 3, n_theta = 9 gives exactly Table I, in its order."""
    modes = admissible_modes(MODEL.n_fingers, MODEL.n_joints)
    assert [mode_name(m) for m in modes] == ["RRR", "RRS", "RSR", "SRR"]
    assert [mode_name(mode_from_name(n)) for n in ("RRR", "RSR")] == ["RRR", "RSR"]
    # the rule, not a list: other hands give other sets
    assert len(admissible_modes(3, 6)) == 0  # 2 n_R + 3 = 6 has no integer solution
    assert [mode_name(m) for m in admissible_modes(2, 6)] == ["RR"]
    four = {mode_name(m) for m in admissible_modes(4, 12)}
    assert four == {
        n
        for n in ("".join(c) for c in __import__("itertools").product("RS", repeat=4))
        if 6 <= 3 * n.count("R") + n.count("S") <= 12
    }
    assert "SSSS" not in four and "RRRR" in four


def test_row_mask():
    np.testing.assert_array_equal(row_mask(jnp.array([0, 1, 0])), [1, 1, 1, 0, 0, 1, 1, 1, 1])


def test_rank_margins():
    cs = contact_state(MODEL, RADII, Q0, X0, jnp.eye(3))
    G = grasp_map(cs.point, cs.frame, X0)
    J = hand_jacobian(MODEL, cs)
    for m in admissible_modes(3, 9):
        mask = row_mask(jnp.asarray(m))
        sG, sJ = rank_margins(G, J, mask)
        act = np.asarray(mask)
        ref_G = np.linalg.svd(np.asarray(G)[:, act], compute_uv=False)[5]
        ref_J = np.linalg.svd(np.asarray(J)[act], compute_uv=False)[-1]
        # lower bounds within the 4 % of batch_minor.lambda_min_lower (sqrt of its 7 %)
        assert ref_G * 0.96 <= sG <= ref_G * (1 + 1e-9)
        assert ref_J * 0.96 <= sJ <= ref_J * (1 + 1e-9)
        assert sG > 1e-2 and sJ > 1e-2
    # all contacts at one point: G_A loses rank (eq. 8 fails)
    same = jnp.broadcast_to(cs.point[0], (3, 3))
    sG, _ = rank_margins(grasp_map(same, cs.frame, X0), J, row_mask(jnp.array([1, 1, 1])))
    assert sG < 1e-12


@jax.jit
def _rank_margins_both(q, x, R, modes, coincide):
    """rank_margins_batch of B states q (B, J), x (B, 3), R (B, 3, 3), modes (B, F) (where
    coincide (B,) the grasp map has every contact at the first one), vmap(rank_margins) of the
    same, and the G_A (B, 6, 3F), J_A (B, 3F, J), masks (B, 3F) they read."""

    def one(q, x, R, c):
        cs = contact_state(MODEL, RADII, q, x, R)
        point = jnp.where(c, jnp.broadcast_to(cs.point[0], cs.point.shape), cs.point)
        return grasp_map(point, cs.frame, x), hand_jacobian(MODEL, cs)

    G, J = jax.vmap(one)(q, x, R, coincide)
    mask = jax.vmap(row_mask)(modes)
    return rank_margins_batch(G, J, mask), jax.vmap(rank_margins)(G, J, mask), (G, J, mask)


@given(st.integers(0, 10_000))
def test_rank_margins_batch(seed):
    """The batch-minor rank margins, lane by lane, against numpy's singular values (lower bounds
    within 4 %), on random grasps in every admissible mode; a lane whose contacts coincide (G_A
    of rank 3) gives (near) 0, and its neighbours are unaffected. One step alone
    (``rank_margins``, vmapped: batch-major) gives the same margins to rounding."""
    rng = np.random.default_rng(seed)
    modes = np.asarray(admissible_modes(3, 9))
    B = 8
    q = Q0 + 0.1 * rng.uniform(-1, 1, size=(B, Q0.shape[0]))
    x = X0 + 0.02 * rng.uniform(-1, 1, size=(B, 3))
    R = jax.vmap(geometry.so3_exp)(jnp.asarray(0.3 * rng.uniform(-1, 1, size=(B, 3))))
    m = modes[rng.integers(0, len(modes), size=B)]
    coincide = np.arange(B) == rng.integers(0, B)
    (sG, sJ), (rG, rJ), (G, J, mask) = jax.tree.map(
        np.asarray, _rank_margins_both(q, x, R, m, coincide)
    )
    assert sG.shape == sJ.shape == (B,)
    for b in range(B):
        act = mask[b]
        ref_J = np.linalg.svd(J[b][act], compute_uv=False)[-1]
        assert ref_J * 0.96 <= sJ[b] <= ref_J * (1 + 1e-9)
        if not coincide[b]:
            ref_G = np.linalg.svd(G[b][:, act], compute_uv=False)[5]
            assert ref_G * 0.96 <= sG[b] <= ref_G * (1 + 1e-9)
    # the Gram matrices' condition is below 1e4 here: rounding stays far below 1e-9 relative
    np.testing.assert_allclose(sG[~coincide], rG[~coincide], rtol=1e-9)
    np.testing.assert_allclose(sJ, rJ, rtol=1e-9)
    assert np.all(sG[~coincide] > 1e-3)
    # singular but for rounding: lambda_min ~ eps |G|^2, sigma ~ sqrt(eps) |G| (|G| ~ 1)
    assert sG[coincide] < 1e-6 and rG[coincide] < 1e-6


def test_contact_state_jit_vmap():
    f = jax.jit(lambda q: contact_state(MODEL, RADII, q, X0, jnp.eye(3)).gap)
    qs = Q0 + 0.01 * jnp.arange(27.0).reshape(3, 9) / 27
    np.testing.assert_allclose(jax.vmap(f)(qs), jnp.stack([f(q) for q in qs]), atol=1e-14)


@pytest.mark.parametrize("dtype", [jnp.float32])
def test_float32(dtype):
    cs = contact_state(
        MODEL, RADII.astype(dtype), Q0.astype(dtype), X0.astype(dtype), jnp.eye(3, dtype=dtype)
    )
    assert cs.point.dtype == dtype and cs.gap.dtype == dtype
    assert np.all(np.abs(np.asarray(cs.gap)) < 1e-4)


@given(vec3, vec3, vec3, vec3, vec3, st.sampled_from([(0.2, 0.2, 0.16), (0.25, 0.15, 0.1)]))
def test_plate_coordinate_rates_match_autodiff(dq, dx, w, v, om, radii):
    """The closed-form J_uv and d uv / dt equal forward-mode autodiff of contact_state's uv
    (in q, and along the object's motion x + t v, exp(t omega) R at fixed q)."""
    q, x, R = _state(dq, dx, w)
    v, om = 0.1 * jnp.asarray(v), jnp.asarray(om)
    rad = jnp.asarray(radii)
    cs = contact_state(MODEL, rad, q, x, R)
    J_uv, duv_dt = plate_coordinate_rates(MODEL, rad, cs, x, R, v, om)
    uv = lambda qq, xx, RR: contact_state(MODEL, rad, qq, xx, RR).uv.reshape(-1)  # noqa: E731
    np.testing.assert_allclose(J_uv, jax.jacfwd(uv)(q, x, R), rtol=1e-9, atol=1e-12)
    along = lambda t: uv(q, x + t * v, geometry.so3_exp(t * om) @ R)  # noqa: E731
    _, ref = jax.jvp(along, (jnp.float64(0),), (jnp.float64(1),))
    np.testing.assert_allclose(duv_dt, ref, rtol=1e-9, atol=1e-12)
