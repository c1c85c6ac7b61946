"""The batch program of the force solve (jaxmanip.kernels.friction_batch: its lockstep and
visit schedules), the loop's projection (jaxmanip.kernels.friction_cone.cone_scale) and the
batch-minor layout's helpers (jaxmanip.kernels.batch_minor), against numpy, the public
projection and the batch program's own lockstep run.

``solve_forces`` is the batch program on a batch of one; vmapped over lanes it runs each lane
in lockstep, where ``solve_forces_batch`` of more than LOCKSTEP_LANES lanes gathers the pending
lanes into visits: verdicts, certificates and step counts must be equal (a lane whose residual
or step sits within rounding of its tolerance could flip, and is allowed to), and forces agree
far inside the solver's own tolerances (res_tol, step_tol = 1e-4 relative). Against Clarabel:
tests/test_friction.py.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxmanip import SolverSettings, solve_forces, solve_forces_batch
from jaxmanip.kernels import batch_minor as bm
from jaxmanip.kernels.friction_batch import LOCKSTEP_LANES, VISIT_BLOCKS, group_sizes
from jaxmanip.kernels.friction_cone import cone_scale, contact_set_projection
from jaxmanip.testing import force_arguments, mixed_instances

RADII = (0.2, 0.2, 0.16)
MU = SolverSettings().mu
# iterates of one algorithm in two summation orders: rounding grows over ~100 ADMM steps, but
# stays many orders below the solver's tolerances (1e-4 relative)
AGREE = 1e-8


def _instances(seed: int, count: int, F: int = 3, nq: int = 9) -> list[dict]:
    """count instances, a third infeasible (every kind of jaxmanip.testing.make_infeasible),
    sliding fingers in most of them."""
    return mixed_instances(seed, count, RADII, MU, F=F, nq=nq)


_vmapped = jax.jit(jax.vmap(solve_forces, in_axes=(0,) * 7 + (None, 0)))


def _assert_lanes_agree(got, want):
    """Verdicts, certificates and step counts equal (a lane would differ only with its residual
    or step within rounding of a tolerance: some 1e-12 of it, never met in these seeded sets),
    forces to AGREE of their scale, costs of the feasible lanes to AGREE relative."""
    for name in ("feasible", "converged", "certified_infeasible", "iterations"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    f, f_ref = np.asarray(got.f), np.asarray(want.f)
    scale = 1 + np.max(np.abs(f_ref), axis=1, keepdims=True)
    np.testing.assert_array_less(np.abs(f - f_ref), np.broadcast_to(AGREE * scale, f.shape))
    ok = np.asarray(want.feasible)
    np.testing.assert_allclose(np.asarray(got.cost)[ok], np.asarray(want.cost)[ok], rtol=AGREE)


@pytest.mark.parametrize("F, nq", [(3, 9), (4, 12)])
def test_lanes_equal_the_vmapped_solver(F, nq):
    """Every lane of a batch with feasible, infeasible, sliding and inactive lanes: the verdict,
    certificate and step count of vmap(solve_forces) (each lane a batch of one, in lockstep),
    forces and costs to rounding; the batch
    has lanes decided within a first visit and lanes that go on in later visits (more of those than the
    smallest group holds), so gathering, every group size and scattering back are exercised."""
    insts = _instances(20261222 + F, 120, F=F, nq=nq)
    args = force_arguments(insts)
    active = jnp.asarray(np.arange(len(insts)) % 7 != 3)
    s = SolverSettings(inner_iterations=5, outer_iterations=60)  # blocks of 5 steps
    want = _vmapped(*args, s, active)
    got = solve_forces_batch(*args, s, active)
    its = np.asarray(want.iterations)
    assert (its[np.asarray(active)] < VISIT_BLOCKS * s.inner_iterations).any()
    # more lanes than the smallest group go on after a first visit: every group size is used
    assert (its > VISIT_BLOCKS * s.inner_iterations).sum() > group_sizes(len(insts))[0]
    assert group_sizes(len(insts)) == (8, 30, 120) and len(insts) > LOCKSTEP_LANES
    assert np.asarray(want.feasible).sum() > 20 and (~np.asarray(want.feasible)).sum() > 20
    _assert_lanes_agree(got, want)
    assert not np.asarray(got.feasible)[~np.asarray(active)].any()
    assert (np.asarray(got.iterations)[~np.asarray(active)] == 0).all()


def test_single_solve_is_a_batch_of_one():
    """solve_forces is the batch program on a batch of one: the same verdict, certificate and
    step count, the same floats up to XLA's compilation of the two calls (measured: a last-bit
    difference in tau, 1.1e-16)."""
    args = force_arguments(_instances(11, 3))
    s = SolverSettings()
    for i in range(3):
        one = [a[i] for a in args]
        got = solve_forces(*one, s)
        want = jax.tree.map(
            lambda a: a[0], solve_forces_batch(*[a[None] for a in one], s, jnp.ones(1, bool))
        )
        for name in ("feasible", "converged", "certified_infeasible", "iterations"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
        for name in ("f", "tau", "cost", "residual", "margin"):
            a, b = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13 * (1 + np.abs(b).max()))


def test_group_sizes():
    """Visits gather 8, B / 16, B / 4 or B lanes (at least 8); tiny batches whole."""
    assert group_sizes(1) == (1,) and group_sizes(8) == (8,)
    assert group_sizes(36) == (8, 9, 36)
    assert group_sizes(576) == (8, 36, 144, 576)


@pytest.mark.parametrize("early_exit", [True, False])
def test_default_settings_and_without_early_exit(early_exit):
    """The defaults (10 blocks of 20 steps) and every block run (no early exit: every lane,
    inactive ones included, runs all of them, as vmap's fori_loop does)."""
    insts = _instances(7, 40)
    args = force_arguments(insts)
    active = jnp.asarray(np.arange(len(insts)) % 6 != 0)
    s = SolverSettings(early_exit=early_exit)
    _assert_lanes_agree(solve_forces_batch(*args, s, active), _vmapped(*args, s, active))


def test_float32():
    """float32 inputs: float32 answers, the verdicts of the float32 vmapped solver."""
    args = force_arguments(_instances(7, 40), np.float32)
    active = jnp.ones(40, bool)
    got = solve_forces_batch(*args, SolverSettings(), active)
    want = _vmapped(*args, SolverSettings(), active)
    assert got.f.dtype == jnp.float32 and got.cost.dtype == jnp.float32
    np.testing.assert_array_equal(got.feasible, want.feasible)
    np.testing.assert_allclose(got.f, want.f, atol=1e-3)


def test_a_nan_lane_is_infeasible_and_leaves_the_others():
    """A lane with a NaN in its grasp map is never feasible; the other lanes' answers are those
    of the batch without it."""
    args = force_arguments(_instances(7, 40))
    bad = list(args)
    bad[0] = args[0].at[4, 2, 4].set(jnp.nan)
    active = jnp.ones(40, bool)
    s = SolverSettings()
    clean = solve_forces_batch(*args, s, active)
    got = solve_forces_batch(*bad, s, active)
    assert not bool(got.feasible[4]) and bool(clean.feasible[4])
    keep = np.arange(40) != 4
    np.testing.assert_array_equal(np.asarray(got.feasible)[keep], np.asarray(clean.feasible)[keep])
    np.testing.assert_array_equal(np.asarray(got.f)[keep], np.asarray(clean.f)[keep])


# ---------------------------------------------------------------------------- the projection

_floats = st.floats(-50, 50, allow_nan=False, width=64)


@settings(max_examples=300, deadline=None)
@given(
    v=st.lists(_floats, min_size=3, max_size=3),
    mu=st.sampled_from([0.0, 0.1, 0.5, 1.0, 2.5]),
    f_min=st.floats(0.0, 1.0),
    span=st.floats(0.0, 40.0),
    tangent_zero=st.booleans(),
)
def test_cone_scale_is_the_contact_set_projection(v, mu, f_min, span, tangent_zero):
    """cone_scale as the loop takes it (the plain square root) gives the projection of
    contact_set_projection (its NaN-safe square root) onto the truncated cone, to rounding,
    including v_t = 0 and mu = 0 (the ray's set), with finite values; projecting again moves
    nothing. (contact_set_projection itself is compared with Clarabel in test_friction.py.)"""
    v = np.array(v)
    if tangent_zero:
        v[:2] = 0
    f_max = f_min + span
    want = np.asarray(contact_set_projection(jnp.asarray(v), mu, f_min, f_max, False, jnp.zeros(2)))
    k, z = cone_scale(*jnp.asarray(v), mu, 1 / (1 + mu * mu), f_min, f_max)
    got = np.array([k * v[0], k * v[1], z])
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * (1 + np.abs(v).max()))
    k2, z2 = cone_scale(*jnp.asarray(got), mu, 1 / (1 + mu * mu), f_min, f_max)
    np.testing.assert_allclose(
        [k2 * got[0], k2 * got[1], z2], got, rtol=1e-12, atol=1e-12 * (1 + np.abs(v).max())
    )


