"""REACHABLE and OPTIMAL_CM: the batched local planner (paper Fig. 5, section III.B).

For an edge X_A -> X_B (object poses) and the hand state q_A at X_A, the object follows eqs.
(13)-(16); for every admissible contact mode at once the joint trajectory is integrated from
q_A (eq. 5, explicit midpoint) and every step is checked: rank conditions (8)-(9), the contact
inside the plate, joint limits, contact kept, clearance, the force distribution (eqs. 6, 7,
10, 11), torque limits. A mode reaches X_B only if every step passes; OPTIMAL_CM picks the
feasible mode of least cost J (eq. 20).

The axes, in one place (:func:`reachable`): every (edge, mode) pair (times the slip targets)
is one instance of a flat batch B; the T steps of all instances advance together chunk by
chunk (C steps: integrate, then check) until every instance has met a failing step; from 17
instances on a chunk runs only the live ones (:func:`grouped_chunk`). docs/local_planner.md,
"Chunks". One instant of one mode is :mod:`jaxmanip.planning.instant`'s, whose names this
module re-exports; the loop's pytrees are :mod:`jaxmanip.planning.chunk_state`'s.

Jitted at the boundary: :func:`reachable`. Pure functions of pytrees for jitted callers:
:func:`integrate_and_check` and the stages of one chunk (:func:`chunk_step` =
:func:`chunk_verdicts` (:func:`integrate_chunk`, :func:`chunk_window`,
:func:`batch_geometric_checks`, :func:`batch_force_problems` and the solves,
:func:`batch_step_verdicts`) then :func:`advance`; or :func:`grouped_chunk`). Host-side:
:func:`reason_name`, :func:`make_edges`, :func:`slip_choices`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..kernels import friction_batch
from ..kernels._pytree import pytree_dataclass
from ..kernels._pytree import replace as _replace
from ..kernels.contact import SLIDING
from ..kernels.geometry import edge_rotation, edge_times, edge_trajectory
from ..kernels.hand import HandModel
from .chunk_state import (
    ChunkLoopState,
    ChunkTrace,
    ChunkWindow,
    InstanceResult,
    Instances,
    IntegratedChunk,
    SampleBuffers,
    StepBatch,
)

# the one-instant kernels and types live in jaxmanip.planning.instant; this module's API too
from .instant import REASON_NAMES as REASON_NAMES
from .instant import Edge as Edge
from .instant import ForceProblem as ForceProblem
from .instant import GeometricChecks as GeometricChecks
from .instant import Instant as Instant
from .instant import LocalPlannerParams as LocalPlannerParams
from .instant import Reason as Reason
from .instant import StepVerdict as StepVerdict
from .instant import check_instant as check_instant
from .instant import force_problem as force_problem
from .instant import geometric_checks as geometric_checks
from .instant import joint_velocity as joint_velocity
from .instant import sample_accelerations as sample_accelerations
from .instant import step_verdict as step_verdict
from .instant import velocity_field as velocity_field
from .instant import velocity_field_batch as velocity_field_batch


@pytree_dataclass
class ReachResult:
    """REACHABLE's answer for a batch of E edges, N modes, T steps, F fingers, J joints.

    Per mode:  feasible (E, N) bool; first_fail (E, N) int (T when none); reason (E, N) int
               (:class:`Reason` at first_fail); cost (E, N) (J of eq. 20, inf when infeasible)
    Overall:   reachable (E,) bool; best (E,) int mode index (OPTIMAL_CM; 0 when unreachable)
    Chosen mode's trajectories (of mode ``best``), T samples including both ends:
               t (E, T); q, qd, tau (E, T, J); force (E, T, F, 3) finger-on-object forces in {U};
               contact_point, contact_normal (E, T, F, 3) (normal into the object);
               object_pos (E, T, 3); object_rot (E, T, 3, 3); q_B (E, J) = q[:, -1]
    """

    feasible: jnp.ndarray
    first_fail: jnp.ndarray
    reason: jnp.ndarray
    cost: jnp.ndarray
    reachable: jnp.ndarray
    best: jnp.ndarray
    t: jnp.ndarray
    q: jnp.ndarray
    qd: jnp.ndarray
    tau: jnp.ndarray
    force: jnp.ndarray
    contact_point: jnp.ndarray
    contact_normal: jnp.ndarray
    object_pos: jnp.ndarray
    object_rot: jnp.ndarray
    q_B: jnp.ndarray


# ReachResult's fields holding the chosen mode's trajectories (T samples per edge): what a path
# keeps of each edge (jaxmanip.planning.path reads these, tests/test_path.py holds them equal)
EDGE_KEYS = (
    "t",
    "q",
    "qd",
    "tau",
    "force",
    "contact_point",
    "contact_normal",
    "object_pos",
    "object_rot",
)


# ----------------------------------------------------------------------------- the batch


LAG = 2  # samples the checks of a chunk run behind its integration (qdd needs qd[s + 2])


def _chunks(params):
    """(C, K, Tp): samples per chunk, chunks, padded length (K C >= T + LAG: the checks run
    LAG samples behind the integration, so the last sample T - 1 is checked in chunk K - 1)."""
    T, C = params.steps, params.chunk
    K = -(-(T + LAG) // C)
    return C, K, K * C


def slip_choices(params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (mode, slip target) choices of one edge, host-side and static: a mode with a
    sliding finger once per target of ``params.slip_targets`` (K), an all-rolling mode once.
    Returns ``(mode_of (P,), target_of (P,), of_mode (N, K))``: each choice's mode and target
    index, and each mode's choices (padded with its first)."""
    K = params.slip_targets.shape[0]
    mode_of: list[int] = []
    target_of: list[int] = []
    of_mode: list[list[int]] = []
    for m, mode in enumerate(params.modes):
        n = K if any(int(x) == SLIDING for x in mode) else 1
        first = len(mode_of)
        mode_of += [m] * n
        target_of += list(range(n))
        of_mode.append([first + k for k in range(n)] + [first] * (K - n))
    return np.array(mode_of), np.array(target_of), np.array(of_mode)


