"""The planner's one damped Gauss-Newton (jaxmanip.planning.ik) against numpy: on a linear
least-squares problem it converges to numpy's solution, a masked variable never moves, a
projected run ends at the bound-constrained minimum of a separable problem, and one step is
the damped normal equations."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxmanip.planning.ik import damped_gauss_newton, damped_step, linearize, trace_damping


def _problem(seed, m=8, n=4):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(m, n)) + 2.0 * np.eye(m, n)
    b = rng.normal(size=m)
    return A, b, rng.normal(size=n)


@jax.jit
def _solve_linear(A, b, x0):
    return damped_gauss_newton(lambda x: A @ x - b, x0, 40)


@given(seed=st.integers(0, 2**31 - 1))
@settings(max_examples=20, deadline=None)
def test_linear_least_squares_reaches_numpys_solution(seed):
    A, b, x0 = _problem(seed)
    want = np.linalg.lstsq(A, b, rcond=None)[0]
    got = np.asarray(_solve_linear(jnp.asarray(A), jnp.asarray(b), jnp.asarray(x0)))
    np.testing.assert_allclose(got, want, atol=1e-9 * (1 + np.abs(want).max()))


def test_masked_variables_stay_and_the_rest_solve_their_part():
    """With variable 1 masked out, it keeps its start value and the others solve the least
    squares problem with it fixed there (numpy on the reduced columns)."""
    A, b, x0 = _problem(3)
    mask = np.array([1.0, 0.0, 1.0, 1.0])
    got = np.asarray(
        jax.jit(lambda A, b, x0, m: damped_gauss_newton(lambda x: A @ x - b, x0, 40, mask=m))(
            jnp.asarray(A), jnp.asarray(b), jnp.asarray(x0), jnp.asarray(mask)
        )
    )
    assert got[1] == x0[1]
    keep = mask > 0
    want = np.linalg.lstsq(A[:, keep], b - A[:, ~keep] @ x0[~keep], rcond=None)[0]
    np.testing.assert_allclose(got[keep], want, atol=1e-9)


def test_projected_steps_stay_within_bounds():
    """A separable problem (A = I): the bound-constrained minimum is the clipped target, and
    every iterate's projection keeps the answer inside [lower, upper]."""
    target = jnp.asarray([2.0, -3.0, 0.5])
    lower, upper = jnp.asarray([-1.0, -1.0, -1.0]), jnp.asarray([1.0, 1.0, 1.0])
    got = jax.jit(
        lambda x0: damped_gauss_newton(lambda x: x - target, x0, 20, lower=lower, upper=upper)
    )(jnp.zeros(3))
    np.testing.assert_allclose(got, np.clip(np.asarray(target), -1.0, 1.0), atol=1e-12)


def test_damping_and_step_are_the_normal_equations():
    """One step by hand: lambda = 1e-9 + 1e-3 tr(H) / n min(1, |r|^2) and dx = (H + lambda
    I)^-1 J^T r, by numpy."""
    A, b, x0 = _problem(5)
    lin = linearize(lambda x: jnp.asarray(A) @ x - jnp.asarray(b), jnp.asarray(x0))
    r = A @ x0 - b
    H = A.T @ A
    lam = 1e-9 + 1e-3 * np.trace(H) / H.shape[0] * min(1.0, r @ r)
    np.testing.assert_allclose(float(trace_damping(lin)), lam, rtol=1e-14)
    dx = np.linalg.solve(H + lam * np.eye(H.shape[0]), A.T @ r)
    np.testing.assert_allclose(np.asarray(damped_step(lin, lam)), dx, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(
        np.asarray(damped_step(lin, lam, jnp.linalg.solve)), dx, rtol=1e-10, atol=1e-12
    )
