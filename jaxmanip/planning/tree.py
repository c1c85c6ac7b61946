"""EXTEND_RANDOM_TREE: the global planner (paper Fig. 4), many seeds in lockstep.

A host loop over batched iterations: each live tree (:class:`~jaxmanip.planning.search_tree.SearchTree`)
sends one edge per iteration to ONE batched :func:`~jaxmanip.planning.local_planner.reachable`
call; its first edge is X_init -> X_goal (line 1), then the edges it owes (to X_goal from a new
subgoal, line 6; a failed edge's prefix; a re-centring), else a candidate X_near -> X_rand
(lines 2-4, :mod:`jaxmanip.planning.sampling`). Finished trees drop out and their slots take the
next seeds; the batch shape never changes. A seed's draws come from ``fold_in(PRNGKey(seed),
candidate_index)`` alone. The search options beyond the paper (``[planner]``,
config.SEARCH_KEYS), their defaults and their rationale: docs/search.md.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterable, Mapping, Sized

import jax
import jax.numpy as jnp
import numpy as np

from ..config import SHAPE_KEYS, Config, shape_key
from ..errors import JaxmanipError
from ..kernels import geometry
from ..kernels.contact import SLIDING, contact_state
from ..kernels.hand import HandModel
from .local_planner import EDGE_KEYS as REACH_EDGE_KEYS
from .local_planner import Edge, reachable
from .params import params_from_config
from .path import PathEdge
from .plan_result import PlanResult, inside
from .reach_batch import BatchAnswer, EdgeRow, edge_batch
from .regrasp import compile_regrasp, hand_margins, lift_heights, lifted_mode, touchdown_starts
from .sampling import Candidate, TreeNodes, nearest_and_steer, sample_candidate, search_task
from .search_tree import EdgeKind, EdgeTry, RegraspTry, SearchEdge, SearchTree
from .task import task_from_config

__all__ = ["STOP_REASONS", "Planner", "node_margins"]

STOP_REASONS = {
    "goal": "the goal was reached",
    "max_iterations": "planner.max_iterations candidates were tried",
    "capacity": "the tree is full (planner.capacity nodes)",
    "stalled": "the tree came no closer to X_goal over planner.stall_candidates candidates",
    "frontier": "every state of the object-path search was tried: none got further along the path",
}


@jax.jit
def node_margins(model: HandModel, params, q, pos, rot):
    """How far a node's hand state is from the checks that end edges:
    :class:`~jaxmanip.planning.regrasp.HandMargins` ``(joints (), plates ())``, each in [0, 1].
    ``joints``: the least of ``2 min(q - lower, upper - q) / (upper - lower)`` over the joints
    with finite limits (1 at mid-range, 0 at a limit); ``plates``: the least of ``1 - |u| /
    h_u`` and ``1 - |v| / h_v`` over the contacts (their plate coordinates,
    :func:`jaxmanip.kernels.contact.contact_state`; h the plate's half size less
    ``contact.plate_margin``: 1 at the centre, 0 at an edge). Shapes: ``q (J,), pos (3,), rot
    (3, 3)``. Jitted at its own boundary."""
    return hand_margins(model, params, q, contact_state(model, params.shape, q, pos, rot))


class _SeedQueue:
    """The seeds of a :meth:`Planner.run`, taken one at a time as its slots free up: from a
    list (its length known) or from any iterable, drawn lazily (an iterator over a queue
    shared by processes is read only when a slot is free). ``taken``: the seeds taken so far,
    in order."""

    def __init__(self, seeds: Iterable[int]):
        self._n = len(seeds) if isinstance(seeds, Sized) else None
        self._it = iter(seeds)
        self.taken: list[int] = []

    def take(self) -> int | None:
        """The next seed, None once there is none (the iterable is not read past its end)."""
        seed = next(self._it, None)
        if seed is None:
            self._it = iter(())
            return None
        self.taken.append(int(seed))
        return self.taken[-1]

    def __len__(self) -> int:
        """Seeds still waiting (0 for an iterable without length)."""
        return 0 if self._n is None else self._n - len(self.taken)


class Planner:
    """EXTEND_RANDOM_TREE (paper Fig. 4) for one config: compiled once, reused for every seed
    and batch, and for every task that differs only in traced numbers (:meth:`set_task`).

    Host-side: a Python loop over batched iterations that calls three programs compiled here,
    each with fixed shapes (``batch`` trees of ``planner.capacity`` nodes): the candidate
    sampler (:func:`~jaxmanip.planning.sampling.sample_candidate`), node selection
    (:func:`~jaxmanip.planning.sampling.nearest_and_steer`, rho of eq. 12) and REACHABLE
    (:func:`jaxmanip.planning.local_planner.reachable`, Fig. 5) on ``batch`` edges.
    """

    def __init__(self, cfg: Config, model: HandModel, batch: int = 1):
        """Compile the planner for ``cfg`` (its task resolved) and the hand ``model``;
        ``batch``: trees grown in lockstep (the leading axis of every compiled call).
        ``compile_s`` holds the compile time [s]. Raises JaxmanipError when the initial grasp
        cannot hold the object. Host-side."""
        self.model, self.batch = model, int(batch)
        self._goal_grasp: dict | None = None
        self._slots: list[SearchTree | None] = []  # the trees growing in run()
        self._set(cfg)
        self._sampler = jax.jit(jax.vmap(sample_candidate, in_axes=(0, 0, None)))
        self._select = jax.jit(jax.vmap(nearest_and_steer, in_axes=(0, 0, None)))
        t0 = time.perf_counter()
        dummy = edge_batch(self.batch, [], self.x0, self.R0, self.grasp.q)  # shapes only
        allowed = np.ones((self.batch, len(self.params.modes)), bool)
        self._reach = reachable.lower(model, self.params, dummy, allowed).compile()
        B, cap = self.batch, self.cfg.planner.capacity
        i32 = jnp.zeros(B, jnp.int32)
        self._sampler_c = self._sampler.lower(i32, i32, self.search).compile()
        nodes = TreeNodes(pos=jnp.zeros((B, cap, 3)), rot=jnp.zeros((B, cap, 3, 3)), n=i32,
                          blocked=jnp.zeros((B, cap), bool), penalty=jnp.zeros((B, cap)))  # fmt: skip
        draws = Candidate(pos=jnp.zeros((B, 3)), rot=jnp.zeros((B, 3, 3)), dT=jnp.zeros(B),
                          goal_biased=jnp.zeros(B, bool))  # fmt: skip
        self._select_c = self._select.lower(nodes, draws, self.search).compile()
        # node selection's margins (planner.margin_weight, recentre_margin): compiled here too
        node_margins(model, self.params, self.grasp.q, self.x0, self.R0)
        self._regrasp = None
        if self.cfg.planner.gaiting:  # finger gaiting: the regrasp edges' kernel
            self._regrasp = compile_regrasp(model, self.params, self.grasp.q, self.x0, self.R0)
        self.compile_s = time.perf_counter() - t0

    def _set(self, cfg: Config, params=None) -> None:
        """Resolve ``cfg`` into the planner's task (once: :func:`jaxmanip.planning.task.task_from_config`)
        and the search's traced numbers."""
        task = task_from_config(cfg, self.model, params)
        if cfg.planner.gaiting and self.model.n_fingers < 4:
            raise JaxmanipError(
                f"{cfg.path}: planner.gaiting = true, but gaiting admits no regrasp with this "
                f"hand: with one of its {self.model.n_fingers} fingers lifted, the contacts "
                "left cannot hold the object (two point contacts cannot resist a moment about "
                "the line through them); gaiting needs four fingers or more"
            )
        if not task.grasp.feasible:
            raise JaxmanipError(
                f"{cfg.path}: the initial grasp cannot hold the object (see `jaxmanip grasp`)"
            )
        self.task = task
        self.cfg, self.params, self.grasp = task.cfg, task.params, task.grasp
        self.search = search_task(task)
        self.modes = np.array(self.params.modes)
        self._sliding_modes = np.any(self.modes == SLIDING, axis=1)  # (N,) a finger slides
        self.x0, self.R0, self.xg, self.Rg = task.x0, task.R0, task.xg, task.Rg
        self._goal_grasp = None
        t = self.search
        # eager, once per task
        ang = float(geometry.rotation_angle(t.R0, t.Rg))
        rho0 = float(geometry.rho(t.x0, t.R0, t.xg, t.Rg, t.w_p, t.w_phi))
        self._init_parts = np.array([np.linalg.norm(self.x0 - self.xg), ang, rho0])

    def set_task(self, cfg: Config) -> None:
        """Plan another task with the programs already compiled: ``cfg`` may differ from the
        planner's in every number (goal, init, object, friction, tolerances, search options)
        but not in what decides the compiled shapes (trajectory.steps, planner.capacity, the
        hand). Raises JaxmanipError naming what differs. Host-side; compiles nothing."""
        for key, a, b in zip(SHAPE_KEYS, shape_key(self.cfg), shape_key(cfg), strict=True):
            if a != b:
                raise JaxmanipError(
                    f"{cfg.path}: {key} = {b} differs from the compiled planner's {a}; "
                    "build a new Planner"
                )
        params = params_from_config(cfg, self.model)
        # jax annotates structure() with tree_util.PyTreeDef, an alias of a compiled class
        # that mypy cannot resolve (it reads it as an unknown type without __ne__)
        if jax.tree.structure(params) != jax.tree.structure(self.params):  # type: ignore[operator]
            raise JaxmanipError(f"{cfg.path}: changes the compiled planner; build a new Planner")
        self._set(cfg, params)

    def goal_grasp(self) -> dict:
        """Whether X_goal admits a static grasp: :func:`jaxmanip.planning.goal.summary` of
        :func:`jaxmanip.planning.goal.goal_grasp` (a JSON-ready dict), cached per task. Host-side."""
        if self._goal_grasp is None:
            from .goal import goal_grasp, summary

            g = goal_grasp(self.cfg, self.model, task=self.task)
            self._goal_grasp = summary(g, self.model)
        return self._goal_grasp

    def run(
        self,
        seeds: Iterable[int],
        on_done: Callable[[PlanResult], None] | None = None,
        on_step: Callable[[int, int], None] | None = None,
        explain: bool = True,
        grown: Mapping[int, SearchTree] | None = None,
    ) -> list[PlanResult]:
        """EXTEND_RANDOM_TREE (Fig. 4) for every seed, ``batch`` trees at a time in lockstep.

        Args:
          seeds: int seeds (each tree's draws depend on its seed alone), taken one at a time
          as slots free up: a list, or any iterable (an iterator is drawn from only when a slot
          is free: a run over a shared queue of seeds keeps its slots busy as long as the
          iterator yields); on_done(result): called as each seed finishes (in finishing order);
          on_step(live, queued): after every batched call (ints: trees growing, seeds waiting,
          0 when ``seeds`` has no length); explain: attach the goal's static-grasp check
          (:meth:`goal_grasp`) to failed runs; grown: a seed's tree already grown by another
          search of this task (the object-path search's, ``planner.path_fallback``), to go on
          growing (:meth:`_take_over`) instead of X_init alone.
        Returns:
          a :class:`PlanResult` per seed, in the order the seeds were given (numpy float64
          arrays).

        Host-side: one call of each compiled program per batched iteration: refill the free
        slots, sample an edge for every live tree, REACHABLE on the batch, absorb its answers.
        """
        queue = _SeedQueue(seeds)
        self._slots = [None] * self.batch  # read by live()
        results: dict[int, PlanResult] = {}
        task_dev = jax.device_put(self.search)
        while True:
            self._refill(queue, grown or {})
            live = [(i, tr) for i, tr in enumerate(self._slots) if tr is not None]
            if not live:
                break
            edges = self._next_edges(live, task_dev)
            batch = self._edge_batch(live, edges)
            answer = BatchAnswer.of(
                self._reach(self.model, self.params, batch, self._allowed(live, edges))
            )
            for (i, tr), e in zip(live, edges, strict=True):
                if self._absorb(tr, e, answer, i):
                    r = self._result(tr)
                    if not r.success and explain:
                        r.goal_grasp = self.goal_grasp()
                    results[tr.seed] = r
                    self._slots[i] = None
                    if on_done is not None:
                        on_done(r)
            if on_step is not None:
                on_step(sum(s is not None for s in self._slots), len(queue))
        return [results[s] for s in queue.taken]

    # -- the steps of one batched iteration ---------------------------------------------------

    def _refill(self, queue: _SeedQueue, grown: Mapping[int, SearchTree]) -> None:
        """Free slots take the next seeds, one each, while ``queue`` has any: the seed's tree
        of ``grown`` taken over, else a tree of the root X_init alone, its edge to X_goal owed."""
        J, cap = self.model.n_joints, self.cfg.planner.capacity
        for i in range(self.batch):
            if self._slots[i] is None and (seed := queue.take()) is not None:
                if seed in grown:
                    self._slots[i] = self._take_over(grown[seed])
                    continue
                tr = SearchTree(seed, cap, J)
                penalty = self._penalty(self._margins(self.grasp.q, self.x0, self.R0))
                tr.add_node(self.x0, self.R0, self.grasp.q, parent=-1, mode=-1, edge=None,
                            goal_parts=self._init_parts, penalty=penalty)  # fmt: skip
                self._slots[i] = tr

    def _take_over(self, tr: SearchTree) -> SearchTree:
        """Tree ``tr``, grown by another search of this task, made this search's: its nodes'
        penalties as this search's (the margins it reads; a node regrasped in place loses
        ties to its child, as :meth:`_gait` leaves them), its budget counted from now
        (:meth:`SearchTree.hand_over`), no edge owed (that search tried X_goal from its
        states)."""
        N = len(self.modes)
        for k in range(tr.n):
            tr.penalty[k] = self._penalty(self._margins(tr.q[k], tr.pos[k], tr.rot[k]))
        for k in range(1, tr.n):
            if tr.mode[k] >= N:
                tr.supersede(int(tr.parent[k]))
        tr.pending_goal = tr.pending_partial = None
        tr.pending_recentre = []
        tr.hand_over()
        return tr

    def _next_edges(self, live, task_dev) -> list[SearchEdge]:
        """The edge each live tree tries next: the edge it owes (:meth:`_owed_edge`), else a
        candidate X_near -> X_rand (lines 2-4; kind GOAL when it is X_goal itself), counted in
        the tree's ``candidates`` once logged. Candidates are drawn and their X_near found for
        every slot in one vectorised call each (the shapes are fixed)."""
        B, cap = self.batch, self.cfg.planner.capacity
        seeds, index = np.zeros(B, np.int32), np.zeros(B, np.int32)
        n = np.ones(B, np.int32)
        tree_pos, tree_rot = np.zeros((B, cap, 3)), np.zeros((B, cap, 3, 3))
        blocked, penalty = np.zeros((B, cap), bool), np.zeros((B, cap))
        for i, tr in live:
            seeds[i], index[i], n[i] = tr.seed, tr.candidates, tr.n
            tree_pos[i], tree_rot[i] = tr.pos, tr.rot
            blocked[i], penalty[i] = tr.blocked, tr.penalty
        draws = self._sampler_c(seeds, index, task_dev)
        nodes = TreeNodes(pos=tree_pos, rot=tree_rot, n=n, blocked=blocked, penalty=penalty)
        ext = jax.tree.map(np.asarray, self._select_c(nodes, draws, task_dev))
        sdT = np.asarray(draws.dT)
        edges: list[SearchEdge] = []
        for i, tr in live:
            e = self._owed_edge(tr, sdT[i])
            if e is None:
                to_goal = bool(ext.goal[i] and ext.reached[i])
                e = SearchEdge(kind=EdgeKind.GOAL if to_goal else EdgeKind.CANDIDATE,
                               near=int(ext.near[i]), pos=ext.pos[i], rot=ext.rot[i],
                               dT=float(sdT[i]), goal_parts=ext.goal_parts[i],
                               goal_biased=bool(ext.goal[i]), draw=tr.candidates)  # fmt: skip
            edges.append(e)
        return edges

    def _owed_edge(self, tr: SearchTree, drawn_dT) -> SearchEdge | None:
        """The edge tree ``tr`` owes before it draws a candidate, taken off its queue: to X_goal
        (from X_init, lasting trajectory.dT; from a new subgoal, lasting ``drawn_dT``), else a
        failed edge's prefix (:meth:`_partial`), else the next node to re-centre in place;
        None when it owes none (the first three follow a failed edge or a new node, so the
        tree's capacity bounds them)."""
        tr_cfg, step = self.cfg.trajectory, self.cfg.planner.steer_step
        if (k := tr.take_goal()) is not None:
            fixed = k == 0 or not tr_cfg.random_dT
            return SearchEdge(kind=EdgeKind.GOAL, near=k, pos=self.xg, rot=self.Rg,
                              dT=float(tr_cfg.dT if fixed else drawn_dT), goal_parts=np.zeros(3),
                              goal_biased=bool(step <= 0 or tr.goal_parts[k, 2] <= step))  # fmt: skip
        if (e := tr.take_partial()) is not None:
            return e
        if (k := tr.take_recentre()) is not None:
            return SearchEdge(kind=EdgeKind.RECENTRE, near=k, pos=tr.pos[k].copy(),
                              rot=tr.rot[k].copy(), dT=tr_cfg.dT,
                              goal_parts=tr.goal_parts[k].copy())  # fmt: skip
        return None

    def _allowed(self, live, edges) -> np.ndarray:
        """The modes each row of the batch may take, (B, N) bool: every mode, but for an edge
        re-centring in place the modes with a sliding finger only."""
        allowed = np.ones((self.batch, len(self.modes)), bool)
        for (i, _), e in zip(live, edges, strict=True):
            if e.kind is EdgeKind.RECENTRE:
                allowed[i] = self._sliding_modes
        return allowed

    def _edge_batch(self, live, edges) -> Edge:
        """The batch's edges: each live tree's (:func:`~jaxmanip.planning.reach_batch.edge_batch`;
        free slots fail at once)."""
        rows = [
            (i, EdgeRow(tr.pos[e.near], tr.rot[e.near], tr.q[e.near], e.pos, e.rot, e.dT))
            for (i, tr), e in zip(live, edges, strict=True)
        ]
        return edge_batch(self.batch, rows, self.x0, self.R0, self.grasp.q)

    def _absorb(self, tr: SearchTree, e: SearchEdge, answer: BatchAnswer, i: int) -> bool:
        """Record REACHABLE's verdict on tree ``tr``'s edge ``e`` (row ``i`` of the batch): log
        it; a failed edge to a candidate or to X_goal leaves its prefix; a reachable one ends
        the search (to X_goal) or adds a subgoal. Returns whether the tree is done (the goal
        reached, or no candidates or room left)."""
        ok = bool(answer.ok[i])
        if e.goal_biased:
            tr.block(e.near)
        tr.log_edge(EdgeTry.of(e, ok, answer.reason[i].copy(), answer.first_fail[i].copy()))
        if not ok and e.kind in (EdgeKind.CANDIDATE, EdgeKind.GOAL):
            tr.queue_partial(self._partial(e.near, e.dT, answer, i))
        elif ok and e.kind is EdgeKind.GOAL:
            tr.reach_goal(e.near, self._path_edge(answer, i, e.dT))
        elif ok and not tr.full:
            self._add_subgoal(tr, e, answer, i)
        if tr.done:
            return True
        if tr.full:
            tr.drop_node_edges()
        return tr.idle and self._stop(tr) != ""

    def _add_subgoal(self, tr: SearchTree, e: SearchEdge, answer: BatchAnswer, i: int) -> None:
        """A reachable edge's pose becomes a subgoal (the hand state REACHABLE reached with
        it); then, unless it ends the search in the goal region: for a re-centring, the node
        re-centred loses ties to it; else finger gaiting (:meth:`_gait`) and re-centring are
        queued from it; its edge to X_goal is owed (Fig. 4 line 6; ``planner.connect_radius``)."""
        q = np.asarray(answer.res.q_B)[i]
        margins = self._margins(q, e.pos, e.rot)
        k = tr.add_node(e.pos, e.rot, q, parent=e.near, mode=answer.best[i],
                        edge=self._path_edge(answer, i, e.dT), goal_parts=e.goal_parts,
                        penalty=self._penalty(margins))  # fmt: skip
        if self._in_goal_region(e.goal_parts):
            tr.reach_goal_region(k)
            return
        if e.kind is EdgeKind.RECENTRE:
            tr.supersede(e.near)
        else:  # finger gaiting first; re-centring then starts from the hand state it leaves
            j = self._gait(tr, k, margins)
            if j != k:
                k, margins = j, self._margins(tr.q[j], tr.pos[j], tr.rot[j])
            if self._needs_recentring(margins):
                tr.queue_recentre(k)
        radius = self.cfg.planner.connect_radius
        if radius <= 0 or e.goal_parts[2] <= radius:
            tr.queue_goal(k)

    def _in_goal_region(self, goal_parts) -> bool:
        """Whether a pose at ``goal_parts`` (distance [m], angle [rad], rho to X_goal) is inside
        ``planner.goal_tolerance`` (never with the default 0, 0: X_goal exactly)."""
        mm, deg = self.cfg.planner.goal_tolerance
        return (mm > 0 or deg > 0) and bool(inside(np.asarray(goal_parts), 1e-3 * mm, deg))

    def _stop(self, tr: SearchTree) -> str:
        """Why a tree that owes no edge stops now (a key of STOP_REASONS), or "" while it
        goes on."""
        p = self.cfg.planner
        if tr.full:
            return "capacity"
        if tr.candidates - tr.budget_from >= p.max_iterations:
            return "max_iterations"
        if p.stall_candidates > 0 and tr.candidates - tr.improved_at >= p.stall_candidates:
            return "stalled"
        return ""

    def _gait(self, tr: SearchTree, k: int, margins) -> int:
        """Finger gaiting (``planner.gaiting``): while node ``k``'s least margin is below
        ``planner.regrasp_margin``, try a regrasp edge there (every finger lifted in turn,
        :func:`jaxmanip.planning.regrasp.regrasp`) and keep a feasible one that raises the
        margin as a new node at the same pose, child of ``k``, which then loses rho's ties to
        it; each finger at most once per chain. Returns the last node (``k`` when none was
        added), from which the edge to X_goal is tried."""
        p = self.cfg.planner
        if self._regrasp is None or margins is None:
            return k
        F, N = self.model.n_fingers, len(self.modes)
        allowed = np.ones(F, bool)
        dT = np.float64(self.cfg.trajectory.dT)
        while allowed.any():
            least = min(margins)
            if least >= p.regrasp_margin or tr.full:
                break
            starts = touchdown_starts(self.model, tr.q[k], self.grasp.q)
            res = self._regrasp(self.model, self.params, tr.q[k], tr.pos[k], tr.rot[k], dT,
                                starts, lift_heights(self.params.radii), allowed, np.int32(-1))  # fmt: skip
            ok, best = bool(res.reachable), int(res.best)
            tried = RegraspTry.of(k, res)
            if not ok or float(np.asarray(res.margin)[best]) <= least:
                tr.log_edge(tried)
                break
            f = int(np.asarray(res.finger)[best])
            allowed[f] = False
            arrays = {key: np.asarray(getattr(res, key))[None] for key in REACH_EDGE_KEYS}
            q = np.asarray(res.q_B)
            margins = self._margins(q, tr.pos[k], tr.rot[k])
            j = tr.add_node(tr.pos[k], tr.rot[k], q, parent=k, mode=N + f,
                            edge=PathEdge.from_reach(arrays, 0, lifted_mode(F, f), float(dT)),
                            goal_parts=tr.goal_parts[k], penalty=self._penalty(margins))  # fmt: skip
            tr.supersede(k)  # the same pose: ties go to the regrasped hand state
            tr.log_edge(dataclasses.replace(tried, finger=f, node=j))
            k = j
        return k

    def _margins(self, q, pos, rot) -> tuple[float, float] | None:
        """A node's (joint, plate) margins (:func:`node_margins`), computed once per node and
        only when an option reads them (``planner.margin_weight``, ``recentre_margin``,
        ``gaiting``)."""
        p = self.cfg.planner
        if p.margin_weight <= 0 and p.recentre_margin <= 0 and not p.gaiting:
            return None
        mq, mp = node_margins(self.model, self.params, q, pos, rot)
        return float(mq), float(mp)

    def _needs_recentring(self, margins) -> bool:
        """Whether a new subgoal's contacts lie nearer a plate edge than
        ``planner.recentre_margin`` (its plate margin, ``margins[1]``); never when 0."""
        m = self.cfg.planner.recentre_margin
        return m > 0 and margins is not None and margins[1] < m

    def _penalty(self, margins) -> float:
        """Node selection's penalty of a node (``planner.margin_weight`` w): w (1 - its least
        margin, of :meth:`_margins`); 0 when w is 0 (rho alone, the paper)."""
        w = self.cfg.planner.margin_weight
        if w <= 0 or margins is None:
            return 0.0
        return w * (1.0 - min(margins))

    def _partial(self, near: int, dT: float, answer: BatchAnswer, i: int) -> SearchEdge | None:
        """Partial extension (``planner.partial_extension`` = f > 0): the failed edge of row
        ``i`` from node ``near`` leaves the edge from ``near`` to the object pose at its last
        sample any mode passed (s - 1 for the latest first failing step s), re-timed to end at
        rest there in the same ``dT`` and checked anew (docs/search.md, "Partial extension");
        None when off, or when that is less than f of the edge's T - 1 intervals."""
        f = self.cfg.planner.partial_extension
        T = self.cfg.trajectory.steps
        last = int(answer.first_fail[i].max()) - 1
        if f <= 0 or last < 1 or last >= T - 1 or last < f * (T - 1):
            return None
        pos, rot = answer.object_pos[i, last], answer.object_rot[i, last]
        t = self.search
        parts = np.array([
            np.linalg.norm(pos - t.xg),
            float(geometry.rotation_angle(rot, t.Rg)),
            float(geometry.rho(pos, rot, t.xg, t.Rg, t.w_p, t.w_phi)),
        ])  # fmt: skip
        return SearchEdge(kind=EdgeKind.PARTIAL, near=near, pos=pos, rot=rot, dT=dT,
                          goal_parts=parts)  # fmt: skip

    def live(self) -> list[dict]:
        """The trees growing now (call from ``on_step``): a list of dicts, per tree its
        ``seed``, ``candidates`` tried, ``subgoals`` added (ints) and ``elapsed_s`` (float).
        Host-side."""
        now = time.perf_counter()
        return [
            {
                "seed": tr.seed,
                "candidates": tr.candidates,
                "subgoals": tr.n - 1,
                "elapsed_s": now - tr.started,
            }
            for tr in self._slots
            if tr is not None
        ]

    def _path_edge(self, answer: BatchAnswer, i: int, dT) -> PathEdge:
        return answer.path_edge(i, self.modes, dT)

    def _result(self, tr: SearchTree) -> PlanResult:
        return PlanResult.of_search(tr, modes=self.modes, goal_pos=self.xg, goal_rot=self.Rg,
                                    compile_s=self.compile_s,
                                    stop=self._stop(tr) or "max_iterations")  # fmt: skip
