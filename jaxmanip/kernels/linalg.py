"""Small dense linear algebra in plain jnp, and the NaN-safe helpers of every kernel.

No LAPACK custom calls inside traced kernels (docs/kernels.md, "No LAPACK in traced code"): the
matrices are tiny (n <= ~12) and eliminated unrolled. The NaN-safe helpers: docs/kernels.md,
"NaN-safe arithmetic".
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

# ----------------------------------------------------------------------------- NaN-safe helpers
# The double ``jnp.where``: values and gradients finite at x = 0; a NaN input stays NaN.


def safe_sqrt(x: jnp.ndarray) -> jnp.ndarray:
    """``sqrt(x)`` elementwise for ``x >= 0``; 0 with gradient 0 (not inf) at ``x = 0``; NaN
    stays NaN. Negative inputs (round-off in a sum of squares) give 0."""
    low = x <= 0  # False for NaN, which then flows through sqrt
    return jnp.where(low, jnp.zeros_like(x), jnp.sqrt(jnp.where(low, jnp.ones_like(x), x)))


def safe_norm(x: jnp.ndarray, axis: int = -1) -> jnp.ndarray:
    """``|x|`` (Euclidean) along ``axis``, ``(..., n) -> (...)``; 0 with gradient 0 at
    ``x = 0``; NaN stays NaN."""
    return safe_sqrt(jnp.sum(x * x, axis=axis))


def safe_div(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """``a / b`` where ``b != 0``, else 0 (finite gradients either way); NaN stays NaN."""
    nz = b != 0
    return jnp.where(nz, a / jnp.where(nz, b, jnp.ones_like(b)), jnp.zeros_like(a * b))


def safe_normalize(v: jnp.ndarray) -> jnp.ndarray:
    """``v / |v|`` over the last axis, ``(..., n) -> (..., n)``; 0 (finite gradient) at
    ``v = 0``; NaN stays NaN."""
    return safe_div(v, safe_norm(v)[..., None])


def take_rows(a: jnp.ndarray, idx: tuple) -> jnp.ndarray:
    """``a[idx]`` along axis 0 for a static tuple of indices: a (strided) slice where they step
    evenly, else a gather (docs/kernels.md, "Few kernels per call")."""
    step = idx[1] - idx[0] if len(idx) > 1 else 1
    if step > 0 and idx == tuple(range(idx[0], idx[0] + step * len(idx), step)):
        return a[idx[0] : idx[0] + step * (len(idx) - 1) + 1 : step]
    return a[np.asarray(idx)]


def spd_solve(A: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """x = A^-1 b for symmetric positive-definite A (n, n); b (n,) or (n, m); static n, m.

    Gauss-Jordan elimination without pivoting on the augmented matrix [A | b], unrolled over
    the n pivots, one elementwise update of the whole array each (docs/kernels.md, "Few
    kernels per call"). It reads the whole of A, which must be symmetric. A non-positive pivot
    gives NaN entries (callers test ``isfinite``).
    """
    n = A.shape[-1]
    vec = b.ndim == 1
    M = jnp.concatenate([A, b[:, None] if vec else b], axis=1)
    rows = jnp.arange(n)[:, None]
    for k in range(n):
        p = M[k, k]
        r = M[k] / jnp.where(p > 0, p, jnp.nan)
        M = jnp.where(rows == k, r[None, :], M - M[:, k : k + 1] * r[None, :])
    x = M[:, n:]
    return x[:, 0] if vec else x


# The eigenvalue bounds (lambda_max_bound, lambda_min_lower) are jaxmanip.kernels.batch_minor's:
# one definition for a single matrix (no batch axis) and a batch of them (batch last).