def _choices(params, edges: Edge):
    """Flatten (E edges) x (P choices, :func:`slip_choices`) into B = E P instances:
    (edge (B,), mode (B, F), target (B, F, 2)); with one slip target, P = N: (edge, mode)
    pairs in mode order."""
    mode_of, target_of, _ = slip_choices(params)
    P, E = len(mode_of), edges.q_A.shape[0]
    modes = jnp.asarray(np.array(params.modes, dtype=np.int32)[mode_of])
    rep = lambda a: jnp.repeat(a, P, axis=0)  # noqa: E731
    target = jnp.tile(params.slip_targets[target_of], (E, 1, 1))
    return jax.tree.map(rep, edges), jnp.tile(modes, (E, 1)), target


def _best_choice(params, per: InstanceResult, E: int) -> InstanceResult:
    """Per mode, its best (mode, slip target) choice of ``per`` (leading axis E P): the
    cheapest feasible, else the one that failed last (the first of those). Leading axis E N."""
    _, _, of_mode = slip_choices(params)
    per = jax.tree.map(lambda a: a.reshape(E, -1, *a.shape[1:]), per)  # (E, P, ...)
    idx = jnp.asarray(of_mode)  # (N, K)
    cost, ff = per.cost[:, idx], per.first_fail[:, idx]  # (E, N, K)
    late = jnp.argmax(ff, axis=-1)
    k = jnp.where(jnp.any(per.feasible[:, idx], axis=-1), jnp.argmin(cost, axis=-1), late)
    sel = idx[jnp.arange(idx.shape[0])[None, :], k]  # (E, N) choice index
    pick = jax.vmap(lambda a, s: a[s])  # per edge: (P, ...) at (N,)
    out = jax.tree.map(lambda a: pick(a, sel), per)
    return jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:]), out)


def instances(params: LocalPlannerParams, edge: Edge, mode, target=None) -> Instances:
    """The :class:`Instances` of edge :class:`Edge` (B,), mode (B, F) and slip target
    (B, F, 2) or None."""
    denom = jnp.asarray(params.steps - 1, edge.q_A.dtype)
    h = edge.dT * (1 / denom)  # = t[1] - t[0]
    xi = edge_rotation(edge.R_A, edge.R_B)
    return Instances(edge=edge, mode=mode, denom=denom, h=h, xi=xi, target=target)


