"""The force solve of a whole batch, batch-minor (issue 24): :func:`solve_forces_batch`.

:func:`jaxmanip.kernels.friction.solve_forces` is written for one instance and vmapped by its callers;
XLA:CPU then runs the ADMM loop on ``(B, 9)`` vectors and ``(B, 9, 9)`` matrices, element by
element in effect, so a batch cost about as much per instance as a single solve. Here the setup
is still :func:`jaxmanip.kernels.friction._setup` under vmap (once per call, not in the loop), and the
loop runs on the batch-minor layout (:mod:`jaxmanip.kernels.batch_minor`): the iterates are ``(n, B)``,
the x-step map ``(n, n, B)``, and one ADMM step is a handful of fused loops over the B lanes.

Lane by lane the algorithm is :func:`jaxmanip.kernels.friction.solve_forces`' (the same blocks, x-step
maps, projections, checks, penalty rule and stopping rule, the same answer by
:func:`jaxmanip.kernels.friction._answer`); only the order of the sums inside the small products may
differ, so iterates agree to rounding (tests/test_friction_batch.py).

Lanes leave the loop's work once decided (with the early exit): the lanes still pending are
gathered into a group (of 8, B / 16, B / 4 or B lanes, the smallest that holds them all), run at
most :data:`VISIT_BLOCKS` blocks from where they stopped, and are scattered back, visit after
visit; a lane is never solved again from the start, and inactive lanes never run. Without the
early exit every lane runs every block, as the vmapped solver does.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from . import batch_minor as bm
from .friction import ForceSolution, SolverSettings, _AdmmState, _answer, _Problem, _setup
from .linalg import safe_div

__all__ = ["VISIT_BLOCKS", "cone_scale", "group_sizes", "solve_forces_batch"]

VISIT_BLOCKS = 4  # blocks a gathered lane runs per visit (the median solve needs 3)
# up to this many lanes, all run in lockstep until the last is decided: at one edge's 36 lanes
# per chunk the kernels' count, not their width, is the cost, and visits add kernels
LOCKSTEP_LANES = 64


class _Minor(NamedTuple):
    """What the loop reads of :class:`jaxmanip.kernels.friction._Problem`, batch-minor (B lanes, n = 3F,
    k = n - 6): Gs, Gy (6, n, B); ws (6, B); GGinv (6, 6, B); Bf (F, 3, 3, B) the slip
    reparametrisation; x_p (n, B); N (n, k, B); Hn (k, k, B); a (k, B); mu_y (F, B) and
    inv_1pmu2 = 1 / (1 + mu_y^2) (F, B); alpha, f_min, f_max, res_tol, step_tol, w_scale, rho0
    (B,)."""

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


def _to_minor(p: _Problem) -> _Minor:
    """The loop's fields of a batch-major problem (leading axis B), batch axis moved last."""
    get = {"Bf": p.B, "inv_1pmu2": 1 / (1 + p.mu_y * p.mu_y)}
    return _Minor(*(bm.minor(get[k] if k in get else getattr(p, k)) for k in _Minor._fields))


