"""EXTEND_RANDOM_TREE: the global planner (paper Fig. 4), many seeds in lockstep.

A thin host loop. Each live tree contributes one edge per iteration to ONE batched
:func:`~jaxmanip.reachable.reachable` call: its first edge is X_init -> X_goal (Fig. 4 line 1);
after that, a candidate edge X_near -> X_rand (lines 2-4), and right after a candidate became
a subgoal, the edge X_rand -> X_goal (line 6). Finished trees drop out and their slots take the
next seeds; empty slots carry a masked dummy edge, so the batch shape (and the compiled
program) never changes. Every random draw of a seed comes from ``fold_in(PRNGKey(seed),
candidate_index)``, so a seed's plan does not depend on which seeds share its batch.

Trees live in fixed-capacity arrays (``planner.capacity`` nodes); the nearest neighbour is a
vectorised reduction of rho (eq. 12) over them. The hand state reached at a subgoal is stored
with it, so the next edge starts from it and modes can switch at subgoals.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable

import jax
import jax.numpy as jnp
import numpy as np

from . import geometry
from .config import Config
from .contact import mode_name
from .grasp import goal_pose, initial_grasp, initial_pose
from .hand import HandModel
from .reachable import Edge, params_from_config, reachable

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


@dataclasses.dataclass
class Candidate:
    """A sampled X_rand and what REACHABLE said about the edge X_near -> X_rand."""

    pos: np.ndarray  # (3,)
    rot: np.ndarray  # (3, 3)
    near: int  # tree node it was tried from
    reachable: bool
    reason: np.ndarray  # (N,) per-mode Reason codes
    first_fail: np.ndarray  # (N,) first failing step per mode (T when none)


@dataclasses.dataclass
class PlanResult:
    """One seed's planning run (host-side; float64 arrays).

    Tree (n nodes, node 0 = X_init): ``nodes_pos (n,3)``, ``nodes_rot (n,3,3)``, ``nodes_q (n,J)``,
    ``parent (n,)`` (-1 for the root), ``node_mode (n,)`` (mode index of the edge into the node).
    ``path``: the solution's edges in order, each a dict of the chosen mode's trajectories
    (keys :data:`EDGE_KEYS`, T samples including both ends) plus ``mode`` (F,) and ``dT``;
    ``path_nodes``: node indices from the root to the last subgoal (then the goal).
    """

    seed: int
    success: bool
    iterations: int
    candidates: int
    subgoals: int
    time_s: float
    compile_s: float
    nodes_pos: np.ndarray
    nodes_rot: np.ndarray
    nodes_q: np.ndarray
    parent: np.ndarray
    node_mode: np.ndarray
    modes: np.ndarray  # (N, F) the admissible modes
    candidate_log: list
    path: list
    path_nodes: list
    goal_pos: np.ndarray
    goal_rot: np.ndarray

    @property
    def mode_sequence(self) -> list[str]:
        return [mode_name(e["mode"]) for e in self.path]

    @property
    def edges(self) -> int:
        return len(self.path)

    @property
    def switches(self) -> int:
        seq = self.mode_sequence
        return sum(a != b for a, b in zip(seq[:-1], seq[1:], strict=True))

    @property
    def ratio(self) -> float:
        return self.candidates / self.subgoals if self.subgoals else math.inf

    def counts(self) -> dict:
        """The Table II row (DESIGN section 5) as plain values."""
        return dict(
            seed=self.seed,
            success=self.success,
            time_s=self.time_s,
            compile_s=self.compile_s,
            candidates=self.candidates,
            subgoals=self.subgoals,
            ratio=(self.ratio if self.subgoals else None),
            switches=self.switches,
            edges=self.edges,
            iterations=self.iterations,
            mode_sequence=self.mode_sequence,
        )


class _Tree:
    """Per-seed state of the host loop."""

    def __init__(self, seed, capacity, x0, R0, q0, J):
        self.seed = int(seed)
        self.pos = np.zeros((capacity, 3))
        self.rot = np.zeros((capacity, 3, 3))
        self.q = np.zeros((capacity, J))
        self.parent = -np.ones(capacity, dtype=np.int64)
        self.mode = -np.ones(capacity, dtype=np.int64)
        self.dT = np.zeros(capacity)
        self.pos[0], self.rot[0], self.q[0] = x0, R0, q0
        self.n = 1
        self.edge_traj: dict[int, dict] = {}  # node -> trajectories of the edge into it
        self.candidates = 0
        self.iterations = 0
        self.pending_goal: int | None = 0  # Fig. 4 line 1: try X_init -> X_goal first
        self.goal_edge: dict | None = None
        self.goal_from: int | None = None
        self.log: list[Candidate] = []
        self.started = time.perf_counter()
        self.current = (
            None  # what this slot's edge is: ("goal", node) or ("cand", near, pos, rot, dT)
        )


def _dT(cfg: Config, key) -> float:
    if not cfg.trajectory.random_dT:
        return cfg.trajectory.dT
    lo, hi = cfg.trajectory.dT_range
    return float(jax.random.uniform(jax.random.fold_in(key, 7), (), minval=lo, maxval=hi))


class Planner:
    """EXTEND_RANDOM_TREE for one config: compiled once, reused for every seed and batch."""

    def __init__(self, cfg: Config, model: HandModel, batch: int = 1):
        self.cfg, self.model, self.batch = cfg, model, int(batch)
        self.params = params_from_config(cfg, model)
        self.grasp = initial_grasp(cfg, model)
        if not self.grasp.feasible:
            from .errors import JaxmanipError

            raise JaxmanipError(
                f"{cfg.path}: the initial grasp cannot hold the object (see `jaxmanip grasp`)"
            )
        self.x0, self.R0 = (np.asarray(a) for a in initial_pose(cfg))
        self.xg, self.Rg = (np.asarray(a) for a in goal_pose(cfg))
        self.modes = np.array(self.params.modes)
        self.radius = cfg.planner.w_r * float(np.linalg.norm(self.x0 - self.xg))
        self.mid = 0.5 * (self.x0 + self.xg)
        self._sampler = jax.jit(jax.vmap(self._sample_one, in_axes=(0, 0)))
        t0 = time.perf_counter()
        dummy = self._dummy_edges()
        self._reach = reachable.lower(model, self.params, dummy).compile()
        self._sampler_c = self._sampler.lower(
            jnp.zeros(self.batch, jnp.int32), jnp.zeros(self.batch, jnp.int32)
        ).compile()
        self.compile_s = time.perf_counter() - t0

    def _sample_one(self, seed, index):
        key = jax.random.fold_in(jax.random.PRNGKey(seed), index)
        pos, rot = geometry.sample_subgoal(
            key,
            jnp.asarray(self.mid),
            self.radius,
            jnp.asarray(self.R0),
            math.radians(self.cfg.planner.angle_range_deg),
        )
        lo, hi = self.cfg.trajectory.dT_range
        dT = jax.random.uniform(
            jax.random.fold_in(key, 7), (), minval=lo, maxval=hi, dtype=pos.dtype
        )
        return pos, rot, jnp.where(self.cfg.trajectory.random_dT, dT, self.cfg.trajectory.dT)

    def _dummy_edges(self):
        B = self.batch
        rep = lambda a: jnp.broadcast_to(jnp.asarray(a), (B, *np.shape(a)))  # noqa: E731
        return Edge(
            p_A=rep(self.x0),
            R_A=rep(self.R0),
            p_B=rep(self.x0),
            R_B=rep(self.R0),
            q_A=rep(self.grasp.q),
            dT=rep(np.float64(self.cfg.trajectory.dT)),
        )

    def _nearest(self, tree: _Tree, pos, rot) -> int:
        n = tree.n
        dp = np.linalg.norm(tree.pos[:n] - pos, axis=1)
        cos = (np.einsum("nab,ab->n", tree.rot[:n], rot) - 1.0) / 2.0
        ang = np.arccos(np.clip(cos, -1.0, 1.0))
        rho = self.cfg.planner.w_p * dp + self.cfg.planner.w_phi * ang  # eq. (12)
        return int(np.argmin(rho))

    def run(
        self,
        seeds: Iterable[int],
        on_done: Callable[[PlanResult], None] | None = None,
        on_step: Callable[[int, int], None] | None = None,
    ) -> list[PlanResult]:
        """Plan every seed; ``on_done(result)`` is called as each seed finishes (in finishing
        order); ``on_step(live, queued)`` after every batched call. Returns results in seed order."""
        cfg, B = self.cfg, self.batch
        queue = [int(s) for s in seeds]
        order = list(queue)
        queue.reverse()
        slots: list[_Tree | None] = [None] * B
        results: dict[int, PlanResult] = {}
        J = self.model.n_joints
        cap = cfg.planner.capacity
        while True:
            for i in range(B):
                if slots[i] is None and queue:
                    slots[i] = _Tree(queue.pop(), cap, self.x0, self.R0, self.grasp.q, J)
            live = [i for i in range(B) if slots[i] is not None]
            if not live:
                break
            # sample candidates for the slots that need one (one vectorised call)
            seeds_arr = np.zeros(B, np.int32)
            idx_arr = np.zeros(B, np.int32)
            for i in live:
                seeds_arr[i] = slots[i].seed
                idx_arr[i] = slots[i].candidates
            spos, srot, sdT = (
                np.asarray(a) for a in self._sampler_c(*jax.device_put((seeds_arr, idx_arr)))
            )
            pA = np.broadcast_to(self.x0, (B, 3)).copy()
            RA = np.broadcast_to(self.R0, (B, 3, 3)).copy()
            pB, RB = pA.copy(), RA.copy()
            qA = np.broadcast_to(self.grasp.q, (B, J)).copy()
            dT = np.full(B, cfg.trajectory.dT)
            for i in live:
                tr = slots[i]
                if tr.pending_goal is not None:
                    k = tr.pending_goal
                    tr.current = ("goal", k)
                    pA[i], RA[i], qA[i] = tr.pos[k], tr.rot[k], tr.q[k]
                    pB[i], RB[i] = self.xg, self.Rg
                    dT[i] = cfg.trajectory.dT if k == 0 or not cfg.trajectory.random_dT else sdT[i]
                else:
                    near = self._nearest(tr, spos[i], srot[i])
                    tr.current = ("cand", near, spos[i], srot[i], float(sdT[i]))
                    tr.candidates += 1
                    pA[i], RA[i], qA[i] = tr.pos[near], tr.rot[near], tr.q[near]
                    pB[i], RB[i], dT[i] = spos[i], srot[i], sdT[i]
            # device_put, not jnp.asarray: that stages each array through an eagerly
            # compiled identity, one compilation per shape in the first call
            dev = jax.device_put(dict(p_A=pA, R_A=RA, p_B=pB, R_B=RB, q_A=qA, dT=dT))
            edges = Edge(**dev)
            res = self._reach(self.model, self.params, edges)
            ok = np.asarray(res.reachable)
            best = np.asarray(res.best)
            reason, first_fail = np.asarray(res.reason), np.asarray(res.first_fail)
            for i in live:
                tr = slots[i]
                tr.iterations += 1
                kind = tr.current[0]
                if kind == "goal":
                    k = tr.current[1]
                    tr.pending_goal = None
                    if ok[i]:
                        tr.goal_edge = self._edge_dict(res, i, best[i], dT[i])
                        tr.goal_from = k
                else:
                    _, near, pos, rot, edT = tr.current
                    tr.log.append(
                        Candidate(
                            pos=pos,
                            rot=rot,
                            near=near,
                            reachable=bool(ok[i]),
                            reason=reason[i].copy(),
                            first_fail=first_fail[i].copy(),
                        )
                    )
                    if ok[i] and tr.n < cap:
                        k = tr.n
                        tr.pos[k], tr.rot[k] = pos, rot
                        tr.q[k] = np.asarray(res.q_B)[i]
                        tr.parent[k], tr.mode[k], tr.dT[k] = near, best[i], edT
                        tr.edge_traj[k] = self._edge_dict(res, i, best[i], edT)
                        tr.n += 1
                        tr.pending_goal = k  # Fig. 4 line 6, in the next batched call
                done = (
                    tr.goal_edge is not None
                    or (tr.pending_goal is None and tr.candidates >= cfg.planner.max_iterations)
                    or (tr.pending_goal is None and tr.n >= cap)
                )
                if done:
                    r = self._result(tr)
                    results[tr.seed] = r
                    slots[i] = None
                    if on_done is not None:
                        on_done(r)
            if on_step is not None:
                on_step(sum(s is not None for s in slots), len(queue))
        return [results[s] for s in order]

    def _edge_dict(self, res, i, best, dT):
        # index on the host (indexing the device array compiles eager slices); a copy, not a
        # view that would keep the whole batch alive
        d = {k: np.asarray(getattr(res, k))[i].copy() for k in EDGE_KEYS}
        d["mode"] = self.modes[int(best)].copy()
        d["dT"] = float(dT)
        return d

    def _result(self, tr: _Tree) -> PlanResult:
        path, nodes = [], []
        success = tr.goal_edge is not None
        if success:
            k = tr.goal_from
            while k > 0:
                nodes.append(k)
                k = int(tr.parent[k])
            nodes.append(0)
            nodes.reverse()
            path = [tr.edge_traj[k] for k in nodes[1:]] + [tr.goal_edge]
        n = tr.n
        return PlanResult(
            seed=tr.seed,
            success=success,
            iterations=tr.iterations,
            candidates=tr.candidates,
            subgoals=n - 1,
            time_s=time.perf_counter() - tr.started,
            compile_s=self.compile_s,
            nodes_pos=tr.pos[:n].copy(),
            nodes_rot=tr.rot[:n].copy(),
            nodes_q=tr.q[:n].copy(),
            parent=tr.parent[:n].copy(),
            node_mode=tr.mode[:n].copy(),
            modes=self.modes,
            candidate_log=tr.log,
            path=path,
            path_nodes=nodes,
            goal_pos=self.xg,
            goal_rot=self.Rg,
        )


def plan(
    cfg: Config, model: HandModel, seeds: Iterable[int] = (0,), batch: int | None = None, **kw
) -> list[PlanResult]:
    """Plan each seed (Python API). ``batch`` trees grow in lockstep (default: all seeds)."""
    seeds = list(seeds)
    planner = Planner(cfg, model, batch=batch or len(seeds))
    return planner.run(seeds, **kw)
