"""Small dense linear algebra in plain jnp: no LAPACK custom calls inside traced kernels.

Why: on XLA's CPU runtime (jax 0.10.2) the batched local planner deadlocked (all threads in
futex_wait) once LAPACK custom calls (``jnp.linalg.svd`` / ``solve``) sat in the same vmapped
program as the solver's loops, for batches of 4+ edges. The matrices here are tiny (n <= ~12),
so an unrolled Cholesky is as fast and keeps the program free of custom calls.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

# ----------------------------------------------------------------------------- NaN-safe helpers
# One source for the guarded square root, norm and division of every kernel. The double
# ``jnp.where`` keeps 0 out of the branch not taken, so values AND gradients stay finite at the
# degenerate point (x = 0); a NaN input stays NaN (it must never turn into a finite distance, a
# zero slip or a feasible verdict; kernels test ``isfinite``).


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


def cholesky(A: jnp.ndarray) -> jnp.ndarray:
    """Lower Cholesky factor L of a symmetric positive-definite A (n, n) (static n, unrolled).

    A non-positive pivot gives NaN entries (callers test ``isfinite``).
    """
    n = A.shape[-1]
    L: list[list[Any]] = [[None] * n for _ in range(n)]  # filled entry by entry, unrolled
    zero = jnp.zeros_like(A[0, 0])
    for j in range(n):
        s = A[j, j] - sum((L[j][k] * L[j][k] for k in range(j)), zero)
        d = jnp.sqrt(jnp.where(s > 0, s, jnp.nan))
        L[j][j] = d
        for i in range(j + 1, n):
            t = A[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), zero)
            L[i][j] = t / d
    rows = [jnp.stack([L[i][k] if k <= i else zero for k in range(n)]) for i in range(n)]
    return jnp.stack(rows)


def cho_solve(L: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """Solve (L L^T) x = b for x; b (n,) or (n, m)."""
    n = L.shape[-1]
    y: list[Any] = [None] * n
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc = acc - L[i, k] * y[k]
        y[i] = acc / L[i, i]
    x: list[Any] = [None] * n
    for i in reversed(range(n)):
        acc = y[i]
        for k in range(i + 1, n):
            acc = acc - L[k, i] * x[k]
        x[i] = acc / L[i, i]
    return jnp.stack(x)


def spd_solve(A: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """x = A^-1 b for symmetric positive-definite A (n, n); b (n,) or (n, m)."""
    return cho_solve(cholesky(A), b)


def lambda_max_bound(a: jnp.ndarray, squarings: int = 4) -> jnp.ndarray:
    """Upper bound on the largest eigenvalue of a symmetric PSD matrix ``a`` (m, m).

    ``lambda_max(a) <= |a^(2^k)|_F^(1/2^k) <= m^(1/2^(k+1)) lambda_max(a)``, by ``k`` normalised
    squarings (no eigensolver); for ``k = 4`` and ``m = 9`` at most 7 % above the true value.
    """
    t0 = jnp.sqrt(jnp.sum(a * a))
    t0_safe = jnp.where(t0 > 0, t0, jnp.ones_like(t0))
    b = a / t0_safe
    log_bound = jnp.log(t0_safe)
    for j in range(1, squarings + 1):
        b = b @ b
        tj = jnp.sqrt(jnp.sum(b * b))
        tj_safe = jnp.where(tj > 0, tj, jnp.ones_like(tj))
        b = b / tj_safe
        log_bound = log_bound + jnp.log(tj_safe) / (2**j)
    return jnp.where(t0 > 0, jnp.exp(log_bound), jnp.zeros_like(t0))


def lambda_min_lower(A: jnp.ndarray) -> jnp.ndarray:
    """A lower bound (within ~7 % for n <= 9) on the smallest eigenvalue of an SPD matrix A:
    ``1 / lambda_max_bound(A^-1)``. 0 when A is singular or indefinite (or not finite)."""
    n = A.shape[-1]
    inv = spd_solve(A, jnp.eye(n, dtype=A.dtype))
    inv = 0.5 * (inv + inv.T)
    ok = jnp.all(jnp.isfinite(inv))
    bound = lambda_max_bound(jnp.where(ok, inv, jnp.eye(n, dtype=A.dtype)))
    return jnp.where(ok & (bound > 0), 1.0 / jnp.where(bound > 0, bound, 1.0), 0.0)
