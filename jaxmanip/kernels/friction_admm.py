"""The ADMM block of the force solve, batch-minor: every piece of the loop once, for B lanes.

Between :func:`jaxmanip.kernels.friction_problem.setup` and
:func:`~jaxmanip.kernels.friction_problem.answer`, the iterates of B instances are ``(n, B)``
(:mod:`jaxmanip.kernels.batch_minor`; B is 1 for a single solve). One block: the x-step map
for the block's penalty, ``inner`` ADMM steps (OSQP's splitting; docs/friction.md, "The
solver")::

    x  = M (z - u) + c            the x-step: argmin over G f = w of the cost + (rho/2)|x - z + u|^2
    xr = alpha x + (1 - alpha) z  over-relaxation
    z  = P_C(xr + u)              the contact sets (eqs. 6, 7)
    u  = u + xr - z

then the block end's checks (the two tolerances, the infeasibility certificate) and the
penalty rebalanced.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from . import batch_minor as bm
from .friction_cone import cone_scale
from .friction_problem import ForceProblem
from .linalg import safe_div

__all__ = [
    "AdmmState",
    "BlockCheck",
    "MinorProblem",
    "admm_block",
    "admm_step",
    "block_check",
    "certified_infeasible",
    "project",
    "rebalanced_penalty",
    "to_minor",
    "x_step_map",
]


class MinorProblem(NamedTuple):
    """What the loop reads of a :class:`~jaxmanip.kernels.friction_problem.ForceProblem`,
    batch-minor (B lanes, n = 3F, k = n - 6): Gs, Gy (6, n, B); ws (6, B); GGinv (6, 6, B);
    Bf (F, 3, 3, B) the slip reparametrisation; x_p (n, B); N (n, k, B); Hn (k, k, B); a (k, B);
    mu_y (F, B) and inv_1pmu2 = 1 / (1 + mu_y^2) (F, B); alpha, f_min, f_max, res_tol,
    step_tol, w_scale, rho0 (B,)."""

    Gs: jax.Array
    Gy: jax.Array
    ws: jax.Array
    GGinv: jax.Array
    Bf: jax.Array
    x_p: jax.Array
    N: jax.Array
    Hn: jax.Array
    a: jax.Array
    mu_y: jax.Array
    inv_1pmu2: jax.Array
    alpha: jax.Array
    f_min: jax.Array
    f_max: jax.Array
    res_tol: jax.Array
    step_tol: jax.Array
    w_scale: jax.Array
    rho0: jax.Array


class AdmmState(NamedTuple):
    """The loop's carry, batch-minor (B lanes, ``n`` variables ``y``).

    Attributes (shape):
      k          (B,) int32  blocks run
      z          (n, B)      the contact-set iterate
      u          (n, B)      the scaled multiplier of ``x = z`` (for the current ``rho``)
      rho        (B,)        the penalty of the next block
      dz, du     (B,)        ``|z - z_prev|`` and ``|xr - z|`` of the last step
      done       (B,) bool   the verdict is decided (or the lane is inactive)
      infeasible (B,) bool   certified infeasible at the last block end
    """

    k: jax.Array
    z: jax.Array
    u: jax.Array
    rho: jax.Array
    dz: jax.Array
    du: jax.Array
    done: jax.Array
    infeasible: jax.Array


class BlockCheck(NamedTuple):
    """The tolerances at an iterate, per lane: f (n, B) the forces ``B z``; residual (B,)
    ``|Gs f - ws|``; met (B,) bool the wrench tolerance; settled (B,) bool the step tolerance."""

    f: jax.Array
    residual: jax.Array
    met: jax.Array
    settled: jax.Array


def to_minor(p: ForceProblem) -> MinorProblem:
    """The loop's fields of a batch-major problem (leading axis B), batch axis moved last."""
    get = {"Bf": p.B, "inv_1pmu2": 1 / (1 + p.mu_y * p.mu_y)}
    return MinorProblem(
        *(bm.minor(get[k] if k in get else getattr(p, k)) for k in MinorProblem._fields)
    )


