"""Tests of the cone projections (jaxmanip.kernels.friction_cone) and the force-distribution
solver (``solve_forces``, ``solve_forces_batch``).

Oracles: cvxpy + Clarabel (test-only) for the projections and for the solver (eqs. 6, 7, 10,
11, 20): same verdict on every instance, same optimum on the feasible ones, for the single
solve (the batch program on a batch of one, vmapped) and for the batch program on a whole
batch. Instances are random grasps of three contacts on the paper's ellipsoid (inward
normals, random tangent frames), seeded so that the test is deterministic.
"""

from __future__ import annotations

import warnings

import cvxpy as cp
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from jaxmanip import ForceSolution, SolverSettings, solve_forces, solve_forces_batch
from jaxmanip.kernels.friction_cone import contact_set_projection, soc_projection
from jaxmanip.testing import FORCE_KEYS, force_arguments, force_instance, make_infeasible, skew

SET = SolverSettings.default()
MU, F_MIN, F_MAX, EPS = SET.mu, SET.f_min, SET.f_max, SET.eps
RADII = (0.2, 0.2, 0.16)  # the paper's ellipsoid [m]
KEYS = FORCE_KEYS

# The accuracies the comparisons of optima below are derived from (see _objective_tolerance):
# the solver's stopping rule (SolverSettings: a feasible verdict means |S (G f - w)| <= res_tol
# (|S w| + F f_min), and the last ADMM step was within step_tol), and the reference's: Clarabel
# stops at tol_gap_abs = tol_gap_rel = tol_feas = 1e-8 (its defaults); CLARABEL_RTOL is 100x
# that, relative to 1 + |optimum|.
RES_TOL, STEP_TOL = SET.res_tol, SET.step_tol
CLARABEL_RTOL = 1e-6
# A float64 scale recomputed here (numpy) from the solver's inputs differs from the solver's
# own (XLA) by the rounding of a few operations, ~1e-16 relative: the relative allowance where
# a solver's output meets its threshold on that scale.
ROUNDING = 1e-12

_soc = jax.jit(soc_projection)
_cset = jax.jit(contact_set_projection)
_solve = jax.jit(solve_forces)
_solve_batch = jax.jit(jax.vmap(solve_forces, in_axes=(0,) * 7 + (None,)))
_soc_jacfwd, _soc_jacrev = jax.jit(jax.jacfwd(soc_projection)), jax.jit(jax.jacrev(soc_projection))
_cset_jacfwd = jax.jit(jax.jacfwd(contact_set_projection))
_cset_jacrev = jax.jit(jax.jacrev(contact_set_projection))

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
mus = st.floats(0.05, 3.0)


# --------------------------------------------------------------------------------------------
# Projections
# --------------------------------------------------------------------------------------------


def _in_cone(x, mu, tol):
    return np.linalg.norm(x[:2]) <= mu * x[2] + tol


@given(vec3, mus)
def test_soc_projection_invariants(v, mu):
    p = np.asarray(_soc(jnp.asarray(v), mu))
    tol = 1e-12 * (1 + np.linalg.norm(v))
    assert _in_cone(p, mu, tol)
    np.testing.assert_allclose(np.asarray(_soc(jnp.asarray(p), mu)), p, atol=tol)  # idempotent
    # Moreau: v = P_K(v) + P_K°(v), K° = -K_{1/mu}, the two parts orthogonal.
    q = -np.asarray(_soc(jnp.asarray(-v), 1.0 / mu))
    assert np.linalg.norm(q[:2]) <= -q[2] / mu + tol  # q in the polar cone
    np.testing.assert_allclose(p + q, v, atol=1e-10 * (1 + np.linalg.norm(v)))
    assert abs(np.dot(p, q)) <= 1e-10 * (1 + np.dot(v, v))


@given(vec3, mus, st.floats(0.0, 2.0), st.floats(0.0, 20.0))
def test_truncated_cone_projection_is_the_projection(v, mu, f_min, width):
    f_max = f_min + width
    p = np.asarray(_cset(jnp.asarray(v), mu, f_min, f_max, False, jnp.zeros(2)))
    tol = 1e-12 * (1 + np.linalg.norm(v) + f_max)
    assert _in_cone(p, mu, tol) and f_min - tol <= p[2] <= f_max + tol
    again = _cset(jnp.asarray(p), mu, f_min, f_max, False, jnp.zeros(2))
    np.testing.assert_allclose(np.asarray(again), p, atol=tol)
    # Variational inequality of a projection: (v - p) . (c - p) <= 0 for every c in the set.
    rng = np.random.default_rng(0)
    for _ in range(20):
        cz = rng.uniform(f_min, f_max)
        ang, r = rng.uniform(0, 2 * np.pi), np.sqrt(rng.uniform()) * mu * cz
        c = np.array([r * np.cos(ang), r * np.sin(ang), cz])
        assert np.dot(v - p, c - p) <= 1e-9 * (1 + np.dot(v, v) + f_max**2)


