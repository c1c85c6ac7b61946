"""The LAPACK-free small linear algebra (jaxmanip.kernels.linalg, jaxmanip.kernels.batch_minor) against numpy.
The eigenvalue bounds are batch_minor's, for one matrix (no batch axis) and for a batch."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from jaxmanip.kernels import batch_minor
from jaxmanip.kernels.batch_minor import lambda_max_bound, lambda_min_lower
from jaxmanip.kernels.linalg import (
    safe_div,
    safe_norm,
    safe_normalize,
    safe_sqrt,
    spd_solve,
)


def _spd(seed, n, cond):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    ev = np.geomspace(1.0, 1.0 / cond, n)
    return Q @ np.diag(ev) @ Q.T, ev


@given(st.integers(0, 10_000), st.integers(1, 9), st.integers(0, 10), st.floats(1.0, 1e6))
def test_spd_solve(seed, n, m, cond):
    """Against numpy's LU solve, for one right-hand side (n,) and for m columns (n, m)."""
    A, _ = _spd(seed, n, cond)
    rng = np.random.default_rng(seed + 1)
    for b in (rng.normal(size=n), rng.normal(size=(n, m))):
        x = np.asarray(spd_solve(jnp.asarray(A), jnp.asarray(b)))
        assert x.shape == b.shape
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-6 * cond, atol=1e-9 * cond)


@given(st.integers(0, 10_000), st.integers(2, 9), st.floats(1.0, 1e4))
def test_eigenvalue_bounds(seed, n, cond):
    A, ev = _spd(seed, n, cond)
    lmax = float(lambda_max_bound(jnp.asarray(A)))
    assert ev.max() * (1 - 1e-12) <= lmax <= ev.max() * n ** (1 / 32) * (1 + 1e-12)
    lmin = float(lambda_min_lower(jnp.asarray(A)))
    assert ev.min() / n ** (1 / 32) * (1 - 1e-9) <= lmin <= ev.min() * (1 + 1e-9)


def test_singular_and_nan():
    A = np.diag([1.0, 1.0, 0.0])
    assert float(lambda_min_lower(jnp.asarray(A))) == 0.0
    assert float(lambda_min_lower(jnp.full((3, 3), jnp.nan))) == 0.0
    # a non-positive pivot: NaN, never a finite answer
    for A in (-np.eye(2), np.diag([1.0, 0.0]), np.array([[1.0, 2.0], [2.0, 1.0]])):
        assert not np.all(np.isfinite(np.asarray(spd_solve(jnp.asarray(A), jnp.ones(2)))))


def test_no_custom_calls():
    """The point of the module: the lowered program has no LAPACK custom call."""
    A = jnp.eye(6) * 2.0
    text = jax.jit(lambda a: (spd_solve(a, a[0]), lambda_min_lower(a))).lower(A).as_text()
    assert "custom_call" not in text
    assert "custom_call" in jax.jit(jnp.linalg.solve).lower(A, A[0]).as_text()


# (magnitudes where x * x does not underflow: below ~1e-154 the norm itself underflows to 0)
_moderate = st.floats(-1e3, 1e3).filter(lambda v: v == 0 or abs(v) > 1e-100)


@given(st.lists(_moderate, min_size=1, max_size=6))
def test_safe_helpers_agree_with_numpy_and_keep_gradients_finite(xs):
    x = np.asarray(xs, dtype=np.float64)
    n = np.linalg.norm(x)
    np.testing.assert_allclose(float(safe_norm(jnp.asarray(x))), n, rtol=1e-14, atol=1e-300)
    np.testing.assert_allclose(float(safe_sqrt(jnp.float64(n * n))), n, rtol=1e-14)
    want = x / n if n > 0 else np.zeros_like(x)
    np.testing.assert_allclose(np.asarray(safe_normalize(jnp.asarray(x))), want, atol=1e-14)
    for f in (safe_norm, lambda v: jnp.sum(safe_normalize(v)), lambda v: safe_div(v[0], v[-1])):
        assert np.all(np.isfinite(np.asarray(jax.grad(f)(jnp.asarray(x)))))


def test_safe_helpers_at_zero_and_nan():
    z = jnp.zeros(3)
    assert float(safe_norm(z)) == 0.0 and float(safe_sqrt(jnp.float64(0))) == 0.0
    np.testing.assert_array_equal(np.asarray(jax.grad(safe_norm)(z)), 0.0)
    assert float(jax.grad(safe_sqrt)(jnp.float64(0))) == 0.0
    assert float(safe_div(jnp.float64(1), jnp.float64(0))) == 0.0
    # A NaN never becomes a finite norm, root, quotient or direction (a NaN pose must not look
    # like a zero distance or a zero slip).
    nan = jnp.array([1.0, jnp.nan, 0.0])
    assert np.isnan(float(safe_norm(nan)))
    assert np.isnan(float(safe_sqrt(jnp.float64(np.nan))))
    assert np.isnan(float(safe_div(jnp.float64(np.nan), jnp.float64(2))))
    assert np.all(np.isnan(np.asarray(safe_normalize(nan))))
    assert float(safe_sqrt(jnp.float64(-1e-18))) == 0.0  # round-off below zero


@jax.jit
def _bounds_both_layouts(A):
    """(lambda_min_lower, lambda_max_bound) of A (B, n, n) batch-minor, and lambda_min_lower of
    each matrix alone (no batch axis) under vmap, which XLA runs batch-major: one compilation
    per n."""
    Am = batch_minor.minor(A)
    return (
        batch_minor.lambda_min_lower(Am),
        batch_minor.lambda_max_bound(Am),
        jax.vmap(lambda_min_lower)(A),
    )