def initial_state(model: HandModel, params: LocalPlannerParams, b: Instances) -> ChunkLoopState:
    """The loop's state before chunk 0: every instance alive at q_A, the buffers zero."""
    e, B, J_n, F = b.edge, *b.edge.q_A.shape, len(params.modes[0])
    Tp, dt = _chunks(params)[2], e.q_A.dtype
    e0 = jax.tree.map(lambda a: a[0], e)
    inst = jax.eval_shape(
        lambda *a: velocity_field(model, params, *a)[1], e0, b.mode[0], e.q_A[0], e.dT[0]
    )
    zeros = lambda *s: jnp.zeros((B, *s), dt)  # noqa: E731
    per_sample = dict(q=(J_n,), qd=(J_n,), tau=(J_n,), L=(), force=(F, 3))
    per_sample.update(contact_point=(F, 3), contact_normal=(F, 3))
    return ChunkLoopState(
        k=jnp.int32(0),
        alive=jnp.ones(B, bool),
        first_fail=jnp.full(B, params.steps, jnp.int32),
        reason=jnp.zeros(B, jnp.int32),
        q=e.q_A,
        q_prev=jnp.repeat(e.q_A[:, None], LAG, axis=1),
        qd_prev=zeros(LAG + 4, J_n),
        inst_prev=jax.tree.map(lambda a: jnp.zeros((B, LAG, *a.shape), a.dtype), inst),
        buf=SampleBuffers(**{k: zeros(Tp, *s) for k, s in per_sample.items()}),
    )


def integrate_chunk(model, params: LocalPlannerParams, b: Instances, q, i0) -> IntegratedChunk:
    """Explicit midpoint steps ``q + h v(q + h/2 v(q, t), t + h/2)`` (:func:`velocity_field`)
    from sample i0 () int32 at q (B, J) to i0 + C, a scan over the C samples, keeping qd =
    v(q, t) and the kinematics at every sample."""
    e, h, dt = b.edge, b.h, b.edge.q_A.dtype

    def vel(e, m, q, t, xi):  # target None: the plate centres, the program of one target
        return velocity_field_batch(model, params, e, m, q, t, xi, b.target)

    def step(q, i):
        t = e.dT * (i.astype(dt) / b.denom)  # (B,): edge_times' t[i]
        k1, inst = vel(e, b.mode, q, t, b.xi)
        k2, _ = vel(e, b.mode, q + 0.5 * h[:, None] * k1, t + 0.5 * h, b.xi)
        return q + h[:, None] * k2, (q, k1, inst)

    q_end, out = jax.lax.scan(step, q, i0 + jnp.arange(params.chunk, dtype=jnp.int32))
    qs, qds, insts = jax.tree.map(lambda a: jnp.swapaxes(a, 0, 1), out)  # (C, B) -> (B, C)
    return IntegratedChunk(i0=i0, q=qs, qd=qds, inst=insts, q_end=q_end)


def chunk_window(params: LocalPlannerParams, s: ChunkLoopState, c: IntegratedChunk, b):
    """The :class:`ChunkWindow` after chunk c: the LAG samples before it (kept in s), then its
    first C - LAG; qdd by :func:`sample_accelerations` from qd at samples i0 - LAG - 4 ..
    i0 + C + 1 (the last two rows never read); b: :class:`Instances`."""
    T, C = params.steps, params.chunk
    cat = lambda x, y: jnp.concatenate([x, y[:, : C - LAG]], axis=1)  # noqa: E731
    q = cat(s.q_prev, c.q)
    inst = jax.tree.map(cat, s.inst_prev, c.inst)
    qd_w = jnp.concatenate([s.qd_prev, c.qd, jnp.zeros_like(c.qd[:, :2])], axis=1)
    idx = c.i0 - LAG + jnp.arange(C, dtype=jnp.int32)
    qdd = jax.vmap(sample_accelerations, in_axes=(0, 0, None, None))(qd_w, b.h, idx, T)
    qd = qd_w[:, 4 : C + 4]
    valid = (idx >= 0) & (idx < T)
    mode = jnp.repeat(b.mode, C, axis=0)
    flat = jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:]), (q, qd, qdd, inst))  # (L, ...)
    return ChunkWindow(idx, valid, q, qd, StepBatch(mode, *flat))