@given(vec3, mus, st.floats(0.0, 2.0), st.floats(0.0, 20.0), st.floats(0.0, 2 * np.pi))
def test_ray_projection(v, mu, f_min, width, ang):
    f_max = f_min + width
    d = np.array([np.cos(ang), np.sin(ang)])
    p = np.asarray(_cset(jnp.asarray(v), mu, f_min, f_max, True, jnp.asarray(3.0 * d)))
    tol = 1e-12 * (1 + np.linalg.norm(v) + f_max)
    np.testing.assert_allclose(p[:2], -mu * p[2] * d, atol=tol)  # on the ray, opposite d
    assert f_min - tol <= p[2] <= f_max + tol
    u = np.r_[-mu * d, 1.0]
    s = p[2]
    # Optimal on the segment: the derivative of |s u - v|^2 points outward at a clipped end.
    g = np.dot(s * u - v, u)
    assert (
        (abs(g) <= 1e-9 * (1 + np.linalg.norm(v)))
        or (s <= f_min + tol and g > 0)
        or (s >= f_max - tol and g < 0)
    )


def test_soc_projection_special_cases():
    cases = [  # (v, mu, expected)
        ((0.0, 0.0, 0.0), 0.5, (0.0, 0.0, 0.0)),  # apex
        ((0.0, 0.0, -2.0), 0.5, (0.0, 0.0, 0.0)),  # polar cone
        ((0.0, 0.0, 2.0), 0.5, (0.0, 0.0, 2.0)),  # axis
        ((1.0, 0.0, 0.0), 1.0, (0.5, 0.0, 0.5)),  # onto the 45 deg boundary
        ((1.0, 0.0, 2.0), 0.0, (0.0, 0.0, 2.0)),  # mu = 0: the cone is the ray
        ((0.0, 0.0, -1.0), 0.0, (0.0, 0.0, 0.0)),
    ]
    for v, mu, expected in cases:
        np.testing.assert_allclose(np.asarray(_soc(jnp.asarray(v), mu)), expected, atol=1e-15)


@pytest.mark.parametrize("shape", [(), (1,), (3, 1, 2, 1)])
def test_soc_projection_batches(shape):
    rng = np.random.default_rng(1)
    v = rng.normal(size=shape + (3,)) * 3
    out = np.asarray(soc_projection(jnp.asarray(v), 0.7))
    flat = np.stack([np.asarray(_soc(jnp.asarray(x), 0.7)) for x in v.reshape(-1, 3)])
    np.testing.assert_allclose(out.reshape(-1, 3), flat, rtol=0, atol=1e-15)
    assert out.shape == v.shape


@pytest.mark.parametrize(
    "v", [(0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0), (0.3, -0.2, 0.05), (1e-30, 0, 0)]
)
def test_projection_jacobians_are_finite(v):
    v = jnp.asarray(v)
    for jac in (
        _soc_jacfwd(v, 0.5),
        _soc_jacrev(v, 0.5),
        _cset_jacfwd(v, 0.5, 0.1, 2.0, False, jnp.zeros(2)),
        _cset_jacrev(v, 0.5, 0.1, 2.0, True, jnp.zeros(2)),
    ):
        assert np.all(np.isfinite(np.asarray(jac)))


def test_soc_projection_jacobian_matches_finite_differences():
    rng = np.random.default_rng(2)
    for _ in range(10):
        v = rng.normal(size=3)
        J = np.asarray(_soc_jacfwd(jnp.asarray(v), 0.6))
        h = 1e-6
        fd = np.stack(
            [
                (
                    np.asarray(_soc(jnp.asarray(v + h * e), 0.6))
                    - np.asarray(_soc(jnp.asarray(v - h * e), 0.6))
                )
                / (2 * h)
                for e in np.eye(3)
            ],
            axis=1,
        )
        np.testing.assert_allclose(J, fd, atol=1e-6)