def cone_scale(x, y, z, mu, inv_1pmu2, f_min, f_max) -> tuple[jax.Array, jax.Array]:
    """``(k, z')`` with the projection of ``v = (x, y, z)`` onto the truncated cone
    ``{|v_t| <= mu v_z, f_min <= v_z <= f_max}`` equal to ``(k x, k y, z')``; every argument
    elementwise (any common shape), ``inv_1pmu2 = 1 / (1 + mu^2)``, ``mu >= 0``.

    :func:`jaxmanip.kernels.friction.contact_set_projection`'s closed form (cone, then the planes), with
    two costly operations, ``|v_t|`` by a square root and ``1 / |v_t| = |v_t| / |v_t|^2`` by one
    division, in place of its square root and three divisions: XLA:CPU makes each costly value
    with several users a kernel of its own. Not ``lax.rsqrt`` (nor ``1 / sqrt``, which XLA
    rewrites to it): in float64 XLA:CPU evaluates rsqrt element by element, ~4 ns each against
    ~1 ns for a vectorised sqrt and division (the whole solve 1.2-1.3x slower with it, issue 24).
    Equal to it up to rounding; 0-safe at ``v_t = 0`` (``k`` finite, the tangential part 0), NaN
    stays NaN."""
    s2 = x * x + y * y
    pos = s2 > 0
    t = jnp.sqrt(s2)  # |v_t|
    it = jnp.where(pos, t / jnp.where(pos, s2, jnp.ones_like(s2)), jnp.zeros_like(s2))
    one, zero = jnp.ones_like(t), jnp.zeros_like(t)
    inside = (t <= mu * z) & (z >= 0)  # z >= 0 matters only for mu = 0 (the ray)
    polar = mu * t <= -z
    a = (mu * t + z) * inv_1pmu2
    k = jnp.where(inside, one, jnp.where(polar, zero, mu * a * it))
    zp = jnp.where(inside, z, jnp.where(polar, zero, a))
    below = zp < f_min
    on_plane = below | (zp > f_max)
    z_plane = jnp.where(below, f_min, f_max)
    r = mu * z_plane
    k_plane = jnp.where(t > r, r * it, one)
    return jnp.where(on_plane, k_plane, k), jnp.where(on_plane, z_plane, zp)


