"""Refinement's second step: the path's subgoals and durations optimised (host-side driver).

Parameters: the intermediate subgoals' positions and so(3) tangent offsets (``R_k
exp(dphi_k)``) and the log of each edge's duration, in units of ``pos_scale``, ``rot_scale``
and ``dT_scale``; the objective is the path's total cost (eq. 20 summed over its edges). Its
gradient is estimated by simultaneous perturbation (SPSA) from M antithetic pairs ``theta +-
sigma u`` (u Rademacher) and the centre moved by Adam (optax); the best path is replaced only
by an evaluated path that is feasible in every edge and cheaper (docs/refinement.md,
"Subgoal refinement").
"""

from __future__ import annotations

from typing import Protocol

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..kernels import geometry
from .path import Path


def member_poses(base_pos, base_rot, base_dT, theta, scales, dT_lo, dT_hi):
    """The paths of parameter rows ``theta (P, d)``, ``d = 6 (m - 1) + m``: intermediate node k
    at ``(p_k + s_p dp_k, R_k exp(s_r dphi_k))``, edge e lasting ``clip(dT_e exp(s_d l_e),
    lo, hi)``; X_0 and X_m stay. Shapes: ``base_pos (m+1, 3), base_rot (m+1, 3, 3), base_dT
    (m,) -> pos (P, m+1, 3), rot (P, m+1, 3, 3), dT (P, m)``."""
    m = base_dT.shape[0]
    P = theta.shape[0]
    x = theta * scales
    n_int = m - 1
    dp = x[:, : 3 * n_int].reshape(P, n_int, 3)
    dr = x[:, 3 * n_int : 6 * n_int].reshape(P, n_int, 3)
    ld = x[:, 6 * n_int :]
    pos = jnp.broadcast_to(base_pos, (P, m + 1, 3))
    rot = jnp.broadcast_to(base_rot, (P, m + 1, 3, 3))
    if n_int:
        pos = pos.at[:, 1:m].add(dp)
        rot = rot.at[:, 1:m].set(jnp.einsum("kab,pkbc->pkac", base_rot[1:m], geometry.so3_exp(dr)))
    dT = jnp.clip(base_dT * jnp.exp(ld), dT_lo, dT_hi)
    return pos, rot, dT


def directions(seed, it, M: int, d: int):
    """M Rademacher directions (M, d) of iteration ``it``: ``fold_in(PRNGKey(seed), it)``."""
    key = jax.random.fold_in(jax.random.PRNGKey(seed), it)
    return jax.random.rademacher(key, (M, d), dtype=jnp.float64)


_ADAM = optax.scale_by_adam()


def adam_step(grad, state):
    """Adam's direction (to be scaled by ``-lr``) and its new state (optax's bias correction
    mixes its int32 step count with floats: standard promotion inside)."""
    with jax.numpy_dtype_promotion("standard"):
        return _ADAM.update(grad, state)


class Programs:
    """The optimiser's jitted helpers, one set per refiner (each compiles once per path
    length): :func:`member_poses`, :func:`directions`, :func:`adam_step` and Adam's init."""

    def __init__(self):
        self.poses = jax.jit(member_poses)
        self.directions = jax.jit(directions, static_argnums=(2, 3))
        self.adam = jax.jit(adam_step)
        self.adam_init = jax.jit(_ADAM.init)


class PathEvaluator(Protocol):
    """What the optimiser needs of a :class:`~jaxmanip.planning.refine.Refiner`: its batch,
    the durations' range [s], its :class:`Programs`, and paths evaluated side by side."""

    batch: int
    dT_lo: float
    dT_hi: float
    programs: Programs

    def evaluate(self, pos, rot, dT, q0, params=None): ...

    def path_from(self, pos, rot, dT, outs, i) -> Path: ...


def _scales(m: int, s) -> np.ndarray:
    """(6 (m - 1) + m,) one parameter unit per row: positions, rotations, log durations (0
    where durations are fixed)."""
    n_int = m - 1
    return np.concatenate(
        [
            np.full(3 * n_int, s.pos_scale),
            np.full(3 * n_int, s.rot_scale),
            np.full(m, s.dT_scale if s.durations else 0.0),
        ]
    )


def optimise(ev: PathEvaluator, path: Path, q0, s, on_iteration=None, params=None):
    """Lower ``path``'s total cost from hand state ``q0`` with settings ``s``
    (:class:`~jaxmanip.planning.refine.RefineSettings`). Returns ``(best path, history)``: per
    iteration the best cost so far, the centre's cost, the step scale and the pairs that gave a
    gradient. ``on_iteration(it, best_cost)`` after each; ``params``: the local planner's."""
    m = path.n_edges
    d = 6 * (m - 1) + m
    scales = _scales(m, s)
    if not scales.any():
        return path, []
    pr = ev.programs
    M = (ev.batch - 1) // 2
    base = (path.nodes_pos, path.nodes_rot, path.dT)
    lo, hi = np.float64(ev.dT_lo), np.float64(ev.dT_hi)
    if s.durations:  # durations outside the range stay where they are
        lo, hi = np.float64(min(lo, path.dT.min())), np.float64(max(hi, path.dT.max()))
    best, best_theta = path, np.zeros(d)
    theta = np.zeros(d)
    state = pr.adam_init(jnp.zeros(d))
    step, stale, history = 1.0, 0, []
    for it in range(s.iterations):
        U = np.asarray(pr.directions(np.int64(s.seed), np.int64(it), M, d))
        sigma = s.sigma * step  # perturbations shrink with the step
        rows = np.concatenate([theta[None], theta + sigma * U, theta - sigma * U])
        pos, rot, dT = (np.asarray(a) for a in pr.poses(*base, rows, scales, lo, hi))
        cost, outs = ev.evaluate(pos, rot, dT, q0, params)
        k = int(np.argmin(cost))
        improved = bool(np.isfinite(cost[k]) and cost[k] < best.cost)
        if improved:
            best, best_theta = ev.path_from(pos, rot, dT, outs, k), rows[k].copy()
            stale = 0
        else:
            stale += 1
        cp, cm = cost[1 : M + 1], cost[M + 1 : 2 * M + 1]
        ok = np.isfinite(cp) & np.isfinite(cm)
        history.append(dict(best=best.cost, centre=float(cost[0]), step=step, pairs=int(ok.sum())))
        if on_iteration is not None:
            on_iteration(it, best.cost)
        # the centre was infeasible or no better than the path it came from, or no pair
        # gave a gradient: smaller steps (once per iteration); always on from the best path
        if not (improved and np.isfinite(cost[0])) or not ok.any():
            step *= 0.5
        theta = best_theta.copy()
        if ok.any():
            g = np.mean(((cp[ok] - cm[ok]) / (2 * sigma))[:, None] * U[ok], axis=0)
            g = g / max(best.cost, 1e-12)  # relative cost: the same steps at any scale
            upd, state = pr.adam(jnp.asarray(g), state)
            theta = theta - s.lr * step * np.asarray(upd)
        if stale >= s.patience or step < s.min_step:
            break
    return best, history