def test_projections_match_cvxpy():
    """All three sets against Clarabel's projections on random points."""
    rng = np.random.default_rng(3)
    x = cp.Variable(3)
    vp, mup, lo, hi = cp.Parameter(3), cp.Parameter(nonneg=True), cp.Parameter(), cp.Parameter()
    up = cp.Parameter(3)
    s = cp.Variable()
    cone = cp.Problem(cp.Minimize(cp.sum_squares(x - vp)), [cp.norm(x[:2]) <= mup * x[2]])
    trunc = cp.Problem(
        cp.Minimize(cp.sum_squares(x - vp)),
        [cp.norm(x[:2]) <= mup * x[2], x[2] >= lo, x[2] <= hi],
    )
    ray = cp.Problem(cp.Minimize(cp.sum_squares(s * up - vp)), [s >= lo, s <= hi])
    worst = 0.0
    for _ in range(25):
        v = rng.normal(size=3) * rng.uniform(0.1, 10)
        mu, f_min = rng.uniform(0.1, 2), rng.uniform(0, 1)
        f_max = f_min + rng.uniform(0, 5)
        d = rng.normal(size=2)
        d /= np.linalg.norm(d)
        vp.value, mup.value, lo.value, hi.value, up.value = v, mu, f_min, f_max, np.r_[-mu * d, 1]
        cone.solve(solver=cp.CLARABEL)
        ref_cone = x.value.copy()
        trunc.solve(solver=cp.CLARABEL)
        ref_trunc = x.value.copy()
        ray.solve(solver=cp.CLARABEL)
        ref_ray = s.value * up.value
        v_ = jnp.asarray(v)
        for got, ref in (
            (_soc(v_, mu), ref_cone),
            (_cset(v_, mu, f_min, f_max, False, jnp.asarray(d)), ref_trunc),
            (_cset(v_, mu, f_min, f_max, True, jnp.asarray(d)), ref_ray),
        ):
            err = np.max(np.abs(np.asarray(got) - ref)) / (1 + np.linalg.norm(v))
            worst = max(worst, err)
    assert worst < 1e-6, worst


# --------------------------------------------------------------------------------------------
# Random instances and the Clarabel oracle
# --------------------------------------------------------------------------------------------


def _instance(rng, slide=None, slipping=True, block=False, nq=9):
    """A feasible instance: w = G f* for f* strictly inside the contact sets."""
    return force_instance(rng, RADII, MU, slide, slipping=slipping, block=block, nq=nq)


