"""``jaxmanip check``'s own derivatives and the planner's accelerations (issue 20): the check
differentiates a plan's samples with formulas of its own (seven samples, sixth order), the
planner's qdd is a fourth-order difference of its qd, and eq. (11) holds to 1e-4 of the torques
for plans of short and long edges, while a plan whose torques took second-order differences
fails."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _planner_cases import CFG, MODEL
from hypothesis import example, given
from hypothesis import strategies as st

from jaxmanip import Plan
from jaxmanip.check import TOL, angular_velocity, check_plan, sample_derivative
from jaxmanip.io.planfile import plan_arrays, read_plan, write_plan
from jaxmanip.kernels import dynamics
from jaxmanip.kernels.geometry import so3_exp
from jaxmanip.planning.local_planner import sample_accelerations
from jaxmanip.planning.tree import Planner

# ----------------------------------------------------------------------------- the differences


@given(
    points=st.sampled_from([5, 7, 9]),
    n=st.integers(9, 40),
    seed=st.integers(0, 2**31 - 1),
)
def test_sample_derivative_exact_on_polynomials(points, n, seed):
    """Order points - 1: the derivative of any polynomial of degree < points is exact, at every
    sample of every edge (windows shifted at the ends, never across an edge boundary)."""
    rng = np.random.default_rng(seed)
    h = rng.uniform(0.005, 0.05)
    t = np.concatenate([np.arange(n) * h, 3.0 + np.arange(n) * 2 * h])  # two edges, two steps
    edge = np.repeat([0, 1], n)
    c = rng.normal(size=(2, points, 3))  # a different polynomial on each edge (a jump between)
    x = np.zeros((2 * n, 3))
    dx = np.zeros((2 * n, 3))
    for e in (0, 1):
        tt = t[edge == e] - t[edge == e][0]
        x[edge == e] = sum(c[e, i] * tt[:, None] ** i for i in range(points))
        dx[edge == e] = sum(i * c[e, i] * tt[:, None] ** (i - 1) for i in range(1, points))
    got = sample_derivative(x, t, edge, points)
    np.testing.assert_allclose(got, dx, rtol=1e-7, atol=1e-7 * np.abs(dx).max())


def test_sample_derivative_order():
    """Halving the step cuts the error of a smooth function's derivative by 2^(points - 1)
    (within a factor 2: the asymptotic constant is not reached exactly)."""
    for points in (5, 7):
        errs = []
        for n in (21, 41):
            t = np.linspace(0.0, 1.0, n)
            got = sample_derivative(np.sin(3 * t)[:, None], t, np.zeros(n, int), points)[:, 0]
            errs.append(np.abs(got - 3 * np.cos(3 * t)).max())
        assert errs[0] / errs[1] > 2 ** (points - 1) / 2, (points, errs)


def test_angular_velocity_of_a_constant_rate_rotation():
    w = np.array([0.3, -0.2, 0.5])
    t = np.linspace(0.0, 1.0, 51)
    R = np.stack([np.asarray(so3_exp(jnp.asarray(w * tk))) for tk in t])
    got = angular_velocity(R, t, np.zeros(51, int))
    np.testing.assert_allclose(got, np.broadcast_to(w, got.shape), atol=1e-9)


@given(
    T=st.integers(21, 60),
    C=st.integers(5, 12),
    start=st.integers(-2, 60),
    seed=st.integers(0, 2**31 - 1),
)
@example(T=21, C=5, start=-2, seed=0)  # chunk 0: the edge's first samples
@example(T=21, C=5, start=17, seed=0)  # the edge's last samples
def test_planner_accelerations_are_five_sample_differences(T, C, start, seed):
    """The planner's qdd (a hard-coded stencil on a chunk's window) equals the five-sample
    polynomial derivative (the check's Vandermonde solve) at every sample of the chunk that lies
    inside the edge, whatever the rows outside the edge hold (here NaN), and without the last two
    rows of the window (the integration has not reached them yet: NaN here too)."""
    start = min(start, T - 1)
    rng = np.random.default_rng(seed)
    h = rng.uniform(0.01, 0.04)
    qd = rng.normal(size=(T, 3))
    ref = sample_derivative(qd, h * np.arange(T), np.zeros(T, int), 5)
    rows = np.arange(start - 4, start + C + 4)
    window = np.full((C + 8, 3), np.nan)
    inside = (rows >= 0) & (rows < T)
    window[inside] = qd[rows[inside]]
    window[-2:] = np.nan
    idx = start + np.arange(C)
    got = np.asarray(sample_accelerations(jnp.asarray(window), h, jnp.asarray(idx), T))
    keep = (idx >= 0) & (idx < T)
    assert np.all(np.isfinite(got[keep]))
    np.testing.assert_allclose(got[keep], ref[idx[keep]], rtol=1e-9, atol=1e-9)


# ----------------------------------------------------------------------------- plans


@pytest.fixture(scope="module")
def planner():
    return Planner(CFG, MODEL, batch=1)


def _plan(planner, dT, seed, tmp_path_factory):
    cfg = dataclasses.replace(CFG, trajectory=dataclasses.replace(CFG.trajectory, dT=dT))
    planner.set_task(cfg)
    (r,) = planner.run([seed], explain=False)
    assert r.success, f"dT = {dT}, seed {seed}: no plan"
    path = tmp_path_factory.mktemp("plan") / f"plan_dT{dT}.npz"
    write_plan(path, plan_arrays(r, cfg, MODEL))
    return path


@pytest.fixture(scope="module")
def plans(planner, tmp_path_factory):
    """Plans of the +-45 deg task with edges of 0.5 s, 1 s and 2 s (trajectory.dT_range's ends)."""
    return {dT: _plan(planner, dT, 2, tmp_path_factory) for dT in (0.5, 1.0, 2.0)}


@pytest.mark.slow
@pytest.mark.parametrize("dT", [0.5, 1.0, 2.0])
def test_plans_pass_check_at_every_duration(plans, dT):
    checks = check_plan(read_plan(plans[dT]))
    assert all(c.ok for c in checks), "\n".join(c.line() for c in checks)


def _second_order_torques(plan: Plan) -> np.ndarray:
    """The plan's torques with qdd from second-order differences (np.gradient, one-sided at the
    edge ends), as the planner computed them before issue 20: tau + M (qdd_2 - qdd_5)."""
    smp = plan.samples
    t, edge, q, qd = smp.t, smp.edge, smp.q, smp.qd
    qdd2 = np.zeros_like(qd)
    for e in np.unique(edge):
        i = edge == e
        qdd2[i] = np.gradient(qd[i], t[i], axis=0, edge_order=2)
    qdd5 = sample_derivative(qd, t, edge, 5)
    g = jnp.asarray(CFG.world.gravity)
    with jax.enable_x64(True):
        f = jax.jit(jax.vmap(lambda a, b, c: dynamics.inverse_dynamics(MODEL, a, b, c, g)))
        d = np.asarray(f(jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd2))) - np.asarray(
            f(jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd5))
        )
    return smp.tau + d


@pytest.mark.slow
def test_second_order_torques_fail_check(plans, tmp_path):
    """The 0.5 s plan with its torques from second-order differences (the pre-issue-20 planner)
    fails check on eq. (11) and on nothing else."""
    plan = read_plan(plans[0.5])
    arrays = plan.to_arrays()
    arrays["tau"] = _second_order_torques(plan)
    tau = plan.samples.tau
    rel = np.linalg.norm(arrays["tau"] - tau, axis=1) / np.linalg.norm(tau, axis=1)
    assert rel.max() > 10 * TOL["hand_dynamics_rtol"]  # the change is one the check must see
    bad = tmp_path / "second_order.npz"
    write_plan(bad, arrays)
    failed = [c.name for c in check_plan(read_plan(bad)) if not c.ok]
    assert failed == ["hand dynamics (eq. 11)"]
