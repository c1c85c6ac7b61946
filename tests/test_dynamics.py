"""Hand dynamics (eq. 11) against Pinocchio, and the object wrench (eq. 10).

Oracles: Pinocchio's crba, computeGeneralizedGravity, nonLinearEffects and rnea (with external
forces, for the contact sign) on the paper hand, on a random branching tree whose joints are
shuffled in the file (joints mapped by name) and on the Allegro hand (16 joints, its fingertip
links welded on by fixed joints, which Pinocchio merges into the leaf bodies; joint order
differs from Pinocchio's); Christoffel symbols from finite differences of
Pinocchio's crba; a body-frame Newton-Euler and finite differences of the angular momentum for
the object.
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
from _oracles import PinOracle, random_tree_urdf
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxmanip import (
    forward_kinematics,
    gravity_torques,
    inverse_dynamics,
    load_hand,
    mass_matrix,
    object_wrench,
    plate_frames,
)
from jaxmanip.kernels.dynamics import coriolis_matrix, coriolis_torques, joint_torques
from jaxmanip.kernels.hand import com_positions, point_jacobian_from_frames

URDF = Path(__file__).resolve().parents[1] / "configs" / "hands" / "yashima3f.urdf"
ALLEGRO_URDF = URDF.with_name("allegro_right_hand.urdf")
RTOL = 1e-10  # float64 vs Pinocchio, relative to the largest entry (measured worst 2.3e-15)

_M = jax.jit(mass_matrix)
_g = jax.jit(gravity_torques)
_Cqd = jax.jit(coriolis_torques)
_C = jax.jit(coriolis_matrix)
_ID = jax.jit(inverse_dynamics)
_tau = jax.jit(joint_torques)
_wrench = jax.jit(object_wrench)
_fk = jax.jit(forward_kinematics)
_plates = jax.jit(plate_frames)
_pjac = jax.jit(point_jacobian_from_frames)


def close(actual, desired, rtol=RTOL):
    desired = np.asarray(desired)
    np.testing.assert_allclose(
        np.asarray(actual), desired, rtol=0, atol=rtol * (1 + np.abs(desired).max())
    )


# ----------------------------------------------------------------------------- oracle


@pytest.fixture(scope="module")
def hand():
    hm = load_hand(URDF)
    return hm, PinOracle(hm, URDF)


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    path = tmp_path_factory.mktemp("tree") / "tree.urdf"
    path.write_text(random_tree_urdf(11))
    hm = load_hand(path)
    orc = PinOracle(hm, path)
    assert list(orc.iv) != list(range(hm.n_joints))  # the mapping is exercised
    return hm, orc


@pytest.fixture(scope="module")
def allegro():
    hm = load_hand(ALLEGRO_URDF)
    orc = PinOracle(hm, ALLEGRO_URDF)
    assert list(orc.iv) != list(range(hm.n_joints))  # Pinocchio orders the thumb second
    return hm, orc


@pytest.fixture(scope="module", params=["hand", "tree", "allegro"])
def model(request):
    return request.getfixturevalue(request.param)


def vec(n, lim):
    return hnp.arrays(np.float64, n, elements=st.floats(-lim, lim))


# q, qd, qdd, gravity from one hypothesis draw; sized for the largest model (16 joints)
state = st.tuples(vec(16, math.pi), vec(16, 5.0), vec(16, 20.0), vec(3, 10.0))


def _cut(hm, s):
    n = hm.n_joints
    q, qd, qdd, g = s
    return q[:n], qd[:n], qdd[:n], g


# ----------------------------------------------------------------------------- M, g, C, ID vs Pinocchio


@given(s=state)
def test_mass_matrix_vs_crba(model, s):
    hm, orc = model
    q = _cut(hm, s)[0]
    M = np.asarray(_M(hm, q))
    close(M, orc.crba(q))
    np.testing.assert_array_equal(M, M.T)
    eig = np.linalg.eigvalsh(M)
    assert eig.min() > 1e-6 * eig.max(), eig


@given(s=state)
def test_gravity_vs_pinocchio(model, s):
    hm, orc = model
    q, _, _, g = _cut(hm, s)
    orc.set_gravity(g)
    close(_g(hm, q, g), orc.ours(pin.computeGeneralizedGravity(orc.pm, orc.data, orc.q(q))))


def test_gravity_is_the_gradient_of_potential_energy(model):
    """g_H = dV/dq, V = -sum_l m_l gravity . c_l(q): the torque that holds the hand still."""
    hm, orc = model
    rng = np.random.default_rng(5)
    q = rng.uniform(-2, 2, hm.n_joints)
    g = np.array([0.0, 0.0, -9.81])

    def V(x):
        R, p = _fk(hm, x)
        return -np.sum(hm.mass * (np.asarray(com_positions(hm, R, p)) @ g))

    h = 1e-6
    dV = [(V(q + h * e) - V(q - h * e)) / (2 * h) for e in np.eye(hm.n_joints)]
    close(_g(hm, q, g), dV, rtol=1e-8)


def test_gravity_at_design_grasp(hand):
    hm, orc = hand
    q = np.tile(np.deg2rad([0.0, 118.19, -84.31]), 3)
    orc.set_gravity([0, 0, -9.81])
    gH = np.asarray(_g(hm, q, np.array([0.0, 0.0, -9.81])))
    close(gH, orc.ours(pin.computeGeneralizedGravity(orc.pm, orc.data, orc.q(q))))
    np.testing.assert_allclose(gH[[0, 3, 6]], 0, atol=1e-15)  # joint 1 turns about z
    # joint 2 leans past vertical (118 deg): the finger's weight pushes it further, so holding
    # it takes a negative torque; each finger the same by symmetry
    np.testing.assert_allclose(gH.reshape(3, 3), np.tile(gH[:3], (3, 1)), atol=1e-12)
    assert gH[1] < 0


@given(s=state)
def test_coriolis_torques_vs_nonlinear_effects(model, s):
    hm, orc = model
    q, qd, _, g = _cut(hm, s)
    orc.set_gravity(g)
    nle = pin.nonLinearEffects(orc.pm, orc.data, orc.q(q), orc.v(qd))
    grav = pin.computeGeneralizedGravity(orc.pm, orc.data, orc.q(q))
    close(_Cqd(hm, q, qd), orc.ours(nle - grav))


@given(s=state)
def test_inverse_dynamics_vs_rnea(model, s):
    hm, orc = model
    q, qd, qdd, g = _cut(hm, s)
    orc.set_gravity(g)
    tau = pin.rnea(orc.pm, orc.data, orc.q(q), orc.v(qd), orc.v(qdd))
    close(_ID(hm, q, qd, qdd, g), orc.ours(tau))


@settings(max_examples=15)
@given(s=state, f=vec(12, 10.0), uv=vec(8, 0.5))
def test_joint_torques_vs_rnea_with_contact_forces(model, s, f, uv):
    """Eq. 11 sign: f_i is the force the finger exerts on the object, so the object pushes each
    plate with -f_i; Pinocchio's rnea with that external force gives the same tau. The points:
    on each plate's face (uv scaled by its size), on a round tip's sphere (the direction
    (u, v, 1) in the tip frame)."""
    hm, orc = model
    q, qd, qdd, g = _cut(hm, s)
    F = hm.n_fingers
    f = f[: 3 * F].reshape(F, 3)
    R, p = _fk(hm, q)
    Rb, face = (np.asarray(a) for a in _plates(hm, R, p))
    rows, fext = [], [pin.Force.Zero() for _ in range(orc.pm.njoints)]
    orc.set_gravity(g)
    pin.forwardKinematics(orc.pm, orc.data, orc.q(q))
    for i, leaf in enumerate(hm.leaf):
        if hm.round_tips[i]:  # face = the sphere's point on the tip axis, r from its centre
            r = hm.tip_radius[i]
            d = Rb[i] @ np.array([uv[2 * i], uv[2 * i + 1], 1.0])
            x = face[i] - r * Rb[i][:, 2] + r * d / np.linalg.norm(d)
        else:
            x = face[i] + Rb[i] @ np.array(
                [uv[2 * i] * hm.plate_size[i, 0], uv[2 * i + 1] * hm.plate_size[i, 1], 0]
            )
        rows.append(np.asarray(_pjac(hm, R, p, leaf, x)))
        oMi = orc.data.oMi[orc.jid[leaf]]
        lin = oMi.rotation.T @ -f[i]  # local joint frame, applied at x
        fext[orc.jid[leaf]] += pin.Force(lin, np.cross(oMi.actInv(np.asarray(x)), lin))
    Jc = np.concatenate(rows)  # (3F, J)
    tau_pin = pin.rnea(orc.pm, orc.data, orc.q(q), orc.v(qd), orc.v(qdd), fext)
    close(_tau(hm, q, qd, qdd, g, Jc, f.reshape(-1)), orc.ours(tau_pin))


# ----------------------------------------------------------------------------- Coriolis matrix


@settings(max_examples=10)
@given(s=state)
def test_coriolis_matrix_christoffel(model, s):
    hm, orc = model
    q, qd, _, _ = _cut(hm, s)
    n = hm.n_joints
    C = np.asarray(_C(hm, q, qd))
    # C qd is the velocity-product torque
    close(C @ qd, _Cqd(hm, q, qd))
    # dM/dq from central differences of Pinocchio's crba: dM[i, j, k] = dM_ij / dq_k
    h = 1e-6
    dM = np.zeros((n, n, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        dM[:, :, k] = (orc.crba(q + e) - orc.crba(q - e)) / (2 * h)
    # Mdot - 2 C is skew-symmetric (Mdot from the differences, independent of C)
    Mdot = dM @ qd
    S = Mdot - 2 * C
    np.testing.assert_allclose(S + S.T, 0, atol=1e-7 * (1 + np.abs(S).max()))
    # C qd = Mdot qd - 0.5 d/dq (qd^T M qd)
    close(C @ qd, Mdot @ qd - 0.5 * np.einsum("i,ijk,j->k", qd, dM, qd), rtol=1e-7)
    # elementwise: the Christoffel symbols of the differenced Pinocchio M
    C_ref = 0.5 * (dM @ qd + np.einsum("ikj,k->ij", dM, qd) - np.einsum("jki,k->ij", dM, qd))
    close(C, C_ref, rtol=1e-7)


def test_inverse_dynamics_is_linear_in_qdd_with_matrix_M(hand):
    hm, _ = hand
    rng = np.random.default_rng(3)
    q, qd, qdd = rng.uniform(-2, 2, (3, 9))
    g = np.array([0.0, 0.0, -9.81])
    tau0 = np.asarray(_ID(hm, q, qd, np.zeros(9), g))
    cols = [np.asarray(_ID(hm, q, qd, e, g)) - tau0 for e in np.eye(9)]
    close(np.stack(cols, 1), _M(hm, q))
    close(_ID(hm, q, qd, qdd, g), _M(hm, q) @ qdd + _Cqd(hm, q, qd) + _g(hm, q, g))


# ----------------------------------------------------------------------------- object (eq. 10)


def _rot(v):
    return pin.exp3(np.asarray(v, float))


def test_object_wrench_static():
    I = np.diag([0.0136, 0.0136, 0.016])
    g = np.array([0.0, 0.0, -9.81])
    w = _wrench(1.0, I, _rot([0.3, -0.2, 0.5]), np.zeros(3), np.zeros(3), np.zeros(3), g)
    np.testing.assert_allclose(w, [0, 0, 9.81, 0, 0, 0], atol=1e-15)  # = [-m g; 0]
    w = _wrench(
        2.5, I, np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), np.array([1.0, -2.0, 3.0])
    )
    np.testing.assert_allclose(w, [-2.5, 5.0, -7.5, 0, 0, 0], atol=1e-15)


@given(
    mass=st.floats(0.1, 5.0),
    axes=hnp.arrays(np.float64, 3, elements=st.floats(0.05, 0.5)),
    rot_i=vec(3, math.pi),
    rot=vec(3, math.pi),
    acc=vec(3, 5.0),
    omega=vec(3, 5.0),
    alpha=vec(3, 10.0),
    g=vec(3, 10.0),
)
def test_object_wrench_vs_body_frame_and_momentum(mass, axes, rot_i, rot, acc, omega, alpha, g):
    # a solid ellipsoid's inertia, with principal axes turned: a full body-frame tensor
    a2 = axes**2
    Q = _rot(rot_i)
    I_body = Q @ np.diag(mass / 5 * (a2.sum() - a2)) @ Q.T
    R = _rot(rot)
    w = np.asarray(_wrench(mass, I_body, R, acc, omega, alpha, g))
    close(w[:3], mass * (acc - g))
    # Newton-Euler in the body frame, mapped to the palm frame
    wb, ab = R.T @ omega, R.T @ alpha
    close(w[3:], R @ (I_body @ ab + np.cross(wb, I_body @ wb)))
    # d/dt of the angular momentum R(t) I R(t)^T omega(t), omega(t) = omega + alpha t, with
    # R(t) = exp(omega t + alpha t^2 / 2) R (Magnus, O(t^3)): central differences. Both the
    # difference and the Magnus truncation are second order, an error c h^2 with c up to ~1e2
    # (relative) on this strategy's box: at h = 1e-4 the corners (|omega_i| = 5, |alpha_i| =
    # 10, a 5 kg ellipsoid of 0.5 m axes) measured 0.99 of the 1e-6 below, at h = 1e-5 0.01 of
    # it; float64 rounding adds eps |L| / h ~ 2e-11 relative.
    h = 1e-5

    def L(t):
        Rt = _rot(omega * t + alpha * t * t / 2) @ R
        return Rt @ I_body @ Rt.T @ (omega + alpha * t)

    close(w[3:], (L(h) - L(-h)) / (2 * h), rtol=1e-6)


# ----------------------------------------------------------------------------- batching, jit, dtype


def test_vmap_equals_stacked_calls(hand):
    hm, _ = hand
    rng = np.random.default_rng(0)
    qs, qds, qdds = rng.uniform(-2, 2, (3, 7, 9))
    g = np.array([0.0, 0.0, -9.81])

    @jax.jit
    def batched(qs, qds, qdds):  # axis 0: the batch
        Ms = jax.vmap(mass_matrix, in_axes=(None, 0))(hm, qs)
        taus = jax.vmap(inverse_dynamics, in_axes=(None, 0, 0, 0, None))(hm, qs, qds, qdds, g)
        return Ms, taus

    Ms, taus = batched(qs, qds, qdds)
    np.testing.assert_allclose(Ms, np.stack([_M(hm, q) for q in qs]), rtol=0, atol=1e-15)
    ref = np.stack([_ID(hm, *x, g) for x in zip(qs, qds, qdds, strict=True)])
    np.testing.assert_allclose(taus, ref, rtol=0, atol=1e-13)


def test_second_jitted_call_compiles_nothing(hand):
    hm, _ = hand
    traces = []

    def f(model, q, qd, qdd, g):
        traces.append(1)
        return inverse_dynamics(model, q, qd, qdd, g)

    jf = jax.jit(f)
    rng = np.random.default_rng(1)
    args = [rng.uniform(-1, 1, 9) for _ in range(3)]
    jax.block_until_ready(jf(hm, *args, np.array([0.0, 0.0, -9.81])))
    size = jf._cache_size()
    # new values, and a freshly loaded (equal) model: no retrace, no recompile
    jax.block_until_ready(jf(load_hand(URDF), *(a + 0.5 for a in args), np.array([0.1, 0.0, -9.0])))
    assert len(traces) == 1
    assert jf._cache_size() == size == 1


def _all_kernels(hm, q, qd, qdd, g, Jc, f, R):
    return {
        "M": mass_matrix(hm, q),
        "g": gravity_torques(hm, q, g),
        "Cqd": coriolis_torques(hm, q, qd),
        "C": coriolis_matrix(hm, q, qd),
        "ID": inverse_dynamics(hm, q, qd, qdd, g),
        "tau": joint_torques(hm, q, qd, qdd, g, Jc, f),
        "wrench": object_wrench(1.0, np.diag([0.01, 0.02, 0.03]), R, qd[:3], qd[3:6], qdd[:3], g),
    }


def test_float32_in_float32_out(hand):
    hm, _ = hand
    rng = np.random.default_rng(2)
    q, qd, qdd = rng.uniform(-2, 2, (3, 9))
    Jc, f = rng.normal(size=(4, 9)), rng.normal(size=4)
    R = _rot([0.3, -0.4, 0.5])
    g = np.array([0.0, 0.0, -9.81])  # a float64 constant: cast to the state's dtype
    f32 = [jnp.asarray(x, jnp.float32) for x in (q, qd, qdd, Jc, f, R)]
    shapes = jax.eval_shape(_all_kernels, hm, *f32[:3], g, *f32[3:])  # traces, compiles nothing
    assert {k: v.dtype for k, v in shapes.items()} == {k: jnp.float32 for k in shapes}
    shapes64 = jax.eval_shape(_all_kernels, hm, q, qd, qdd, g, Jc, f, R)
    assert {k: v.dtype for k, v in shapes64.items()} == {k: jnp.float64 for k in shapes}
    # and the values (the hot kernel and the object wrench), against float64
    tau32 = _ID(hm, *f32[:3], g)
    assert tau32.dtype == jnp.float32
    close(tau32, _ID(hm, q, qd, qdd, g), rtol=1e-4)
    w32 = _wrench(1.0, np.diag([0.01, 0.02, 0.03]), f32[5], f32[1][:3], f32[1][3:6], f32[2][:3], g)
    assert w32.dtype == jnp.float32
    close(w32, _wrench(1.0, np.diag([0.01, 0.02, 0.03]), R, qd[:3], qd[3:6], qdd[:3], g), rtol=1e-5)