def batch_geometric_checks(model, params: LocalPlannerParams, x: StepBatch, read):
    """:func:`geometric_checks` of L steps -> :class:`GeometricChecks` (L,), the plates'
    clearance checked only for the lanes read (L,) bool."""
    return geometric_checks(model, params, x.mode, x.q, x.inst, live=read)


def solves_needed(alive, w: ChunkWindow, geo: GeometricChecks):
    """(B, C) bool, the force solves a chunk needs: the edge's samples (not those before it or
    past its end) of live instances (alive (B,)) up to the first that fails a geometric check
    (geo (L,); later samples cannot be the first failure)."""
    geo_ok = geo.passed().reshape(-1, w.idx.shape[0]) | ~w.valid[None]
    return alive[:, None] & w.valid[None] & (jnp.cumsum(~geo_ok, axis=1) == 0)


def batch_force_problems(model, params, x: StepBatch, needed, geo):
    """:func:`force_problem` of L steps: (:class:`ForceProblem` (L, ...), active (L,) bool)."""
    f = functools.partial(force_problem, model, params)
    return jax.vmap(f)(x.mode, x.q, x.qd, x.qdd, x.inst, needed, geo)


def batch_step_verdicts(model, params, x: StepBatch, geo, sol) -> StepVerdict:
    """:func:`step_verdict` of L steps, sol a :class:`jaxmanip.kernels.friction.ForceSolution`
    (L,)."""
    f = functools.partial(step_verdict, model, params)
    return jax.vmap(f)(x.q, x.qd, x.qdd, x.inst, geo, sol)


def advance(s: ChunkLoopState, c: IntegratedChunk, w: ChunkWindow, v: StepVerdict):
    """The next :class:`ChunkLoopState` from chunk c, its window w and the window's verdicts v
    (B, C, ...): first failing samples and reasons; for the instances alive before the chunk
    (the others keep theirs) the state and the buffers (sample i0 - LAG at index i0)."""
    live = s.alive
    new = window_samples(w, v)

    def write(buf, x):
        upd = jax.lax.dynamic_update_slice_in_dim(buf, x, c.i0, axis=1)
        return jnp.where(live.reshape(-1, *([1] * (buf.ndim - 1))), upd, buf)

    return _replace(next_state(s, c, w, v), buf=jax.tree.map(write, s.buf, new))


def window_samples(w: ChunkWindow, v: StepVerdict) -> SampleBuffers:
    """The window's samples as buffer rows, (B, C, ...): what :func:`advance` writes at i0."""
    return SampleBuffers(w.q, w.qd, v.tau, v.L, v.force, v.contact_point, v.contact_normal)


def next_state(s: ChunkLoopState, c: IntegratedChunk, w: ChunkWindow, v: StepVerdict):
    """:func:`advance` but for the buffers (``buf`` None in the answer)."""
    reason = jnp.where(w.valid[None], v.reason, 0)  # (B, C)
    bad = reason != 0
    fails = jnp.any(bad, axis=1)
    j = jnp.argmax(bad, axis=1).astype(jnp.int32)
    live = s.alive
    keep = lambda a, b: jnp.where(live.reshape(-1, *([1] * (a.ndim - 1))), a, b)  # noqa: E731
    return ChunkLoopState(
        k=s.k + 1,
        alive=live & ~fails,
        first_fail=jnp.where(live & fails, w.idx[j], s.first_fail),
        reason=jnp.where(live & fails, jnp.take_along_axis(reason, j[:, None], 1)[:, 0], s.reason),
        q=keep(c.q_end, s.q),
        q_prev=keep(c.q[:, -LAG:], s.q_prev),
        qd_prev=keep(jnp.concatenate([s.qd_prev, c.qd], axis=1)[:, -(LAG + 4) :], s.qd_prev),
        inst_prev=jax.tree.map(lambda a, b: keep(a[:, -LAG:], b), c.inst, s.inst_prev),
        buf=None,
    )


