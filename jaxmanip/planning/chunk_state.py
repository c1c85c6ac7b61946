"""The pytrees of REACHABLE's chunk loop (:mod:`jaxmanip.planning.local_planner`): the
instances and what stays fixed along their edges, the loop's state and per-sample buffers, and
what each stage of a chunk hands the next (docs/local_planner.md, "Chunks").

B instances ((edge, mode) pairs), C samples per chunk, L = B C lanes (lane b C + c: instance b,
the window's c-th sample) when a chunk's steps are checked as one flat batch; T samples per
edge, Tp padded (sample s at index s + LAG), F fingers, J joints.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..kernels._pytree import pytree_dataclass
from .instant import Edge, ForceProblem, GeometricChecks, Instant


@pytree_dataclass
class SampleBuffers:
    """Per-sample trajectories of B instances, Tp padded samples (sample s at index s + LAG).

    q, qd, tau (B, Tp, J): joint angles, velocities, torques; L (B, Tp): the cost integrand of
    eq. (20); force (B, Tp, F, 3): finger-on-object forces in {U}; contact_point,
    contact_normal (B, Tp, F, 3) in {U} (normal into the object).
    """

    q: jnp.ndarray
    qd: jnp.ndarray
    tau: jnp.ndarray
    L: jnp.ndarray
    force: jnp.ndarray
    contact_point: jnp.ndarray
    contact_normal: jnp.ndarray


@pytree_dataclass
class ChunkLoopState:
    """The state of :func:`jaxmanip.planning.local_planner.integrate_and_check`'s loop over
    chunks, B instances.

    k () int32: chunks done; alive (B,) bool: no failing sample yet; first_fail (B,) int32
    (T when none) and reason (B,) int32 (:class:`Reason`) of the first failing sample;
    q (B, J): q at sample i0 = k C; q_prev (B, LAG, J): q at samples i0 - LAG .. i0 - 1;
    qd_prev (B, LAG + 4, J): qd at samples i0 - LAG - 4 .. i0 - 1; inst_prev: :class:`Instant`
    with leading axes (B, LAG), the velocity field's kinematics at samples i0 - LAG .. i0 - 1;
    buf: :class:`SampleBuffers` (B, Tp, ...), sample s at index s + LAG.
    """

    k: jnp.ndarray
    alive: jnp.ndarray
    first_fail: jnp.ndarray
    reason: jnp.ndarray
    q: jnp.ndarray
    q_prev: jnp.ndarray
    qd_prev: jnp.ndarray
    inst_prev: Instant
    buf: SampleBuffers | None  # None in the states of grouped_chunk's groups


@pytree_dataclass
class InstanceResult:
    """:func:`jaxmanip.planning.local_planner.integrate_and_check`'s answer for B (edge, mode)
    instances, T samples.

    feasible (B,) bool; first_fail (B,) int32 (T when none); reason (B,) int32 (:class:`Reason`
    at first_fail); cost (B,) (J of eq. 20, inf when infeasible); t (B, T); samples:
    :class:`SampleBuffers` of the T samples, (B, T, ...) (sample s at index s).
    """

    feasible: jnp.ndarray
    first_fail: jnp.ndarray
    reason: jnp.ndarray
    cost: jnp.ndarray
    t: jnp.ndarray
    samples: SampleBuffers


@pytree_dataclass
class Instances:
    """The B instances and what stays fixed along their edges: edge :class:`Edge` (B,); mode
    (B, F) int; denom () T - 1 in the edges' dtype (sample i at ``t = dT (i / denom)``); h (B,)
    the step dT / (T - 1); xi (B, 3) the edges' rotation vectors; target (B, F, 2) the slip
    targets of the sliding fingers' re-centring, or None (the plate centres: one target)."""

    edge: Edge
    mode: jnp.ndarray
    denom: jnp.ndarray
    h: jnp.ndarray
    xi: jnp.ndarray
    target: jnp.ndarray | None = None


@pytree_dataclass
class IntegratedChunk:
    """Samples i0 .. i0 + C - 1 (i0 () int32) integrated: q, qd (B, C, J) and inst
    :class:`Instant` (B, C, ...) there (None in a :class:`ChunkTrace`); q_end (B, J) at i0 + C."""

    i0: jnp.ndarray
    q: jnp.ndarray
    qd: jnp.ndarray
    inst: Instant
    q_end: jnp.ndarray


@pytree_dataclass
class StepBatch:
    """L steps to check: mode (L, F) int; q, qd, qdd (L, J); inst :class:`Instant` (L, ...)."""

    mode: jnp.ndarray
    q: jnp.ndarray
    qd: jnp.ndarray
    qdd: jnp.ndarray
    inst: Instant


@pytree_dataclass
class ChunkWindow:
    """The samples a chunk checks, ``idx = i0 - LAG .. i0 + C - LAG - 1`` (C,) int32: valid
    (C,) bool (``0 <= idx < T``); q, qd (B, C, J); steps :class:`StepBatch` of their L steps."""

    idx: jnp.ndarray
    valid: jnp.ndarray
    q: jnp.ndarray
    qd: jnp.ndarray
    steps: StepBatch


@pytree_dataclass
class ChunkTrace:
    """What :func:`jaxmanip.planning.local_planner.chunk_step` computed on its way
    (bench/bench_stages.py times the stages on it): alive (B,) at the chunk's start; chunk
    :class:`IntegratedChunk` (its q_end the next chunk's start); window :class:`ChunkWindow`;
    read (L,) bool the lanes whose answers are read; geo :class:`GeometricChecks` (L,); needed (L,) bool the force solves asked for;
    problem :class:`ForceProblem` (L, ...); active (L,) bool the solves run."""

    alive: jnp.ndarray
    chunk: IntegratedChunk
    window: ChunkWindow
    read: jnp.ndarray
    geo: GeometricChecks
    needed: jnp.ndarray
    problem: ForceProblem
    active: jnp.ndarray
