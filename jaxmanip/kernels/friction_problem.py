"""The force-distribution problem (eqs. 6, 7, 10, 11, 20): the solver's settings and answer types,
and the two per-instance ends of the solve, :func:`setup` and :func:`answer`.

:func:`setup` turns one instance's arguments into a :class:`ForceProblem` (cast to one dtype,
moment rows scaled, slipping contacts reparametrised, the affine set ``G f = w`` and the cost on
it built); :func:`answer` turns the ADMM loop's end (:class:`LoopEnd`) into a
:class:`ForceSolution`. Both are written for one instance and vmapped by
:func:`jaxmanip.kernels.friction_batch.solve_forces_batch`; the loop between them is
:mod:`jaxmanip.kernels.friction_admm`'s (docs/friction.md, "The solver").
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._pytree import pytree_dataclass, static
from .batch_minor import spd_inverse
from .linalg import safe_div, safe_norm

__all__ = ["ForceProblem", "ForceSolution", "LoopEnd", "SolverSettings", "answer", "setup"]


@pytree_dataclass
class SolverSettings:
    """Settings of the force solve (docs/friction.md, "Settings" for how the defaults were
    chosen).

    Static (they fix the iteration count; a change recompiles):
      outer_iterations  blocks of ADMM steps; after each the penalty is rebalanced and the
                        verdict's tolerances are evaluated
      inner_iterations  ADMM steps per block, ``>= 1``; ``outer * inner`` steps at most
      early_exit        stop an instance at the first block end where its verdict is decided
                        (tolerances met, certified infeasible, or iterates not finite); a decided
                        instance keeps its state. ``False``: every block, the verdict at the end
    Traced (a change never recompiles; cast to the inputs' dtype):
      eps       weight of ``0.5 |f|^2`` in the cost [units of ``W`` times m^2]
      rho       initial ADMM penalty, relative: ``rho * trace(H) / n``, ``H`` the cost's Hessian
      alpha     over-relaxation of ADMM, in (0, 2)
      mu        friction coefficient (eqs. 6, 7)
      friction_margin  m in [0, 1): rolling (and non-slipping) contacts stay inside the cone
                ``mu (1 - m)``; a slipping contact's segment keeps ``mu``
      f_min     least normal force [N]; f_max  a finger's normal-force capability [N]
      res_tol   wrench tolerance, relative: ``|S (G f - w)| <= res_tol * (|S w| + F f_min)``
      step_tol  last ADMM step ``|dz| + |du| <= step_tol * (|f| + F f_min)``
      slip_tol  slip speed below which a sliding contact is not slipping [m/s]
    """

    outer_iterations: int = static(default=10)
    inner_iterations: int = static(default=20)
    early_exit: bool = static(default=True)
    eps: float | jax.Array = 1e-4
    rho: float | jax.Array = 10.0
    alpha: float | jax.Array = 1.8
    mu: float | jax.Array = 0.5
    friction_margin: float | jax.Array = 0.0
    f_min: float | jax.Array = 0.1
    f_max: float | jax.Array = 30.0
    res_tol: float | jax.Array = 1e-4
    step_tol: float | jax.Array = 1e-4
    slip_tol: float | jax.Array = 1e-6

    @classmethod
    def default(cls, **overrides) -> SolverSettings:
        """The defaults above, with any field overridden by keyword."""
        return cls(**overrides)


@pytree_dataclass
class ForceSolution:
    """Result of the force solve for one instant and one mode (``n = 3F``; a batch: a leading
    axis on every field).

    Attributes (shape):
      f          (n,)  contact forces, per contact (x, y, z) in its contact frame [N]; always
                       in the contact sets (up to rounding), whatever the verdict
      tau        (nq,) joint torques ``tau0 + Jc^T f`` (eq. 11) [N m]
      cost       ()    ``tau^T diag(W) tau``, the integrand ``L`` of eq. 20
      residual   ()    ``|S (G f - w)|`` [N], moment rows divided by the grasp's length ``l``
      margin     (F,)  friction margin ``mu (1 - m) f_z - |f_t|`` [N] (``-m mu f_z`` on a segment)
      feasible   ()    bool verdict: inputs and outputs finite, wrench within ``res_tol``, last
                       step within ``step_tol``, active, not certified infeasible
      converged  ()    bool, the last ADMM step moved the iterates by at most ``step_tol``
      iterations ()    int32: ADMM steps run (0 for an inactive instance)
      certified_infeasible () bool, a separating hyperplane proves that no force in the contact
                       sets meets the wrench within ``res_tol`` (``feasible`` is then ``False``)
    """

    f: jax.Array
    tau: jax.Array
    cost: jax.Array
    residual: jax.Array
    margin: jax.Array
    feasible: jax.Array
    converged: jax.Array
    iterations: jax.Array
    certified_infeasible: jax.Array


@pytree_dataclass
class ForceProblem:
    """One instance after :func:`setup`; ``n = 3F`` variables ``y`` (``f = B y``), ``nq`` joints.

    Attributes (shape):
      G, w, Jc, tau0, W, slip  the inputs, cast: (6, n), (6,), (n, nq), (nq,), (nq,), (F, 2)
      Gs, ws    (6, n), (6,)   ``S G``, ``S w`` (moment rows divided by the length ``l``)
      B         (F, 3, 3)      per contact ``f_i = B_i y_i`` (identity, or ``[0 0 u_i]``)
      Gy        (6, n)         ``Gs B``, the grasp map on ``y``
      GGinv     (6, 6)         ``(Gy Gy^T)^-1``
      x_p       (n,)           least-norm solution of ``Gy x = ws``
      N         (n, n - 6)     orthonormal basis of the null space of ``Gy``
      Hn, a     (n - 6, n - 6), (n - 6,)  the cost on the null space: N^T H N, N^T (g + H x_p)
      mu_y      (F,)           friction coefficient of each contact's set in ``y`` (0: a segment)
      mu_cone   ()             ``mu (1 - friction_margin)``, rolling and non-slipping contacts
      eps, rho_rel, alpha, f_min, f_max, res_tol, step_tol  () the settings, cast
      w_scale   ()             ``|ws| + F f_min``, the scale of the tolerances
      rho0      ()             the first ADMM penalty, ``rho_rel trace(H) / n``
    """

    G: jax.Array
    w: jax.Array
    Jc: jax.Array
    tau0: jax.Array
    W: jax.Array
    slip: jax.Array
    Gs: jax.Array
    ws: jax.Array
    B: jax.Array
    Gy: jax.Array
    GGinv: jax.Array
    x_p: jax.Array
    N: jax.Array
    Hn: jax.Array
    a: jax.Array
    mu_y: jax.Array
    mu_cone: jax.Array
    eps: jax.Array
    rho_rel: jax.Array
    alpha: jax.Array
    f_min: jax.Array
    f_max: jax.Array
    res_tol: jax.Array
    step_tol: jax.Array
    w_scale: jax.Array
    rho0: jax.Array


class LoopEnd(NamedTuple):
    """What :func:`answer` reads of the ADMM loop's end, one instance (``n = 3F``).

    Attributes (shape):
      f (n,) the forces ``B z`` of the last iterate; residual () ``|Gs f - ws|``; met, settled
      () bool the two tolerances there; u (n,) the scaled multiplier; blocks () int32 blocks
      run; infeasible () bool certified infeasible at the last block end.
    """

    f: jax.Array
    residual: jax.Array
    met: jax.Array
    settled: jax.Array
    u: jax.Array
    blocks: jax.Array
    infeasible: jax.Array


def null_basis(proj: jax.Array, k: int) -> jax.Array:
    """Orthonormal basis (m, k) of the range of an orthogonal projector ``proj`` (m, m) of rank
    ``k`` (static), by pivoted deflation: the column of largest norm, normalised, its outer
    product subtracted, ``k`` times. Plain ``jnp`` (no QR or SVD custom call)."""
    m = proj.shape[-1]
    idx = jnp.arange(m)
    cols = []
    for _ in range(k):
        pick = (idx == jnp.argmax(jnp.diagonal(proj))).astype(proj.dtype)
        col = proj @ pick
        q = safe_div(col, safe_norm(col))
        proj = proj - q[:, None] * q[None, :]
        cols.append(q)
    return jnp.stack(cols, axis=1) if cols else jnp.zeros((m, 0), proj.dtype)


def _row_scaled(G: jax.Array, w: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(Gs, ws) = (S G, S w)``, (6, n) and (6,): moment rows divided by the grasp's
    characteristic length ``l = sqrt(|G_moment|_F^2 / |G_force|_F^2)`` (1 where that is 0)."""
    dt = G.dtype
    length = jnp.sqrt(safe_div(jnp.sum(G[3:] * G[3:]), jnp.sum(G[:3] * G[:3])))
    length = jnp.where(length > 0, length, jnp.ones_like(length))
    row_scale = jnp.concatenate([jnp.ones((3,), dt), jnp.full((3,), 1, dt) / length])
    return G * row_scale[:, None], w * row_scale


def _slip_variables(Gs, Jc, sliding, slip, mu, slip_tol) -> tuple[jax.Array, ...]:
    """Slipping contacts (eq. 7) reparametrised: ``f_i = B_i y_i``, ``B_i = [0 0 u_i]``,
    ``y_i = (0, 0, s_i)``; identity for the others. Returns ``(slipping (F,) bool, B (F, 3, 3),
    Gy = Gs B (6, n), Jy = B^T Jc (n, nq), reg (n,))``, ``|f|^2 = y^T diag(reg) y`` on the sets."""
    dt = Gs.dtype
    n = Gs.shape[1]
    F = n // 3
    slipping = sliding & (safe_norm(slip) >= slip_tol)
    d = safe_div(slip, safe_norm(slip)[:, None])
    u_ray = jnp.stack([-mu * d[:, 0], -mu * d[:, 1], jnp.ones((F,), dt)], axis=1)  # (F, 3)
    ray_B = jnp.zeros((F, 3, 3), dt).at[:, :, 2].set(u_ray)
    B = jnp.where(slipping[:, None, None], ray_B, jnp.eye(3, dtype=dt)[None])  # (F, 3, 3)
    Gy = jnp.einsum("rfk,fkl->rfl", Gs.reshape(6, F, 3), B).reshape(6, n)
    Jy = jnp.einsum("fkl,fkq->flq", B, Jc.reshape(F, 3, -1)).reshape(n, -1)
    z_axis = jnp.asarray([0, 0, 1], dt)
    reg = (1 + jnp.where(slipping[:, None], (mu * mu) * z_axis, jnp.zeros((F, 3), dt))).reshape(n)
    return slipping, B, Gy, Jy, reg


def _affine_set(Gy: jax.Array, ws: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The affine set ``{Gy x = ws} = {x_p + N t}``: ``(GGinv (6, 6), x_p (n,), N (n, n - 6))``,
    ``x_p`` the least-norm solution, ``N`` an orthonormal basis of the null space of ``Gy``,
    each refined by one step (docs/friction.md, "Setup")."""
    n = Gy.shape[1]
    eye = jnp.eye(n, dtype=Gy.dtype)
    GGinv = spd_inverse(Gy @ Gy.T)
    Gp = Gy.T @ GGinv  # (n, 6) pseudo-inverse
    x_p = Gp @ ws
    N = null_basis(eye - Gp @ Gy, n - 6)
    x_p = x_p + Gp @ (ws - Gy @ x_p)
    N = N - Gp @ (Gy @ N)
    return GGinv, x_p, N


def setup(G, w, Jc, tau0, W, sliding, slip, s: SolverSettings) -> ForceProblem:
    """One instance's :class:`ForceProblem` from the solver's arguments (G (6, n), w (6,),
    Jc (n, nq), tau0 (nq,), W (nq,), sliding (F,) bool, slip (F, 2); eqs. 6, 7, 10, 11, 20):
    cast to one dtype, rows scaled, slipping contacts reparametrised, the cost
    ``0.5 y^T H y + g^T y`` and the affine set built."""
    dt = jnp.result_type(G, w, Jc, tau0, W, slip)
    G, w, Jc, tau0, W, slip = (jnp.asarray(a, dt) for a in (G, w, Jc, tau0, W, slip))
    n = G.shape[1]
    F = n // 3
    eps, rho_rel, alpha, mu, f_min, f_max, res_tol, step_tol, slip_tol, fmargin = (
        jnp.asarray(a, dt)
        for a in (
            s.eps, s.rho, s.alpha, s.mu, s.f_min, s.f_max, s.res_tol, s.step_tol, s.slip_tol,
            s.friction_margin,
        )
    )  # fmt: skip
    mu_cone = mu * (1 - fmargin)  # rolling and non-slipping contacts
    sliding = jnp.asarray(sliding, bool)
    Gs, ws = _row_scaled(G, w)
    slipping, B, Gy, Jy, reg = _slip_variables(Gs, Jc, sliding, slip, mu, slip_tol)
    JW = Jy * W[None, :]
    H = JW @ Jy.T + jnp.diag(eps * reg)
    g = JW @ tau0
    rho0 = rho_rel * jnp.trace(H) / n
    rho0 = jnp.where(rho0 > 0, rho0, jnp.ones_like(rho0))
    GGinv, x_p, N = _affine_set(Gy, ws)
    Hn = N.T @ H @ N
    a = N.T @ (g + H @ x_p)
    # in y a slipping contact's set is the truncated cone with mu = 0: one projection for all
    mu_y = jnp.where(slipping, jnp.zeros_like(mu), mu_cone)
    w_scale = safe_norm(ws) + F * f_min
    return ForceProblem(
        G=G, w=w, Jc=Jc, tau0=tau0, W=W, slip=slip, Gs=Gs, ws=ws, B=B, Gy=Gy, GGinv=GGinv,
        x_p=x_p, N=N, Hn=Hn, a=a, mu_y=mu_y, mu_cone=mu_cone, eps=eps, rho_rel=rho_rel,
        alpha=alpha, f_min=f_min, f_max=f_max, res_tol=res_tol, step_tol=step_tol,
        w_scale=w_scale, rho0=rho0,
    )  # fmt: skip


def answer(p: ForceProblem, end: LoopEnd, active: jax.Array, inner: int) -> ForceSolution:
    """One instance's :class:`ForceSolution` from its loop's end: the torques ``tau0 + Jc^T f``
    (eq. 11), cost (eq. 20), margins and the verdict (``feasible`` ``False`` on any non-finite
    input or output; ``inner`` the static steps per block)."""
    f = end.f
    tau = p.tau0 + p.Jc.T @ f
    cost = jnp.dot(tau, p.W * tau)
    f3 = f.reshape(-1, 3)
    margin = p.mu_cone * f3[:, 2] - safe_norm(f3[:, :2])
    inputs = (
        p.G, p.w, p.Jc, p.tau0, p.W, p.slip, p.eps, p.rho_rel, p.alpha, p.mu_cone, p.f_min,
        p.f_max, p.res_tol, p.step_tol,
    )  # fmt: skip
    finite_in = jnp.stack([jnp.all(jnp.isfinite(a)) for a in inputs]).all()
    finite_out = jnp.all(jnp.isfinite(f)) & jnp.all(jnp.isfinite(tau)) & jnp.isfinite(end.u).all()
    feasible = finite_in & finite_out & end.met & end.settled & active & ~end.infeasible
    return ForceSolution(
        f=f, tau=tau, cost=cost, residual=end.residual, margin=margin, feasible=feasible,
        converged=end.settled & finite_out, iterations=end.blocks * inner,
        certified_infeasible=end.infeasible & finite_in & finite_out,
    )  # fmt: skip