def _contact_constraints(f, inst, mu=MU, f_min=F_MIN, f_max=F_MAX):
    """The contact sets: truncated cones, and the rays of slipping contacts.

    A ray is its equality alone: the cone it lies on is implied (``f_z >= f_min > 0``), and
    stated as well it is active at every point of the ray, which left Clarabel at
    'optimal_inaccurate' on 3 of 1000 random instances with a slipping contact."""
    cons = []
    for i in range(inst["G"].shape[1] // 3):
        fi = f[3 * i : 3 * i + 3]
        cons += [fi[2] >= f_min, fi[2] <= f_max]
        speed = np.linalg.norm(inst["slip"][i])
        if inst["sliding"][i] and speed >= SET.slip_tol:
            cons.append(fi[:2] == -mu * inst["slip"][i] / speed * fi[2])
        else:
            cons.append(cp.norm(fi[:2]) <= mu * fi[2])
    return cons


def _clarabel(inst):
    """(status, f, objective, lam) of the same problem by cvxpy + Clarabel; ``lam`` (6,) the
    multiplier of ``G f = w`` (the optimum's sensitivity to the wrench)."""
    n = inst["G"].shape[1]
    f = cp.Variable(n)
    tau = inst["tau0"] + inst["Jc"].T @ f
    obj = 0.5 * cp.sum_squares(cp.multiply(np.sqrt(inst["W"]), tau)) + 0.5 * EPS * cp.sum_squares(f)
    wrench = inst["G"] @ f == inst["w"]
    prob = cp.Problem(cp.Minimize(obj), [wrench] + _contact_constraints(f, inst))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        prob.solve(solver=cp.CLARABEL)
    return prob.status, f.value, prob.value, wrench.dual_value


def _row_scale(G):
    length = np.sqrt(np.sum(G[3:] ** 2) / np.sum(G[:3] ** 2))
    return np.r_[1.0, 1.0, 1.0, np.full(3, 1 / length)]


def _objective(sol):
    """What the solver minimises, ``0.5 tau^T diag(W) tau + 0.5 eps |f|^2``, in float64 (shape
    of ``sol.cost``)."""
    f = np.asarray(sol.f, np.float64)
    return 0.5 * np.asarray(sol.cost, np.float64) + 0.5 * EPS * np.sum(f**2, axis=-1)


def _wrench_sensitivity(inst, lam):
    """``|S^-1 lam|``: how much the optimum moves per N of the scaled wrench residual
    ``|S (G f - w)|`` (``lam`` Clarabel's multiplier of ``G f = w``, in unscaled rows)."""
    return float(np.linalg.norm(lam / _row_scale(inst["G"])))


def _objective_tolerance(inst, lam, residual, value):
    """How far the solver's objective may lie from the optimum ``value`` (Clarabel's), from
    its stopping rule, for a solution with scaled wrench residual ``residual``.

    - The residual: the returned ``f`` lies in the contact sets exactly (a projection) but
      meets the wrench only within ``residual = |S (G f - w)|`` (a feasible verdict:
      ``<= res_tol (|S w| + F f_min)``). It is the optimum of the problem with wrench ``G f``
      at best, and the optimal value ``V`` is convex in the wrench with subgradient ``lam``, so
      ``|obj(f) - V(w)| <= |S^-1 lam| residual`` to first order (exact below ``V``). A narrowed
      cone (friction_margin) brings an instance nearer infeasibility, where ``lam`` is large:
      objective errors up to 8.3e-4 of ``V`` measured on 1044 random instances with margins of
      0.05..0.5 (solved with a margin), up to 1.4e-4 without one; so no fixed relative
      tolerance is the solver's (a flat 2e-4 stood here before).
    - Stopping: the last step was within ``step_tol`` (relative) of the one before; what that
      leaves of the descent has no closed form, and is allowed ``step_tol |V|``, the rule's
      own relative tolerance. Measured beyond the residual's term: at most 3.6e-6 of ``V``
      (515 random instances, each with and without a margin; x86-64, AMD EPYC).
    - Clarabel's own accuracy, ``CLARABEL_RTOL (1 + |V|)``.
    """
    return (
        _wrench_sensitivity(inst, lam) * float(residual)
        + STEP_TOL * abs(value)
        + CLARABEL_RTOL * (1 + abs(value))
    )


def _distance(inst):
    """min over the contact sets of |S (G f - w)|, relative to |S w| + F f_min."""
    S = _row_scale(inst["G"])
    f = cp.Variable(inst["G"].shape[1])
    prob = cp.Problem(
        cp.Minimize(cp.norm(cp.multiply(S, inst["G"] @ f - inst["w"]))),
        _contact_constraints(f, inst),
    )
    prob.solve(solver=cp.CLARABEL)
    return prob.value / (np.linalg.norm(S * inst["w"]) + 3 * F_MIN)


def _args(insts, dtype=np.float64):
    return force_arguments(insts, dtype)


def _one(inst, dtype=np.float64):
    return [jnp.asarray(inst[k] if k == "sliding" else np.asarray(inst[k], dtype)) for k in KEYS]


@pytest.fixture(scope="module")
def oracle_set():
    """48 feasible and 25 clearly infeasible instances with Clarabel's answers."""
    rng = np.random.default_rng(20261201)
    feasible = []
    for k in range(48):
        slide = None if k % 3 == 0 else int(rng.integers(3))
        feasible.append(_instance(rng, slide=slide, slipping=k % 6 != 1, block=k % 2 == 0))
    infeasible = []
    while len(infeasible) < 25:
        kind = len(infeasible) % 5
        inst = _instance(rng, slide=None if kind < 2 else int(rng.integers(3)), block=True)
        make_infeasible(rng, inst, kind)
        d = _distance(inst)
        if d >= 1e-2:  # a clear margin: 100 x the solver's res_tol
            inst["distance"] = d
            infeasible.append(inst)
    insts = feasible + infeasible
    refs = [_clarabel(i) for i in insts]
    return insts, refs, _solve_batch(*_args(insts), SET)


# --------------------------------------------------------------------------------------------
# The solver
# --------------------------------------------------------------------------------------------


def test_solver_matches_clarabel(oracle_set):
    """Same verdict on all 73 instances; same optimum on the 48 feasible ones, within what the
    stopping rule allows (_objective_tolerance).

    Worst gaps measured (x86-64 CPU, default settings: early exit, at most 200 steps),
    float64: verdict disagreements 0; relative objective gap 6.3e-5 (2.9e-9 when all 200
    steps run, see test_early_exit_keeps_verdicts), at most 0.31 of _objective_tolerance;
    force difference 3.1e-3 N (the cost is flat along directions weighted only by eps; 7.1e-5
    N after 200 steps); torque difference 6.2e-4 N m; least relative residual of an
    infeasible one 2.0e-2, never below its distance to the reachable wrenches (least distance
    1.8e-2). Feasible instances met the tolerances after 40 steps (median), 80 at most. The
    force and torque tolerances are measured ones (no bound follows from the stopping rule:
    the cost is flat along eps-weighted directions) with a factor of about 3.
    """
    insts, refs, sol = oracle_set
    _assert_matches_clarabel(insts, refs, sol)


def test_batch_program_matches_clarabel(oracle_set):
    """The batch program on the 73 instances at once (more lanes than LOCKSTEP_LANES: solved in
    visits of gathered pending lanes, as REACHABLE's chunks are): the same checks against
    Clarabel as test_solver_matches_clarabel."""
    insts, refs, _ = oracle_set
    active = jnp.ones(len(insts), bool)
    _assert_matches_clarabel(insts, refs, solve_forces_batch(*_args(insts), SET, active))


def _assert_matches_clarabel(insts, refs, sol):
    """Same verdict as Clarabel on every instance of the oracle set; on the feasible ones the
    same optimum within _objective_tolerance, forces within 1e-2 N, torques within 2e-3 N m;
    residuals within the verdict's tolerance, or at least the distance to the reachable set."""
    ok = np.array([r[0] == cp.OPTIMAL for r in refs])
    assert ok.sum() == 48 and set(r[0] for r in refs[48:]) == {cp.INFEASIBLE}
    np.testing.assert_array_equal(np.asarray(sol.feasible), ok)

    f = np.asarray(sol.f)
    obj = _objective(sol)
    for k in np.nonzero(ok)[0]:
        _, f_ref, v_ref, lam = refs[k]
        tau_ref = insts[k]["tau0"] + insts[k]["Jc"].T @ f_ref
        tol = _objective_tolerance(insts[k], lam, sol.residual[k], v_ref)
        assert abs(obj[k] - v_ref) <= tol, (k, obj[k], v_ref, tol)
        np.testing.assert_allclose(f[k], f_ref, atol=1e-2)
        np.testing.assert_allclose(np.asarray(sol.tau)[k], tau_ref, atol=2e-3)

    scale = np.array([np.linalg.norm(_row_scale(i["G"]) * i["w"]) + 3 * F_MIN for i in insts])
    rel = np.asarray(sol.residual) / scale
    # the verdict's own test, recomputed here in numpy: equal up to the rounding of the scale
    assert np.all(rel[ok] <= RES_TOL * (1 + ROUNDING))
    for k in np.nonzero(~ok)[0]:  # Clarabel's distance is accurate to its tolerances
        assert rel[k] >= insts[k]["distance"] - CLARABEL_RTOL
    assert not np.any(np.asarray(sol.converged)[~ok])


def test_float32_same_verdict(oracle_set):
    """float32 in, float32 out, finite, the same verdicts and nearly the same optimum: within
    the stopping rule's allowance, as float64 (measured 6.3e-5 relative, 0.31 of it; float32's
    rounding of the cost, ~1e-7 relative, is far inside step_tol)."""
    insts, refs, _ = oracle_set
    sol = _solve_batch(*_args(insts, np.float32), SET)
    for leaf in (sol.f, sol.tau, sol.cost, sol.residual, sol.margin):
        assert leaf.dtype == jnp.float32
        assert np.all(np.isfinite(np.asarray(leaf)))
    ok = np.array([r[0] == cp.OPTIMAL for r in refs])
    np.testing.assert_array_equal(np.asarray(sol.feasible), ok)
    f = np.asarray(sol.f, np.float64)
    obj = _objective(sol)
    for k in np.nonzero(ok)[0]:
        _, f_ref, v_ref, lam = refs[k]
        tol = _objective_tolerance(insts[k], lam, sol.residual[k], v_ref)
        assert abs(obj[k] - v_ref) <= tol, (k, obj[k], v_ref, tol)
        np.testing.assert_allclose(f[k], f_ref, atol=1e-2)


def test_sliding_force_lies_on_the_ray(oracle_set):
    """A slipping contact's force: tangential part exactly opposite the slip, |f_t| = mu f_z."""
    insts, _, sol = oracle_set
    picked = [
        k for k, i in enumerate(insts[:48]) if np.any(i["sliding"] & (np.abs(i["slip"]).sum(1) > 0))
    ]
    assert len(picked) >= 20
    for k in picked:
        inst = insts[k]
        assert bool(sol.feasible[k])
        i = int(np.argmax(inst["sliding"]))
        fi = np.asarray(sol.f)[k, 3 * i : 3 * i + 3]
        d = inst["slip"][i] / np.linalg.norm(inst["slip"][i])
        np.testing.assert_allclose(fi[:2], -MU * fi[2] * d, atol=1e-12 * (1 + fi[2]))
        assert abs(float(sol.margin[k, i])) <= 1e-12 * (1 + fi[2])
        assert F_MIN <= fi[2] <= F_MAX


def test_sliding_without_slip_is_rolling():
    rng = np.random.default_rng(5)
    inst = _instance(rng, slide=1, slipping=False)
    rolling = dict(inst, sliding=np.zeros(3, bool))
    a, b = _solve(*_one(inst), SET), _solve(*_one(rolling), SET)
    assert bool(a.feasible)
    np.testing.assert_array_equal(np.asarray(a.f), np.asarray(b.f))
    # below slip_tol counts as not slipping too
    slow = dict(inst, slip=np.full((3, 2), 0.3 * SET.slip_tol))
    np.testing.assert_array_equal(np.asarray(_solve(*_one(slow), SET).f), np.asarray(b.f))


@given(st.integers(0, 2**32 - 1), st.sampled_from([None, 0, 1, 2]), st.booleans())
def test_solution_invariants(seed, slide, block):
    """Whatever the verdict: f in the sets, tau and cost consistent, verdict implies tolerances."""
    rng = np.random.default_rng(seed)
    inst = _instance(rng, slide=slide, block=block)
    if rng.uniform() < 0.5:
        inst["w"] = inst["w"] * rng.uniform(-3, 10)
    sol = _solve(*_one(inst), SET)
    f = np.asarray(sol.f).reshape(3, 3)
    assert np.all(np.asarray(sol.margin) >= -1e-12 * (1 + f[:, 2]))
    assert np.all((f[:, 2] >= F_MIN - 1e-12) & (f[:, 2] <= F_MAX + 1e-12))
    tau = inst["tau0"] + inst["Jc"].T @ f.reshape(-1)
    np.testing.assert_allclose(np.asarray(sol.tau), tau, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(float(sol.cost), tau @ (inst["W"] * tau), rtol=1e-12)
    S = _row_scale(inst["G"])
    res = np.linalg.norm(S * (inst["G"] @ f.reshape(-1) - inst["w"]))
    np.testing.assert_allclose(float(sol.residual), res, rtol=1e-9, atol=1e-12)
    if bool(sol.feasible):  # the verdict's test (its scale recomputed in numpy)
        scale = np.linalg.norm(S * inst["w"]) + 3 * F_MIN
        assert float(sol.residual) <= RES_TOL * scale * (1 + ROUNDING)
        assert bool(sol.converged)
    assert 0 < int(sol.iterations) <= SET.outer_iterations * SET.inner_iterations


def _paper_grasp():
    """The paper's grasp (docs/design.md, "The system"): the 1 kg ellipsoid held from below at
    ellipse angle -50 deg."""
    th = np.deg2rad(-50.0)
    r, h = RADII[0] * np.cos(th), RADII[2] * np.sin(th)  # 0.1286 m out, 0.1226 m down
    n_out = np.array([np.cos(th) / RADII[0], np.sin(th) / RADII[2]])
    n_out /= np.linalg.norm(n_out)  # (0.557, -0.830) in the (radial, up) plane
    blocks = []
    for az in np.deg2rad([0.0, 120.0, 240.0]):
        e = np.array([np.cos(az), np.sin(az), 0.0])
        p = r * e + np.array([0, 0, h])
        z = -(n_out[0] * e + np.array([0, 0, n_out[1]]))
        x = np.array([-np.sin(az), np.cos(az), 0.0])
        R = np.stack([x, np.cross(z, x), z], axis=1)
        blocks.append(np.vstack([R, skew(p) @ R]))
    G = np.hstack(blocks)
    rng = np.random.default_rng(7)
    Jc = rng.normal(0, 0.15, (9, 9)) * np.kron(np.eye(3), np.ones((3, 3)))
    weight = np.array([0, 0, 9.81, 0, 0, 0])  # the contacts must carry m g
    return dict(
        G=G,
        w=weight,
        Jc=Jc,
        tau0=np.zeros(9),
        W=np.ones(9),
        sliding=np.zeros(3, bool),
        slip=np.zeros((3, 2)),
    )


def test_paper_scale_grasp_and_f_max():
    inst = _paper_grasp()
    sol = _solve(*_one(inst), SET)
    assert bool(sol.feasible)
    fz = np.asarray(sol.f).reshape(3, 3)[:, 2]
    assert np.all((fz > 1.0) & (fz < 10.0)), fz  # a few N per finger
    # Each finger lifts at most (0.830 + mu 0.557) f_z = 1.11 f_z, so 9.81 N needs f_z >= 2.9 N.
    assert not bool(_solve(*_one(inst), SolverSettings(f_max=2.0)).feasible)
    assert bool(_solve(*_one(inst), SolverSettings(f_max=4.0)).feasible)
    # The fingers below cannot push the object down.
    assert not bool(_solve(*_one(dict(inst, w=-inst["w"])), SET).feasible)


@pytest.mark.parametrize(
    "where", ["w", "G", "Jc", "tau0", "W", "slip_sliding", "slip_rolling", "mu", "all"]
)
def test_nan_inputs_are_infeasible(where):
    rng = np.random.default_rng(8)
    inst = _instance(rng, slide=0)
    settings = SET
    if where == "slip_sliding":
        inst["slip"][0, 0] = np.nan
    elif where == "slip_rolling":
        inst["slip"][2, 1] = np.nan
    elif where == "mu":
        settings = SolverSettings(mu=float("nan"))
    elif where == "all":
        inst = {k: (v if k == "sliding" else np.full_like(v, np.nan)) for k, v in inst.items()}
    else:
        inst[where] = inst[where].copy()
        inst[where].flat[3] = np.nan
    sol = _solve(*_one(inst), settings)
    assert sol.feasible.dtype == jnp.bool_ and sol.feasible.shape == ()
    assert not bool(sol.feasible)
    assert 0 < int(sol.iterations) <= settings.outer_iterations * settings.inner_iterations


def test_early_exit_keeps_verdicts(oracle_set):
    """The early exit changes no verdict on the 73 instances: every infeasible one is proved
    so by the separating hyperplane (and no feasible one), in fewer steps; the objective
    stays within the two solutions' allowances (_objective_tolerance, each against Clarabel's
    optimum) of the one after all steps (measured 6.3e-5 relative, 0.20 of the allowance)."""
    insts, refs, early = oracle_set
    full = _solve_batch(*_args(insts), SolverSettings.default(early_exit=False))
    ok = np.array([r[0] == cp.OPTIMAL for r in refs])
    np.testing.assert_array_equal(np.asarray(early.feasible), np.asarray(full.feasible))
    np.testing.assert_array_equal(np.asarray(early.certified_infeasible), ~ok)
    total = SET.outer_iterations * SET.inner_iterations
    assert np.all(np.asarray(full.iterations) == total)
    it = np.asarray(early.iterations)
    assert np.all(it % SET.inner_iterations == 0) and it.max() < total
    assert np.all(it[~ok] < it[ok].max())  # proofs of infeasibility come early
    o_e, o_f = _objective(early), _objective(full)
    for k in np.nonzero(ok)[0]:
        _, _, v_ref, lam = refs[k]
        tol = sum(_objective_tolerance(insts[k], lam, s.residual[k], v_ref) for s in (early, full))
        assert abs(o_e[k] - o_f[k]) <= tol, (k, o_e[k], o_f[k], tol)


@given(st.integers(0, 2**32 - 1), st.sampled_from([None, 0, 1]), st.floats(-2.0, 12.0))
def test_infeasibility_certificate_is_sound(seed, slide, scale):
    """Whenever the solver claims a proof of infeasibility, no force in the contact sets
    meets the wrench within res_tol (cvxpy + Clarabel: the least residual exceeds it)."""
    rng = np.random.default_rng(seed)
    inst = _instance(rng, slide=slide)
    inst["w"] = inst["w"] * scale
    sol = _solve(*_one(inst), SET)
    if bool(sol.certified_infeasible):
        assert not bool(sol.feasible)
        assert _distance(inst) > RES_TOL - CLARABEL_RTOL  # the reference, to its accuracy


def test_inactive_solve_is_skipped():
    """active=False: no steps, verdict False, forces still in the sets."""
    inst = _instance(np.random.default_rng(3), slide=None)
    sol = _solve(*_one(inst), SET, False)
    assert int(sol.iterations) == 0 and not bool(sol.feasible)
    f = np.asarray(sol.f).reshape(3, 3)
    assert np.all((f[:, 2] >= F_MIN - 1e-12) & (f[:, 2] <= F_MAX + 1e-12))
    assert bool(_solve(*_one(inst), SET, True).feasible)


def test_vmap_equals_single_calls(oracle_set):
    insts, _, batch = oracle_set
    picked = [0, 1, 2, 3, 48, 49, 50]
    singles = [_solve(*_one(insts[k]), SET) for k in picked]
    stacked = jax.tree.map(lambda *x: np.stack(x), *singles)
    rows = jax.tree.map(lambda x: np.asarray(x)[np.asarray(picked)], batch)
    assert isinstance(batch, ForceSolution)
    for name in ("feasible", "converged", "iterations"):
        np.testing.assert_array_equal(getattr(rows, name), getattr(stacked, name))
    for name in ("f", "tau", "cost", "residual", "margin"):
        np.testing.assert_allclose(
            getattr(rows, name), getattr(stacked, name), rtol=1e-9, atol=1e-9
        )


def test_no_recompilation():
    traces = []

    def counted(*args):
        traces.append(1)
        return solve_forces(*args)

    fn = jax.jit(counted)
    rng = np.random.default_rng(9)
    a, b = _instance(rng, slide=2), _instance(rng)
    jax.block_until_ready(fn(*_one(a), SET))
    size = fn._cache_size()
    jax.block_until_ready(fn(*_one(b), SET))  # new values, same shapes
    jax.block_until_ready(fn(*_one(a), SolverSettings(res_tol=1e-3, eps=1e-3, f_max=20.0)))
    assert fn._cache_size() == size and len(traces) == 1
    jax.block_until_ready(fn(*_one(a), SolverSettings(inner_iterations=5)))  # static: recompiles
    assert fn._cache_size() == size + 1 and len(traces) == 2
    # the batched entry point too
    batch = jax.jit(jax.vmap(solve_forces, in_axes=(0,) * 7 + (None,)))
    jax.block_until_ready(batch(*_args([a, b]), SET))
    jax.block_until_ready(batch(*_args([b, a]), SolverSettings(step_tol=1e-3, mu=0.4)))
    assert batch._cache_size() == 1


def test_settings_are_pytrees_with_static_iteration_counts():
    leaves, treedef = jax.tree.flatten(SET)
    assert (
        len(leaves) == 10
    )  # eps, rho, alpha, mu, friction_margin, f_min, f_max, res_tol, step_tol, slip_tol
    assert jax.tree.unflatten(treedef, leaves) == SET
    assert jax.tree.structure(SolverSettings(inner_iterations=3)) != treedef
    assert SolverSettings.default(mu=0.3).mu == 0.3


@given(seed=st.integers(0, 2**32 - 1), slide=st.sampled_from([None, 0, 2]), m=st.floats(0.05, 0.5))
# Issue 20, item 2: on an AMD EPYC host the narrowed solve's cost (8.527031) came out below the
# wider one's (8.527061), 3.5e-6 relative, against a 1e-6 allowance; both optima are in fact
# equal (the margin does not bind there) and each solve is within its stopping rule.
@example(seed=536870911, slide=0, m=0.25)
def test_friction_margin_narrows_the_cones_not_the_rays(seed, slide, m):
    """A second formulation: margin m on mu is the solve with rolling cones of mu (1 - m) and
    the slipping rays of mu, i.e. the solve with mu' = mu (1 - m) whose slipping instance's ray
    was built for mu (a slipping contact's force is then the same)."""
    rng = np.random.default_rng(seed)
    inst = _instance(rng, slide=slide)
    a = _solve(*_one(inst), SolverSettings(friction_margin=m))
    fa = np.asarray(a.f).reshape(-1, 3)
    rolling = ~inst["sliding"]
    tol = 1e-6 * (1 + np.abs(fa[:, 2]))
    # inside the narrower cones where rolling, on the mu ray where slipping
    assert np.all((np.linalg.norm(fa[:, :2], axis=1) <= MU * (1 - m) * fa[:, 2] + tol)[rolling])
    if slide is not None:
        d = inst["slip"][slide] / np.linalg.norm(inst["slip"][slide])
        np.testing.assert_allclose(fa[slide, :2], -MU * d * fa[slide, 2], atol=1e-9)
    if slide is None:  # all rolling: exactly the solve with mu (1 - m), the same arithmetic
        b = _solve(*_one(inst), SolverSettings(mu=MU * (1 - m)))
        assert bool(a.feasible) == bool(b.feasible)
        np.testing.assert_allclose(np.asarray(a.f), np.asarray(b.f), atol=1e-12)
    # A narrower set never lowers the optimum: V_m(w) >= V(w) for the optimal values of the
    # objective (what the solver minimises; its cost tau^T W tau alone leaves out eps |f|^2
    # and need not follow). Each solve is only within its stopping rule of its own optimum,
    # so the comparison is against Clarabel's wide optimum V with the allowance derived from
    # it (_objective_tolerance): f_a lies in the narrowed sets and meets the wrench G f_a, so
    # obj(f_a) >= V_m(G f_a) >= V(G f_a) >= V(w) - |S^-1 lam| |S (G f_a - w)| (V convex in the
    # wrench, lam its subgradient, Clarabel's multiplier): a bound with no room for the
    # solver's rounding or its stopping, only for Clarabel's accuracy: the wide problem's
    # multiplier times the residual the narrowed solve stopped at (issue 20's example: 3.7e-6
    # of V below it, the allowance 1.2e-4 of V).
    if not bool(a.feasible):
        return
    status, _, v_wide, lam = _clarabel(inst)
    assert status == cp.OPTIMAL  # feasible by construction: w = G f*
    allowance = _wrench_sensitivity(inst, lam) * float(a.residual) + CLARABEL_RTOL * (1 + v_wide)
    obj_a = float(_objective(a))
    assert obj_a >= v_wide - allowance, (obj_a, v_wide, allowance)
    # ... and the solver's own wide solve: below obj(f_a) by at most both allowances
    c = _solve(*_one(inst), SET)
    if bool(c.feasible):
        tol_c = _objective_tolerance(inst, lam, c.residual, v_wide)
        assert obj_a >= float(_objective(c)) - allowance - tol_c


@given(st.integers(0, 10_000), st.sampled_from([None, 0, 2, (True, False, True)]), st.booleans())
def test_shared_instances_are_feasible_by_construction(seed, sliding, slipping):
    """jaxmanip.testing's generator (the bench's too): w = G f*, f* strictly inside the rolling
    cones, on the Coulomb ray opposite the slip for slipping contacts."""
    inst = force_instance(np.random.default_rng(seed), RADII, MU, sliding, slipping=slipping)
    f = inst["f_star"].reshape(3, 3)
    np.testing.assert_allclose(inst["G"] @ inst["f_star"], inst["w"], atol=1e-12)
    assert np.all(f[:, 2] > 0)
    for i in range(3):
        speed = np.linalg.norm(inst["slip"][i])
        assert (speed > 0) == (bool(inst["sliding"][i]) and slipping)
        if speed > 0:
            np.testing.assert_allclose(f[i, :2], -MU * f[i, 2] * inst["slip"][i] / speed)
        else:
            assert np.linalg.norm(f[i, :2]) < MU * f[i, 2]
    # the grasp map's blocks are rotations and [p]x R
    for i in range(3):
        R = inst["G"][:3, 3 * i : 3 * i + 3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