def _project(p: _Minor, y: jax.Array) -> jax.Array:
    """``P_C(y)`` per lane, (n, B) -> (n, B): each contact's truncated cone (``mu_y``)."""
    n = y.shape[0]
    y3 = y.reshape(n // 3, 3, -1)
    k, z = cone_scale(y3[:, 0], y3[:, 1], y3[:, 2], p.mu_y, p.inv_1pmu2, p.f_min, p.f_max)
    # (k y_t, z) by masks, as friction._assemble
    t_mask = jnp.asarray([1, 1, 0], y.dtype)[None, :, None]
    z_mask = jnp.asarray([0, 0, 1], y.dtype)[None, :, None]
    return (y3 * (k[:, None] * t_mask) + z[:, None] * z_mask).reshape(n, -1)


def _x_step_map(p: _Minor, rho: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(M (n, n, B), c (n, B))``, :func:`jaxmanip.kernels.friction._x_step_map` per lane."""
    k = p.Hn.shape[0]
    eye = jnp.eye(k, dtype=p.Hn.dtype)[:, :, None]
    NR = bm.matmul(p.N, bm.spd_inverse(p.Hn + rho * eye))
    return rho * bm.matmul(NR, bm.transpose(p.N)), p.x_p - bm.matvec(NR, p.a)


def _admm_step(p: _Minor, M, c, z, u):
    """One ADMM step per lane: ``(z, u, x, xr)`` after it, each (n, B)."""
    x = bm.matvec(M, z - u) + c
    xr = p.alpha * x + (1 - p.alpha) * z
    y = xr + u
    z_new = _project(p, y)
    return z_new, y - z_new, x, xr


def _forces(p: _Minor, z: jax.Array) -> jax.Array:
    """``f = B z`` per lane, (n, B) -> (n, B)."""
    n = z.shape[0]
    z3 = z.reshape(n // 3, 3, -1)
    f = p.Bf[:, :, 0] * z3[:, None, 0]
    for j in (1, 2):
        f = f + p.Bf[:, :, j] * z3[:, None, j]
    return f.reshape(n, -1)


def _met_settled(p: _Minor, z, dz, du):
    """The two tolerances at ``z`` per lane (:func:`jaxmanip.kernels.friction._check`): (met, settled)."""
    F = z.shape[0] // 3
    f = _forces(p, z)
    residual = bm.norm(bm.matvec(p.Gs, f) - p.ws)
    met = residual <= p.res_tol * p.w_scale
    settled = dz + du <= p.step_tol * (bm.norm(f) + F * p.f_min)
    return met, settled


def _certified_infeasible(p: _Minor, z: jax.Array) -> jax.Array:
    """(B,) bool, :func:`jaxmanip.kernels.friction._certified_infeasible` per lane."""
    lam = bm.matvec(p.GGinv, p.ws - bm.matvec(p.Gy, z))
    d = bm.matvec(bm.transpose(p.Gy), lam)
    d3 = d.reshape(d.shape[0] // 3, 3, -1)
    a = d3[:, 2] + p.mu_y * bm.norm(d3[:, :2].swapaxes(0, 1))
    support = jnp.sum(jnp.maximum(p.f_min * a, p.f_max * a), axis=0)
    bound = bm.dot(lam, p.ws) - p.res_tol * p.w_scale * bm.norm(lam)
    return support < bound


def _rebalanced_penalty(p: _Minor, rho, x, z, dz, u) -> jax.Array:
    """(B,), :func:`jaxmanip.kernels.friction._rebalanced_penalty` per lane."""
    prim = safe_div(bm.norm(x - z), jnp.maximum(bm.norm(x), bm.norm(z)))
    dual = safe_div(dz, bm.norm(u))
    ratio = jnp.sqrt(safe_div(prim, dual))
    ratio = jnp.where(jnp.isfinite(ratio) & (ratio > 0), ratio, jnp.ones_like(ratio))
    return jnp.clip(rho * ratio, p.rho0 * 1e-3, p.rho0 * 1e3)


def _block(p: _Minor, inner: int, st: _AdmmState) -> _AdmmState:
    """``inner`` ADMM steps at each lane's penalty, the block end's checks and the next
    penalty (:func:`jaxmanip.kernels.friction._admm_block` per lane; ``st`` batch-minor: k, rho, dz,
    du, done, infeasible (B,), z, u (n, B))."""
    M, c = _x_step_map(p, st.rho)

    def step(_, carry):
        z, u = carry[:2]
        z_new, u_new, x, _ = _admm_step(p, M, c, z, u)
        return z_new, u_new, z, x

    # every step in the loop, the last one's input z and its x carried out: the block end then
    # reads z from memory. With the last step outside the loop XLA:CPU fused its projection into
    # each of the block end's reductions (~7 of them), recomputed in each (issue 24).
    z, u, z_prev, x = lax.fori_loop(0, inner, step, (st.z, st.u, st.z, jnp.zeros_like(st.z)))
    xr = p.alpha * x + (1 - p.alpha) * z_prev  # as _admm_step's
    dz, du = bm.norm(z - z_prev), bm.norm(xr - z)
    met, settled = _met_settled(p, z, dz, du)
    infeasible = _certified_infeasible(p, z)
    rho_new = _rebalanced_penalty(p, st.rho, x, z, dz, u)
    u = u * (st.rho / rho_new)
    done = (met & settled) | infeasible | ~jnp.all(jnp.isfinite(z), axis=0)
    return _AdmmState(st.k + 1, z, u, rho_new, dz, du, done, infeasible)


def _run_blocks(p: _Minor, inner: int, early: bool, st: _AdmmState, limit) -> _AdmmState:
    """Blocks until every lane is decided (``early``) or has run ``limit`` blocks in all
    (an int, or (B,) per lane); a lane that stops keeps its state (as a vmapped while loop
    keeps it)."""

    def running(st):
        return (st.k < limit) & ~st.done if early else st.k < limit

    def body(st):
        go = running(st)
        new = _block(p, inner, st)
        return _AdmmState(*(jnp.where(go, b, a) for a, b in zip(st, new, strict=True)))

    return lax.while_loop(lambda st: jnp.any(running(st)), body, st)


def _gather(tree, idx):
    """Lanes ``idx`` of a batch-minor pytree (the trailing axis)."""
    return jax.tree.map(lambda a: a[..., idx], tree)


def group_sizes(B: int) -> tuple[int, ...]:
    """The static sizes of the groups of pending lanes a batch of B lanes is solved in,
    smallest first: 8, B / 16, B / 4 and B (those at least 8), or B alone when B <= 8. A
    visit takes the smallest group that holds every pending lane: the first visit all B lanes
    (most lanes are pending then; one visit costs the fewest kernels), later ones fewer."""
    if B <= 8:
        return (B,)
    return tuple(sorted({c for c in (8, B // 16, B // 4, B) if c >= 8}))


def _visits(p: _Minor, inner: int, outer: int, st: _AdmmState) -> _AdmmState:
    """The early-exit solve of every lane in visits: each visit gathers up to one group of the
    lanes still pending (not decided, blocks left; :func:`group_sizes`), runs at most
    :data:`VISIT_BLOCKS` blocks on them from their own state, and scatters them back; decided
    and inactive lanes never run again. Lane by lane the blocks of an uninterrupted solve."""
    B = st.k.shape[0]
    sizes = group_sizes(B)

    def pending(st):
        return ~st.done & (st.k < outer)

    def visit(cap):
        def run(st):
            todo_all = pending(st)
            idx = jnp.argsort(~todo_all, stable=True)[:cap]  # pending lanes first
            todo = todo_all[idx]
            part = _gather(st, idx)
            part = part._replace(done=part.done | ~todo)
            limit = jnp.minimum(part.k + VISIT_BLOCKS, outer)
            part = _run_blocks(_gather(p, idx), inner, True, part, limit)
            return _AdmmState(
                *(
                    a.at[..., idx].set(jnp.where(todo, b, a[..., idx]))
                    for a, b in zip(st, part, strict=True)
                )
            )

        return run

    def step(st):
        count = jnp.sum(pending(st))
        which = jnp.sum(count > jnp.asarray(sizes[:-1], count.dtype)) if len(sizes) > 1 else 0
        return lax.switch(which, [visit(c) for c in sizes], st)

    return lax.while_loop(lambda st: jnp.any(pending(st)), step, st)


@jax.jit
def solve_forces_batch(
    G: jax.Array,
    w: jax.Array,
    Jc: jax.Array,
    tau0: jax.Array,
    W: jax.Array,
    sliding: jax.Array,
    slip: jax.Array,
    settings: SolverSettings,
    active: jax.Array,
) -> ForceSolution:
    """:func:`jaxmanip.kernels.friction.solve_forces` over a leading batch axis B (every array
    argument (B, ...) as ``solve_forces``' shapes, active (B,) bool) -> :class:`ForceSolution`
    (B, ...); lane by lane ``vmap(solve_forces)``'s answer up to the rounding of small sums.

    The setup and the answer per lane as ``solve_forces``' (vmapped, once per call); the ADMM
    loop batch-minor (module docstring). With ``settings.early_exit`` the lanes are solved in
    visits of gathered pending lanes (:func:`_visits`), so decided and inactive lanes leave the
    loop's work; without it every lane runs every block. Jitted at its own boundary.
    """
    s = settings
    inner = s.inner_iterations
    active = jnp.asarray(active, bool)
    p_major = jax.vmap(_setup, in_axes=(0,) * 7 + (None,))(G, w, Jc, tau0, W, sliding, slip, s)
    p = _to_minor(p_major)
    n, B = p.x_p.shape
    dt = p.x_p.dtype
    zero = jnp.zeros((B,), dt)
    st = _AdmmState(
        jnp.zeros((B,), jnp.int32), _project(p, jnp.zeros((n, B), dt)), jnp.zeros((n, B), dt),
        p.rho0, zero, zero, ~active, jnp.zeros((B,), bool),
    )  # fmt: skip
    if s.early_exit and B > LOCKSTEP_LANES:
        st = _visits(p, inner, s.outer_iterations, st)
    else:
        st = _run_blocks(p, inner, s.early_exit, st, s.outer_iterations)
    st_major = _AdmmState(*(bm.major(a) for a in st))
    return jax.vmap(_answer, in_axes=(0, 0, 0, None))(p_major, st_major, active, inner)
