"""The force solve of a batch (eqs. 6, 7, 10, 11, 20): :func:`solve_forces_batch`, the one
program of the solver; :func:`jaxmanip.kernels.friction.solve_forces` runs it on a batch of one.

The setup and the answer per lane (:mod:`jaxmanip.kernels.friction_problem`, vmapped, once per
call), the ADMM blocks between them batch-minor (:mod:`jaxmanip.kernels.friction_admm`). With
the early exit, batches of more than :data:`LOCKSTEP_LANES` lanes are solved in visits: the lanes
still pending are gathered into a group (of 8, B / 16, B / 4 or B lanes, the smallest that holds
them all), run at most :data:`VISIT_BLOCKS` blocks from where they stopped, and are scattered
back; a decided or inactive lane never runs again. Smaller batches run in lockstep until the
last lane is decided, a decided lane keeping its state (docs/friction.md, "Batch-minor loop").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from . import batch_minor as bm
from .friction_admm import AdmmState, MinorProblem, admm_block, block_check, project, to_minor
from .friction_problem import ForceSolution, LoopEnd, SolverSettings, answer, setup

__all__ = ["LOCKSTEP_LANES", "VISIT_BLOCKS", "group_sizes", "solve_forces_batch"]

VISIT_BLOCKS = 4  # blocks a gathered lane runs per visit (the median solve needs 3)
# up to this many lanes, all run in lockstep until the last is decided: at one edge's 36 lanes
# per chunk the kernels' count, not their width, is the cost, and visits add kernels
LOCKSTEP_LANES = 64


def _run_blocks(p: MinorProblem, inner: int, early: bool, st: AdmmState, limit) -> AdmmState:
    """Blocks until every lane is decided (``early``) or has run ``limit`` blocks in all
    (an int, or (B,) per lane); a lane that stops keeps its state."""

    def running(st):
        return (st.k < limit) & ~st.done if early else st.k < limit

    def body(st):
        go = running(st)
        new = admm_block(p, inner, st)
        return AdmmState(*(jnp.where(go, b, a) for a, b in zip(st, new, strict=True)))

    return lax.while_loop(lambda st: jnp.any(running(st)), body, st)


def _gather(tree, idx):
    """Lanes ``idx`` of a batch-minor pytree (the trailing axis)."""
    return jax.tree.map(lambda a: a[..., idx], tree)


def group_sizes(B: int) -> tuple[int, ...]:
    """The static sizes of the groups of pending lanes a batch of B lanes is solved in,
    smallest first: 8, B / 16, B / 4 and B (those at least 8), or B alone when B <= 8. A
    visit takes the smallest group that holds every pending lane."""
    if B <= 8:
        return (B,)
    return tuple(sorted({c for c in (8, B // 16, B // 4, B) if c >= 8}))


def _visits(p: MinorProblem, inner: int, outer: int, st: AdmmState) -> AdmmState:
    """The early-exit solve of every lane in visits (module docstring): each gathers up to one
    group of the lanes still pending (:func:`group_sizes`), runs at most :data:`VISIT_BLOCKS`
    blocks on them from their own state, and scatters them back. Lane by lane the blocks of
    an uninterrupted solve."""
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
            return AdmmState(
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
    """Least-torque contact forces of B instants and modes (eqs. 6, 7, 10, 11, 20; the problem
    of :mod:`jaxmanip.kernels.friction`), each lane its own instance.

    Shapes, F contacts, n = 3F, nq joints: G (B, 6, n), w (B, 6), Jc (B, n, nq), tau0 (B, nq),
    W (B, nq), sliding (B, F) bool, slip (B, F, 2), active (B,) bool (an inactive lane runs no
    step, verdict ``False``); returns a :class:`ForceSolution` with a leading axis B.
    Jitted at its own boundary (``settings``' iteration counts and ``early_exit`` static)."""
    s = settings
    inner = s.inner_iterations
    active = jnp.asarray(active, bool)
    p_major = jax.vmap(setup, in_axes=(0,) * 7 + (None,))(G, w, Jc, tau0, W, sliding, slip, s)
    p = to_minor(p_major)
    n, B = p.x_p.shape
    dt = p.x_p.dtype
    zero = jnp.zeros((B,), dt)
    st = AdmmState(
        jnp.zeros((B,), jnp.int32), project(p, jnp.zeros((n, B), dt)), jnp.zeros((n, B), dt),
        p.rho0, zero, zero, ~active, jnp.zeros((B,), bool),
    )  # fmt: skip
    if s.early_exit and B > LOCKSTEP_LANES:
        st = _visits(p, inner, s.outer_iterations, st)
    else:
        st = _run_blocks(p, inner, s.early_exit, st, s.outer_iterations)
    chk = block_check(p, st.z, st.dz, st.du)
    end = LoopEnd(chk.f, chk.residual, chk.met, chk.settled, st.u, st.k, st.infeasible)
    end = LoopEnd(*(bm.major(a) for a in end))
    return jax.vmap(answer, in_axes=(0, 0, 0, None))(p_major, end, active, inner)