def test_cone_scale_keeps_nan():
    k, z = cone_scale(jnp.nan, 1.0, 2.0, 0.5, 0.8, 0.1, 30.0)
    assert np.isnan(float(k)) or np.isnan(float(z))


# ---------------------------------------------------------------------------- layout helpers


@settings(max_examples=40, deadline=None)
@given(m=st.integers(1, 12), n=st.integers(1, 12), B=st.integers(1, 5), seed=st.integers(0, 2**31))
def test_products_match_numpy(m, n, B, seed):
    """matvec, matmul, transpose, dot and norm per lane, against numpy on each lane."""
    rng = np.random.default_rng(seed)
    A, C, x, y = (
        rng.normal(size=(m, n, B)),
        rng.normal(size=(n, m, B)),
        rng.normal(size=(n, B)),
        rng.normal(size=(n, B)),
    )
    for b in range(B):
        np.testing.assert_allclose(
            bm.matvec(A, x)[:, b], A[:, :, b] @ x[:, b], rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose(
            bm.matmul(A, C)[:, :, b], A[:, :, b] @ C[:, :, b], rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose(bm.dot(x, y)[b], x[:, b] @ y[:, b], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(bm.norm(x)[b], np.linalg.norm(x[:, b]), rtol=1e-12)
    np.testing.assert_array_equal(bm.transpose(A), np.swapaxes(A, 0, 1))
    np.testing.assert_array_equal(bm.major(bm.minor(jnp.asarray(A))), A)


@settings(max_examples=40, deadline=None)
@given(m=st.integers(1, 9), B=st.integers(1, 4), seed=st.integers(0, 2**31), cond=st.floats(0, 6))
def test_spd_inverse_matches_numpy(m, B, seed, cond):
    """spd_inverse of SPD matrices up to condition 1e6 per lane: A A^-1 = I to the condition's
    rounding, and each lane the inverse numpy's LAPACK computes."""
    rng = np.random.default_rng(seed)
    a = np.empty((m, m, B))
    for b in range(B):
        Q, _ = np.linalg.qr(rng.normal(size=(m, m)))
        a[:, :, b] = Q @ np.diag(np.logspace(0, cond, m)) @ Q.T
    inv = np.asarray(bm.spd_inverse(jnp.asarray(a)))
    tol = 1e-13 * 10**cond * m
    for b in range(B):
        np.testing.assert_allclose(a[:, :, b] @ inv[:, :, b], np.eye(m), atol=tol)
        np.testing.assert_allclose(
            inv[:, :, b], np.linalg.inv(a[:, :, b]), atol=tol * np.abs(inv[:, :, b]).max()
        )


def test_zero_norm_has_zero_gradient():
    g = jax.grad(lambda x: bm.norm(x).sum())(jnp.zeros((3, 2)))
    assert np.all(np.asarray(g) == 0)