def chunk_verdicts(model: HandModel, params: LocalPlannerParams, b: Instances, s: ChunkLoopState):
    """One chunk's work without the state update: integrate C samples, the window behind them,
    its steps' geometric checks, force problems and solves where needed
    (:func:`jaxmanip.kernels.friction_batch.solve_forces_batch`: each lane stops once its verdict is
    decided) and verdicts -> (:class:`IntegratedChunk`, :class:`ChunkWindow`, :class:`StepVerdict`
    (B, C, ...), :class:`ChunkTrace`). Reads of s all but its buffers."""
    # each stage in a named scope of its own (the op_names of its kernels name it: what
    # bench/bench_profile.py sums by); the scopes are metadata, the program is the same
    with jax.named_scope("integrate"):
        c = integrate_chunk(model, params, b, s.q, s.k * params.chunk)
    with jax.named_scope("window"):
        w = chunk_window(params, s, c, b)
        read = (s.alive[:, None] & w.valid[None]).reshape(-1)  # valid samples of live ones
    with jax.named_scope("geometric_checks"):
        geo = batch_geometric_checks(model, params, w.steps, read)
        needed = solves_needed(s.alive, w, geo).reshape(-1)
    with jax.named_scope("force_problems"):
        problem, active = batch_force_problems(model, params, w.steps, needed, geo)
    sol = friction_batch.solve_forces_batch(*problem, params.solver, active)
    with jax.named_scope("verdicts"):
        v = batch_step_verdicts(model, params, w.steps, geo, sol)
        v = jax.tree.map(lambda a: a.reshape(-1, params.chunk, *a.shape[1:]), v)  # (B, C, ...)
    trace = ChunkTrace(s.alive, _replace(c, inst=None), w, read, geo, needed, problem, active)
    return c, w, v, trace


def chunk_step(model: HandModel, params: LocalPlannerParams, b: Instances, s: ChunkLoopState):
    """One chunk of :func:`integrate_and_check`'s loop over all B instances
    (:func:`chunk_verdicts`, then :func:`advance`) -> (:class:`ChunkLoopState`,
    :class:`ChunkTrace`)."""
    c, w, v, trace = chunk_verdicts(model, params, b, s)
    with jax.named_scope("advance"):
        return advance(s, c, w, v), trace


