"""The batch-minor layout: small matrices and vectors of a batch with the batch as LAST axis.

With the batch last, ``(m, n, B)``, every elementwise operation and every term of a small
product is one loop over the B lanes, which XLA:CPU vectorises, where the batch-major ``(B, m,
n)`` ran instance by instance (docs/kernels.md, "Batch-minor layout").

Conventions: an array ``(..., B)`` holds one ``(...)``-shaped value per lane ``b``; ``B`` may be
any trailing shape as long as the operands agree on it. Plain ``jnp``, no custom calls, any float
dtype. :func:`minor` / :func:`major` move the batch axis between the layouts.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .linalg import safe_sqrt

__all__ = [
    "lambda_max_bound",
    "lambda_min_lower",
    "major",
    "matmul",
    "matvec",
    "minor",
    "norm",
    "spd_inverse",
    "spd_solve",
    "transpose",
]


def minor(a: jax.Array) -> jax.Array:
    """``(B, ...) -> (..., B)``: the leading batch axis moved last."""
    return jnp.moveaxis(a, 0, -1)


def major(a: jax.Array) -> jax.Array:
    """``(..., B) -> (B, ...)``: the trailing batch axis moved first (inverse of :func:`minor`)."""
    return jnp.moveaxis(a, -1, 0)


def matvec(A: jax.Array, x: jax.Array) -> jax.Array:
    """``A x`` per lane: A (m, n, B), x (n, B) -> (m, B).

    A reduction over n, not n unrolled products (docs/kernels.md, "Batch-minor layout")."""
    return jnp.sum(A * x[None], axis=1)


def matmul(A: jax.Array, C: jax.Array) -> jax.Array:
    """``A C`` per lane: A (m, k, B), C (k, n, B) -> (m, n, B) (a reduction over k)."""
    return jnp.sum(A[:, :, None] * C[None], axis=1)


def transpose(A: jax.Array) -> jax.Array:
    """``A^T`` per lane: (m, n, B) -> (n, m, B)."""
    return jnp.swapaxes(A, 0, 1)


def dot(x: jax.Array, y: jax.Array) -> jax.Array:
    """``x . y`` per lane: (n, B), (n, B) -> (B,)."""
    return jnp.sum(x * y, axis=0)


def norm(x: jax.Array) -> jax.Array:
    """``|x|`` per lane, (n, B) -> (B,); 0 with gradient 0 at 0, NaN stays NaN
    (:func:`jaxmanip.kernels.linalg.safe_norm` over the leading axis)."""
    return safe_sqrt(dot(x, x))


def spd_inverse(a: jax.Array) -> jax.Array:
    """Inverse of a small symmetric positive definite matrix per lane, (m, m, B) -> (m, m, B).

    Gauss-Jordan elimination without pivoting, pivots floored at ``m * machine eps *
    max|diag|`` (no zero pivot; the force solver's x-step map and affine set), on the
    batch-minor layout: each pivot one rank-1 update and masked writes of the whole array.
    """
    m = a.shape[0]
    dt = a.dtype
    diag = jnp.stack([a[i, i] for i in range(m)])  # (m, B)
    floor = m * jnp.finfo(dt).eps * jnp.max(jnp.abs(diag), axis=0)
    floor = jnp.where(floor > 0, floor, jnp.asarray(jnp.finfo(dt).tiny, dt))
    idx = jnp.arange(m)
    extra = (1,) * (a.ndim - 2)
    for k in range(m):
        row_k = (idx == k).reshape(m, 1, *extra)
        col_k = (idx == k).reshape(1, m, *extra)
        p = jnp.maximum(a[k, k], floor)
        r = a[k] / p
        c = a[:, k]
        b = a - c[:, None] * r[None, :]
        b = jnp.where(row_k, r[None, :], b)
        b = jnp.where(col_k, -c[:, None] / p, b)
        a = jnp.where(row_k & col_k, 1 / p, b)
    return a


def _spd_inverse_or_nan(a: jax.Array) -> jax.Array:
    """Inverse of a small symmetric matrix per lane, (m, m, B) -> (m, m, B), NaN in the lanes
    where a pivot is not positive (:func:`jaxmanip.kernels.linalg.spd_solve`'s contract: not
    positive definite, or not finite). In-place Gauss-Jordan without pivoting, one reciprocal
    per pivot and lane (a division per entry would be recomputed by every consumer of it)."""
    m = a.shape[0]
    idx = jnp.arange(m)
    extra = (1,) * (a.ndim - 2)
    for k in range(m):
        row_k = (idx == k).reshape(m, 1, *extra)
        col_k = (idx == k).reshape(1, m, *extra)
        p = a[k, k]
        p_inv = 1 / jnp.where(p > 0, p, jnp.nan)
        r = a[k] * p_inv
        c = a[:, k]
        b = a - c[:, None] * r[None, :]
        b = jnp.where(row_k, r[None, :], b)
        b = jnp.where(col_k, -c[:, None] * p_inv, b)
        a = jnp.where(row_k & col_k, p_inv, b)
    return a


def _squarings(a: jax.Array, squarings: int) -> tuple[jax.Array, jax.Array]:
    """``(log_bound, t0)`` per lane for (m, m, B) a: ``log_bound = sum_j 2^-j log t_j`` over
    the norms ``t_j = |b_j|_F`` of ``b_0 = a``, ``b_{j+1} = (b_j / t_j)^2`` (a zero norm taken
    as 1), j = 0 .. squarings (a static int; none below 1: ``log t0`` alone), and
    ``t0 = |a|_F``.

    Every norm that reads ``a`` is taken inside the ``fori_loop`` (the last, of the loop's
    output, after it), so that ``a`` is materialised once (docs/kernels.md, "Eigenvalue
    bounds"); the same operations in the same order as the norms taken apart."""

    def norm_f(b):
        t = jnp.sqrt(jnp.sum(b * b, axis=(0, 1)))
        return t, jnp.where(t > 0, t, jnp.ones_like(t))

    def square(j, carry):
        b, log_bound, w, t0 = carry
        t, t_safe = norm_f(b)
        x = b * (1 / t_safe)
        return matmul(x, x), log_bound + jnp.log(t_safe) * w, 0.5 * w, jnp.where(j == 0, t, t0)

    zero = jnp.zeros(a.shape[2:], a.dtype)
    init = (a, zero, jnp.asarray(1.0, a.dtype), zero)
    b, log_bound, w, t0 = jax.lax.fori_loop(0, squarings, square, init)
    _, t_safe = norm_f(b)
    if squarings < 1:  # no trip: the loop set no t0
        t0 = norm_f(a)[0]
    return log_bound + jnp.log(t_safe) * w, t0


def lambda_max_bound(a: jax.Array, squarings: int = 4) -> jax.Array:
    """An upper bound on the largest eigenvalue of a symmetric PSD matrix per lane,
    (m, m, *B) -> B (B may be empty: one matrix), by ``k = squarings`` normalised squarings,
    no eigensolver: ``lambda_max(a) <= |a^(2^k)|_F^(1/2^k) <= m^(1/2^(k+1)) lambda_max(a)``
    (for ``k = 4`` and ``m = 9`` at most 7 % above the true value; docs/kernels.md,
    "Eigenvalue bounds"). 0 for a zero matrix."""
    log_bound, t0 = _squarings(a, squarings)
    return jnp.where(t0 > 0, jnp.exp(log_bound), jnp.zeros_like(t0))


def lambda_min_lower(a: jax.Array) -> jax.Array:
    """A lower bound (within ~7 % for m <= 9) on the smallest eigenvalue of a symmetric
    positive definite matrix per lane, (m, m, *B) -> B (B may be empty: one matrix), as
    ``1 / lambda_max_bound(a^-1)``; 0 (never NaN) where ``a`` is singular, indefinite or not
    finite: a pivot of its inverse not positive, an entry not finite, or an inverse so large
    that its Frobenius norm overflows."""
    inv = _spd_inverse_or_nan(a)
    inv = 0.5 * (inv + transpose(inv))
    log_bound, t0 = _squarings(inv, 4)
    bound = jnp.exp(log_bound)
    ok = jnp.isfinite(t0) & (t0 > 0) & (bound > 0)
    return jnp.where(ok, 1.0 / jnp.where(ok, bound, 1.0), 0.0)


def spd_solve(a: jax.Array, b: jax.Array) -> jax.Array:
    """``x = a^-1 b`` per lane for symmetric positive definite a (m, m, B), b (m, k, B) ->
    (m, k, B): :func:`jaxmanip.kernels.linalg.spd_solve`'s Gauss-Jordan elimination on ``[a | b]``
    (no pivoting, NaN in the lanes where a pivot is not positive), with one reciprocal per
    pivot and lane in place of its divisions (equal to rounding)."""
    m = a.shape[0]
    M = jnp.concatenate([a, b], axis=1)
    rows = jnp.arange(m).reshape(m, 1, *(1,) * (a.ndim - 2))
    for k in range(m):
        p = M[k, k]
        r = M[k] * (1 / jnp.where(p > 0, p, jnp.nan))
        M = jnp.where(rows == k, r[None], M - M[:, k][:, None] * r[None])
    return M[:, m:]