def project(p: MinorProblem, y: jax.Array) -> jax.Array:
    """``P_C(y)`` per lane, (n, B) -> (n, B): each contact's truncated cone (``mu_y``)."""
    n = y.shape[0]
    y3 = y.reshape(n // 3, 3, -1)
    k, z = cone_scale(y3[:, 0], y3[:, 1], y3[:, 2], p.mu_y, p.inv_1pmu2, p.f_min, p.f_max)
    t_mask = jnp.asarray([1, 1, 0], y.dtype)[None, :, None]  # (k y_t, z) by masks
    z_mask = jnp.asarray([0, 0, 1], y.dtype)[None, :, None]
    return (y3 * (k[:, None] * t_mask) + z[:, None] * z_mask).reshape(n, -1)


def x_step_map(p: MinorProblem, rho: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(M (n, n, B), c (n, B))`` with the x-step ``x = M v + c``, ``v = z - u``:
    ``x = x_p + N (N^T H N + rho I)^-1 N^T (rho v - g - H x_p)``; once per block."""
    k = p.Hn.shape[0]
    eye = jnp.eye(k, dtype=p.Hn.dtype)[:, :, None]
    NR = bm.matmul(p.N, bm.spd_inverse(p.Hn + rho * eye))
    return rho * bm.matmul(NR, bm.transpose(p.N)), p.x_p - bm.matvec(NR, p.a)


def admm_step(p: MinorProblem, M, c, z, u):
    """One ADMM step per lane (module docstring): ``(z, u, x, xr)`` after it, each (n, B)."""
    x = bm.matvec(M, z - u) + c
    xr = p.alpha * x + (1 - p.alpha) * z
    y = xr + u
    z_new = project(p, y)
    return z_new, y - z_new, x, xr


def _forces(p: MinorProblem, z: jax.Array) -> jax.Array:
    """``f = B z`` per lane, (n, B) -> (n, B)."""
    n = z.shape[0]
    z3 = z.reshape(n // 3, 3, -1)
    f = p.Bf[:, :, 0] * z3[:, None, 0]
    for j in (1, 2):
        f = f + p.Bf[:, :, j] * z3[:, None, j]
    return f.reshape(n, -1)


def block_check(p: MinorProblem, z, dz, du) -> BlockCheck:
    """The tolerances at ``z`` (n, B) after a step of sizes dz, du (B,): the wrench
    ``|Gs f - ws| <= res_tol w_scale``, the step ``dz + du <= step_tol (|f| + F f_min)``."""
    F = z.shape[0] // 3
    f = _forces(p, z)
    residual = bm.norm(bm.matvec(p.Gs, f) - p.ws)
    met = residual <= p.res_tol * p.w_scale
    settled = dz + du <= p.step_tol * (bm.norm(f) + F * p.f_min)
    return BlockCheck(f, residual, met, settled)


def certified_infeasible(p: MinorProblem, z: jax.Array) -> jax.Array:
    """(B,) bool, a separating hyperplane: with ``lam = (Gy Gy^T)^-1 (ws - Gy z)`` and
    ``d = Gy^T lam``, every y in the (compact) sets has ``lam . Gy y <= sum_i max(f_min a_i,
    f_max a_i)``, ``a_i = d_iz + mu_i |d_it|``; below ``lam . ws - res_tol w_scale |lam|``,
    no y meets the wrench within the tolerance, at any step count (docs/friction.md,
    "Infeasibility certificate")."""
    lam = bm.matvec(p.GGinv, p.ws - bm.matvec(p.Gy, z))
    d = bm.matvec(bm.transpose(p.Gy), lam)
    d3 = d.reshape(d.shape[0] // 3, 3, -1)
    a = d3[:, 2] + p.mu_y * bm.norm(d3[:, :2].swapaxes(0, 1))
    support = jnp.sum(jnp.maximum(p.f_min * a, p.f_max * a), axis=0)
    bound = bm.dot(lam, p.ws) - p.res_tol * p.w_scale * bm.norm(lam)
    return support < bound


def rebalanced_penalty(p: MinorProblem, rho, x, z, dz, u) -> jax.Array:
    """(B,), the next block's penalty (OSQP's rule): ``rho`` times the square root of the
    relative primal residual ``|x - z| / max(|x|, |z|)`` over the relative dual residual
    ``|dz| / |u|``, kept within [1e-3, 1e3] of the first penalty."""
    prim = safe_div(bm.norm(x - z), jnp.maximum(bm.norm(x), bm.norm(z)))
    dual = safe_div(dz, bm.norm(u))
    ratio = jnp.sqrt(safe_div(prim, dual))
    ratio = jnp.where(jnp.isfinite(ratio) & (ratio > 0), ratio, jnp.ones_like(ratio))
    return jnp.clip(rho * ratio, p.rho0 * 1e-3, p.rho0 * 1e3)


def admm_block(p: MinorProblem, inner: int, st: AdmmState) -> AdmmState:
    """``inner`` ADMM steps at each lane's penalty ``st.rho``, then the block end's checks,
    the certificate and the next penalty; ``done`` where both tolerances hold, the lane is
    certified infeasible, or its iterate is not finite."""
    M, c = x_step_map(p, st.rho)

    def step(_, carry):
        z, u = carry[:2]
        z_new, u_new, x, _ = admm_step(p, M, c, z, u)
        return z_new, u_new, z, x

    # every step in the loop, the last one's input z and its x carried out (docs/friction.md,
    # "Batch-minor loop": the block end then reads z from memory)
    z, u, z_prev, x = lax.fori_loop(0, inner, step, (st.z, st.u, st.z, jnp.zeros_like(st.z)))
    xr = p.alpha * x + (1 - p.alpha) * z_prev  # as admm_step's
    dz, du = bm.norm(z - z_prev), bm.norm(xr - z)
    chk = block_check(p, z, dz, du)
    infeasible = certified_infeasible(p, z)
    rho_new = rebalanced_penalty(p, st.rho, x, z, dz, u)
    u = u * (st.rho / rho_new)
    done = (chk.met & chk.settled) | infeasible | ~jnp.all(jnp.isfinite(z), axis=0)
    return AdmmState(st.k + 1, z, u, rho_new, dz, du, done, infeasible)