def group_size(B: int) -> int:
    """How many instances one pass of a chunk runs (static): B up to 16 instances, B / 2 up to
    63, else B / 4 but at most 256 (docs/local_planner.md, "Chunks"). A chunk runs as many
    passes as its live instances need."""
    if B <= 16:
        return B
    return min(B // 4, 256) if B >= 64 else B // 2


def grouped_chunk(model, params: LocalPlannerParams, b: Instances, s: ChunkLoopState, cap: int):
    """:func:`chunk_step`'s next state, computed only for the live instances: they are gathered
    ``cap`` at a time (live first, in index order), each group's chunk run by
    :func:`chunk_verdicts` and :func:`next_state`, and the answers scattered back (the window's
    samples into the buffers at i0). Instance by instance the same as :func:`chunk_step`; the
    instances that failed before this chunk cost nothing."""
    B = s.alive.shape[0]
    order = jnp.argsort(~s.alive, stable=True)
    live_count = jnp.sum(s.alive)
    cols = s.k * params.chunk + jnp.arange(params.chunk, dtype=jnp.int32)

    def one(g, carry):
        with jax.named_scope("gather"):
            start = jnp.minimum(g * cap, B - cap)
            idx = jax.lax.dynamic_slice(order, (start,), (cap,))
            # a group that overlaps the one before (the last, clamped) runs those again masked
            todo = s.alive[idx] & (start + jnp.arange(cap) >= g * cap)
            at = lambda a: a[idx]  # noqa: E731
            sub_b = Instances(
                edge=jax.tree.map(at, b.edge), mode=at(b.mode), denom=b.denom, h=at(b.h),
                xi=at(b.xi), target=None if b.target is None else at(b.target),
            )  # fmt: skip
            sub_s = ChunkLoopState(
                k=s.k, alive=todo, first_fail=at(s.first_fail), reason=at(s.reason), q=at(s.q),
                q_prev=at(s.q_prev), qd_prev=at(s.qd_prev),
                inst_prev=jax.tree.map(at, s.inst_prev), buf=None,
            )  # fmt: skip
        c, w, v, _ = chunk_verdicts(model, params, sub_b, sub_s)
        with jax.named_scope("advance"):
            nxt = next_state(sub_s, c, w, v)
            rows = jnp.where(todo, idx, B)  # out of range: dropped
            state, buf = carry
            put = lambda a, x: a.at[rows].set(x, mode="drop")  # noqa: E731
            fields = dict(
                alive=put(state.alive, nxt.alive), first_fail=put(state.first_fail, nxt.first_fail),
                reason=put(state.reason, nxt.reason), q=put(state.q, nxt.q),
                q_prev=put(state.q_prev, nxt.q_prev), qd_prev=put(state.qd_prev, nxt.qd_prev),
                inst_prev=jax.tree.map(put, state.inst_prev, nxt.inst_prev),
            )  # fmt: skip
            window = window_samples(w, v)
            put2 = lambda a, x: a.at[rows[:, None], cols[None, :]].set(x, mode="drop")  # noqa: E731
            return _replace(state, **fields), jax.tree.map(put2, buf, window)

    groups = (live_count + cap - 1) // cap
    state, buf = jax.lax.fori_loop(0, groups, one, (_replace(s, buf=None), s.buf))
    return _replace(state, k=s.k + 1, buf=buf)


def integrate_and_check(
    model: HandModel, params: LocalPlannerParams, edge: Edge, mode, target=None
) -> InstanceResult:
    """Every (edge, mode) instance at once (leading axis B), chunk by chunk.

    Chunk k (C samples, ``i0 = k C``) integrates explicit midpoint steps from sample i0 to
    i0 + C, keeping qd and the velocity field's kinematics at every sample, and checks the
    samples ``s = i0 - LAG .. i0 + C - LAG - 1`` (LAG = 2 behind, so that qd[s + 2] is known for
    the five-sample difference of qdd, :func:`sample_accelerations`). An instance stops at the
    first chunk with a failing sample (its state is then kept as it was); the loop ends when
    every instance has stopped or all K chunks (K C >= T + LAG samples) are done. Buffers hold
    sample s at index s + LAG.

    Args:
      model, params; edge: :class:`Edge` with leading axis B; mode (B, F) int; target
      (B, F, 2) the sliding fingers' slip targets, or None (the plate centres).
    Returns:
      :class:`InstanceResult` with leading axis B: the verdict of every instance (Fig. 5's
      INVERSE_PROBLEM over its T steps), its cost (eq. 20) and trajectories.

    Traceable, not jitted here: :func:`reachable` is its jitted caller. Loop state:
    :class:`ChunkLoopState`, from :func:`initial_state`; one chunk: :func:`chunk_step`; the
    answer: :func:`instance_result`.
    """
    K = _chunks(params)[1]
    b = instances(params, edge, mode, target)
    B, cap = mode.shape[0], group_size(mode.shape[0])
    if cap == B:  # one pass over every instance
        body = lambda s: chunk_step(model, params, b, s)[0]  # noqa: E731
    else:  # passes over the live instances only
        body = lambda s: grouped_chunk(model, params, b, s, cap)  # noqa: E731
    s = jax.lax.while_loop(
        lambda s: jnp.any(s.alive) & (s.k < K), body, initial_state(model, params, b)
    )
    return instance_result(params, edge, s)


def instance_result(params: LocalPlannerParams, edge: Edge, s: ChunkLoopState) -> InstanceResult:
    """The :class:`InstanceResult` of the loop's last state s, edge :class:`Edge` (B,)."""
    T = params.steps
    buf = jax.tree.map(lambda v: v[:, LAG : T + LAG], s.buf)
    t = jax.vmap(lambda dT: edge_times(T, dT, dtype=edge.q_A.dtype))(edge.dT)  # (B, T)
    L = buf.L
    cost = jnp.sum(0.5 * (L[:, 1:] + L[:, :-1]) * (t[:, 1:] - t[:, :-1]), axis=1)  # eq. (20)
    feasible = s.alive & jnp.isfinite(cost)
    cost = jnp.where(feasible, cost, jnp.inf)
    return InstanceResult(
        feasible=feasible, first_fail=s.first_fail, reason=s.reason, cost=cost, t=t, samples=buf
    )


@jax.jit
def reachable(
    model: HandModel, params: LocalPlannerParams, edges: Edge, allowed=None
) -> ReachResult:
    """REACHABLE + OPTIMAL_CM for a batch of edges (paper Fig. 5).

    Axes: ``edges`` has a leading axis E; every (edge, mode) pair, modes N all admissible ones
    (eq. 19), is one instance of a batch of E N; the T steps are integrated and checked chunk
    by chunk for all instances at once, and the loop stops after the first chunk in which every
    instance has met a failing step (see :func:`integrate_and_check`). Returns a
    :class:`ReachResult` with leading axis E. Compiles once per (E, T, N) and model structure.

    Args:
      model: the hand; params: :class:`LocalPlannerParams`
      (:func:`jaxmanip.planning.params.params_from_config`); edges: :class:`Edge` with leading
      axis E,
      floats of params' dtype; allowed (E, N) bool or None: the modes each edge may take
      (None: every one); a mode not allowed is checked as the rest but reported infeasible at
      cost inf with reason NOT_ALLOWED (its first_fail is what its checks found), so
      OPTIMAL_CM never picks it.
    Returns:
      :class:`ReachResult`, leading axis E: REACHABLE's verdict (reachable (E,) bool), every
      mode's verdict, first failing step, reason and cost (eq. 20), and OPTIMAL_CM's choice
      (best (E,)) with its trajectories.

    Jitted at its own boundary (``jax.jit``; ``reachable.lower(...).compile()`` works).
    """
    E = edges.q_A.shape[0]
    N = len(params.modes)
    edge_b, mode_b, target_b = _choices(params, edges)
    if params.slip_targets.shape[0] == 1:  # the plate centres: no target, one choice per mode
        per = integrate_and_check(model, params, edge_b, mode_b)
    else:  # every (mode, slip target), then each mode's best
        per = _best_choice(params, integrate_and_check(model, params, edge_b, mode_b, target_b), E)
    per = jax.tree.map(lambda a: a.reshape(E, N, *a.shape[1:]), per)
    feasible, cost, reason = per.feasible, per.cost, per.reason
    if allowed is not None:
        allowed = jnp.asarray(allowed, bool)
        feasible = feasible & allowed
        cost = jnp.where(allowed, cost, jnp.inf)
        reason = jnp.where(allowed, reason, jnp.asarray(Reason.NOT_ALLOWED, reason.dtype))
    reachable_ = jnp.any(feasible, axis=1)
    best = jnp.where(reachable_, jnp.argmin(cost, axis=1), 0)
    pick = lambda x: jax.vmap(lambda a, b: a[b])(x, best)  # noqa: E731
    t = pick(per.t)
    X = jax.vmap(edge_trajectory)(edges.p_A, edges.R_A, edges.p_B, edges.R_B, t, edges.dT)
    q = pick(per.samples.q)
    return ReachResult(
        feasible=feasible,
        first_fail=per.first_fail,
        reason=reason,
        cost=cost,
        reachable=reachable_,
        best=best,
        t=t,
        q=q,
        qd=pick(per.samples.qd),
        tau=pick(per.samples.tau),
        force=pick(per.samples.force),
        contact_point=pick(per.samples.contact_point),
        contact_normal=pick(per.samples.contact_normal),
        object_pos=X.pos,
        object_rot=X.rot,
        q_B=q[:, -1],
    )


def reason_name(code: int) -> str:
    """The name of a :class:`Reason` code (an int, or a () integer array): "ok", "off plate",
    ...; ``unknown(<code>)`` for others. Host-side."""
    return REASON_NAMES.get(int(code), f"unknown({int(code)})")


def make_edges(p_A, R_A, p_B, R_B, q_A, dT) -> Edge:
    """Per-edge arrays, each with leading axis E, as an :class:`Edge` batch: p_A, p_B (E, 3),
    R_A, R_B (E, 3, 3) object poses X_A, X_B in {U}; q_A (E, J); dT (E,) the switching interval
    [s] of eqs. (13)-(16). No copy, no jit: a constructor, host-side or traced alike."""
    return Edge(p_A=p_A, R_A=R_A, p_B=p_B, R_B=R_B, q_A=q_A, dT=dT)