@given(st.integers(0, 10_000), st.sampled_from((2, 3, 6, 9)), st.floats(1.0, 1e4))
def test_batch_minor_bounds(seed, n, cond):
    """``batch_minor``'s eigenvalue bounds, lane by lane, against numpy's eigenvalues and against
    the same bounds of each matrix alone, vmapped (the other layout): a batch of SPD matrices of
    condition up to ``cond``, with a singular, an indefinite and a NaN lane among them (each
    lane's answer its own: those give 0, and their neighbours are unaffected)."""
    rng = np.random.default_rng(seed)
    mats = [_spd(seed + i, n, c)[0] for i, c in enumerate(rng.uniform(1.0, cond, size=5))]
    mats.insert(1, np.diag(np.r_[np.ones(n - 1), 0.0]))  # singular
    mats.insert(3, -np.eye(n))  # indefinite
    mats.insert(5, np.full((n, n), np.nan))
    mats.append(1e-170 * np.eye(n))  # SPD, but its inverse's norm overflows: 0 in both layouts
    A = np.stack(mats)  # (B, n, n)
    lmin, lmax, ref = (np.asarray(a) for a in _bounds_both_layouts(jnp.asarray(A)))
    assert lmin.shape == (A.shape[0],)
    np.testing.assert_array_equal(lmin[[1, 3, 5, 8]], 0.0)
    np.testing.assert_array_equal(ref[[1, 3, 5, 8]], 0.0)
    spd = [0, 2, 4, 6, 7]
    # rounding of an inverse of condition c: ~ c eps relative; 1e-9 c leaves a wide margin
    np.testing.assert_allclose(lmin[spd], ref[spd], rtol=1e-9 * cond)
    for i in spd:
        ev = np.linalg.eigvalsh(A[i])
        assert ev.min() / n ** (1 / 32) * (1 - 1e-9) <= lmin[i] <= ev.min() * (1 + 1e-9)
        assert ev.max() * (1 - 1e-12) <= lmax[i] <= ev.max() * n ** (1 / 32) * (1 + 1e-12)


def _np_lambda_max_bound(a: np.ndarray, squarings: int) -> float:
    """The normalised squarings' bound in numpy, the recursion written out: ``t0 = |a|_F``,
    ``b = a / t0``, then ``b = b @ b`` normalised ``squarings`` times, the bound
    ``prod_j t_j^(2^-j)``; an independent formulation of batch_minor's."""
    t = np.linalg.norm(a)
    if t == 0:
        return 0.0
    b, log_bound = a / t, np.log(t)
    for j in range(1, squarings + 1):
        b = b @ b
        tj = np.linalg.norm(b)
        b = b / tj
        log_bound += np.log(tj) / 2**j
    return float(np.exp(log_bound))


@given(st.integers(0, 10_000), st.sampled_from((2, 3, 6, 9)), st.integers(-1, 5))
def test_batch_minor_bounds_against_the_recursion(seed, n, squarings):
    """``lambda_max_bound`` (a batch, and one matrix with no batch axis) against the recursion
    in numpy, every number of squarings (none and a negative count: the Frobenius norm), a zero
    matrix giving 0; ``lambda_min_lower`` as ``1 / lambda_max_bound(A^-1)`` with numpy's
    inverse."""
    A = np.stack([_spd(seed + i, n, 10.0 ** (i % 4))[0] for i in range(5)] + [np.zeros((n, n))])
    got = np.asarray(batch_minor.lambda_max_bound(batch_minor.minor(jnp.asarray(A)), squarings))
    want = np.array([_np_lambda_max_bound(a, squarings) for a in A])
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert got[-1] == 0.0
    one = float(lambda_max_bound(jnp.asarray(A[0]), squarings))
    np.testing.assert_allclose(one, want[0], rtol=1e-12)
    lmin = np.asarray(batch_minor.lambda_min_lower(batch_minor.minor(jnp.asarray(A[:5]))))
    ref = np.array([1 / _np_lambda_max_bound(np.linalg.inv(a), 4) for a in A[:5]])
    np.testing.assert_allclose(lmin, ref, rtol=1e-9 * 10.0**3)


@given(st.integers(0, 10_000), st.sampled_from((1, 6, 9)), st.integers(1, 10), st.floats(1.0, 1e6))
def test_batch_minor_spd_solve(seed, n, m, cond):
    """``batch_minor.spd_solve`` lane by lane against numpy's LU solve, for m right-hand sides,
    with a lane that is not positive definite among them: NaN there, the others unaffected."""
    rng = np.random.default_rng(seed)
    A = np.stack([_spd(seed + i, n, c)[0] for i, c in enumerate(rng.uniform(1, cond, size=4))])
    A[2] = -A[2]
    b = rng.normal(size=(4, n, m))
    x = np.asarray(_spd_solve_minor(jnp.asarray(A), jnp.asarray(b)))
    assert x.shape == b.shape
    assert np.all(np.isnan(x[2]))
    for i in (0, 1, 3):
        want = np.linalg.solve(A[i], b[i])
        np.testing.assert_allclose(x[i], want, rtol=1e-6 * cond, atol=1e-9 * cond)


@jax.jit
def _spd_solve_minor(A, b):
    """batch_minor.spd_solve of A (B, n, n), b (B, n, m), batch-major in and out."""
    return batch_minor.major(batch_minor.spd_solve(batch_minor.minor(A), batch_minor.minor(b)))
