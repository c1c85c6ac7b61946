"""RANDOM_STATE and NEAREST_NEIGHBOR of EXTEND_RANDOM_TREE (paper Fig. 4, lines 2-3): the
candidate X_rand a seed draws, the tree node X_near it is tried from, and the pose the edge goes
to (X_rand, or a pose steered toward it). Traceable kernels: :class:`~jaxmanip.planning.tree.Planner`
jits and vmaps them over the trees of a batch. Options and their rationale: docs/search.md.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..config import Config
from ..kernels import geometry
from ..kernels._pytree import pytree_dataclass
from .poses import goal_pose, initial_pose
from .task import Task


@pytree_dataclass
class SearchTask:
    """The numbers the search draws from and steers with (all traced: a new goal, ball or
    option value recompiles nothing).

    x0, xg (3,), R0, Rg (3, 3): init and goal poses; mid (3,), radius (): the sampling ball;
    angle_range () [rad]; goal_bias () probability; geodesic () bool (``sampling``);
    dT, dT_lo, dT_hi () [s], random_dT () bool; w_p, w_phi (): rho's weights (eq. 12);
    steer_step () (0: off).

    Leaves are numpy on the host (:func:`search_task`: float64 arrays, and float64 / bool
    scalars for the () fields) and jax arrays inside the jitted programs, hence ``Any``: the
    traced kernels they feed (:func:`jaxmanip.kernels.geometry.rho`, ...) are typed for the latter.
    """

    x0: Any
    R0: Any
    xg: Any
    Rg: Any
    mid: Any
    radius: Any
    angle_range: Any
    goal_bias: Any
    geodesic: Any
    dT: Any
    dT_lo: Any
    dT_hi: Any
    random_dT: Any
    w_p: Any
    w_phi: Any
    steer_step: Any


@pytree_dataclass
class Candidate:
    """A candidate X_rand (Fig. 4 line 2): its pose ``pos (3,)``, ``rot (3, 3)``, the edge's
    duration ``dT ()`` [s], and ``goal_biased ()`` bool: the goal bias drew X_goal in its place
    (:func:`nearest_and_steer` substitutes it). Leading axes: the trees of a batch."""

    pos: Any
    rot: Any
    dT: Any = None
    goal_biased: Any = False


@pytree_dataclass
class TreeNodes:
    """The tree as node selection reads it, at fixed capacity P: ``pos (P, 3)``, ``rot (P, 3,
    3)``, ``n ()`` int (nodes 0 .. n - 1 exist); ``blocked (P,)`` bool: nodes already extended
    toward X_goal (None: none); ``penalty (P,)``: added to rho (None: rho alone, the paper)."""

    pos: Any
    rot: Any
    n: Any
    blocked: Any = None
    penalty: Any = None


@pytree_dataclass
class Extension:
    """Where the tree extends (:func:`nearest_and_steer`): ``near ()`` int32 (X_near's node),
    the pose the edge goes to ``pos (3,)``, ``rot (3, 3)``; ``goal ()`` bool: the candidate is
    X_goal; ``reached ()`` bool: the pose is the candidate itself (not steered short of it);
    ``goal_parts (3,)``: the pose's distance [m], angle [rad] and rho (eq. 12) to X_goal."""

    near: Any
    pos: Any
    rot: Any
    goal: Any
    reached: Any
    goal_parts: Any


def search_task(task: Task | Config) -> SearchTask:
    """The :class:`SearchTask` of a resolved task (:func:`jaxmanip.planning.task.task_from_config`; or
    a config whose ``task.init_position`` is set): numpy float64 () / (3,) / (3, 3) arrays and
    bools (the sampling ball and options of Fig. 4 lines 2-3, rho's weights of eq. 12).
    Host-side."""
    if isinstance(task, Task):
        cfg, x0, R0, xg, Rg = task.cfg, task.x0, task.R0, task.xg, task.Rg
    else:
        cfg = task
        x0, R0 = (np.asarray(a) for a in initial_pose(cfg))
        xg, Rg = (np.asarray(a) for a in goal_pose(cfg))
    p, tr = cfg.planner, cfg.trajectory
    f = np.float64
    return SearchTask(
        x0=x0,
        R0=R0,
        xg=xg,
        Rg=Rg,
        mid=0.5 * (x0 + xg),
        radius=f(p.w_r * float(np.linalg.norm(x0 - xg))),
        angle_range=f(math.radians(p.angle_range_deg)),
        goal_bias=f(p.goal_bias),
        geodesic=np.bool_(p.sampling == "geodesic"),
        dT=f(tr.dT),
        dT_lo=f(tr.dT_range[0]),
        dT_hi=f(tr.dT_range[1]),
        random_dT=np.bool_(tr.random_dT),
        w_p=f(p.w_p),
        w_phi=f(p.w_phi),
        steer_step=f(p.steer_step),
    )


def sample_candidate(seed, index, task: SearchTask) -> Candidate:
    """X_rand for candidate ``index`` of a seed (Fig. 4 line 2, RANDOM_STATE): its pose, dT,
    and whether the goal bias makes it X_goal itself. ``seed, index () int``; floats of
    ``task``'s dtype.

    Keys: ``key = fold_in(PRNGKey(seed), index)``; the pose from ``key``
    (:func:`geometry.sample_subgoal`), dT from ``fold_in(key, 7)``, the goal-bias draw from
    ``fold_in(key, 13)``, the geodesic point from ``fold_in(key, 11)``: with the default
    options the draws are the paper's alone. Traceable, not jitted here.
    """
    key = jax.random.fold_in(jax.random.PRNGKey(seed), index)
    dt = task.x0.dtype
    s = jax.random.uniform(jax.random.fold_in(key, 11), (), dtype=dt)
    R_geo = task.R0 @ geometry.so3_exp(s * geometry.so3_log(task.R0.T @ task.Rg))
    R_c = jnp.where(task.geodesic, R_geo, task.R0)
    pos, rot = geometry.sample_subgoal(key, task.mid, task.radius, R_c, task.angle_range)
    dT = jax.random.uniform(
        jax.random.fold_in(key, 7), (), minval=task.dT_lo, maxval=task.dT_hi, dtype=dt
    )
    goal_biased = jax.random.uniform(jax.random.fold_in(key, 13), (), dtype=dt) < task.goal_bias
    return Candidate(
        pos=pos, rot=rot, dT=jnp.where(task.random_dT, dT, task.dT), goal_biased=goal_biased
    )


def nearest_and_steer(tree: TreeNodes, X_rand: Candidate, task: SearchTask) -> Extension:
    """X_near and the pose the edge goes to, for the candidate ``X_rand`` (Fig. 4 line 3).

    X_near is the node of least rho to X_rand (eq. 12) among the tree's first ``n``, plus its
    ``penalty`` when given. A goal-biased X_rand is X_goal instead, tried from the nearest
    node not ``blocked``; when every node is blocked the random candidate stands. The edge
    goes to X_rand or, with ``task.steer_step > 0`` and X_rand farther than that, to the point
    of the X_near -> X_rand edge (straight line, geodesic rotation: eqs. 13-14) at rho =
    steer_step from X_near. Traceable, not jitted here (compiled once at the capacity P).
    """
    n = jnp.asarray(tree.n)
    live = jnp.arange(tree.pos.shape[0], dtype=n.dtype) < n
    if tree.blocked is not None:
        goal = X_rand.goal_biased & jnp.any(live & ~tree.blocked)
        live = live & ~(tree.blocked & goal)
    else:
        goal = jnp.asarray(X_rand.goal_biased, bool)
    pos = jnp.where(goal, task.xg, X_rand.pos)
    rot = jnp.where(goal, task.Rg, X_rand.rot)
    rho = geometry.rho(tree.pos, tree.rot, pos, rot, task.w_p, task.w_phi)
    if tree.penalty is not None:
        rho = rho + tree.penalty
    rho = jnp.where(live, rho, jnp.inf)
    near = jnp.argmin(rho)
    d = rho[near]
    step = task.steer_step
    reached = (step <= 0) | (d <= step)
    frac = jnp.where(reached, 1.0, step / jnp.where(reached, 1.0, d))
    pA, RA = tree.pos[near], tree.rot[near]
    p_new = jnp.where(reached, pos, pA + frac * (pos - pA))
    R_new = jnp.where(reached, rot, RA @ geometry.so3_exp(frac * geometry.so3_log(RA.T @ rot)))
    goal_parts = jnp.stack(
        [
            jnp.linalg.norm(p_new - task.xg),
            geometry.rotation_angle(R_new, task.Rg),
            geometry.rho(p_new, R_new, task.xg, task.Rg, task.w_p, task.w_phi),
        ]
    )
    return Extension(
        near=near.astype(jnp.int32), pos=p_new, rot=R_new, goal=goal, reached=reached,
        goal_parts=goal_parts,
    )  # fmt: skip
