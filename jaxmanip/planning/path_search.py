"""The object-path search (``planner.search = "path"``): the object's path first, then the
contacts and regrasps along it.

The object level (:mod:`jaxmanip.planning.object_path`): waypoints from X_init to X_goal on the
geodesic, each held by some static grasp or replaced by a held alternative. The contact level
(:mod:`jaxmanip.planning.frontier`): a frontier of hand states advancing along the waypoints.
Every call extends the frontier's best states toward their next waypoints, each several ways
(the waypoint, X_goal itself, detours, re-centring in place, jittered waypoints, failed edges'
prefixes), the whole frontier's edges in ONE batched REACHABLE call (every contact mode and slip target of every
edge at once, OPTIMAL_CM keeping the cheapest feasible). A state whose extensions fail is
where its contacts stop advancing: with finger gaiting its next turn is a relocation (the
regrasp kernel of :mod:`jaxmanip.planning.regrasp`), the touchdown chosen by lookahead, for
how far the hand then gets toward the next waypoint (every feasible touchdown's edge in the
same batched call), not only for its margin. The search fails fast: when no state is left to
try, it stops and names the waypoint where the frontier died and why; then, with
``planner.path_fallback`` (the default), the tree goes on growing its tree with a budget of its
own (:meth:`PathPlanner._tree_after`; docs/search.md, "The tree after the path").

The nodes, the log and the result are the tree's (:class:`~jaxmanip.planning.search_tree.SearchTree`,
:class:`~jaxmanip.planning.plan_result.PlanResult`), so plan files, ``jaxmanip check``,
replay and the views read both searches' plans alike. docs/search.md, "The object-path search".
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable
from typing import NamedTuple

import numpy as np

from ..config import SHAPE_KEYS, Config, shape_key
from ..errors import JaxmanipError
from ..kernels import geometry
from ..kernels.contact import SLIDING
from ..kernels.hand import HandModel
from .frontier import MAX_EXPANSIONS, Frontier, PathState
from .local_planner import EDGE_KEYS as REACH_EDGE_KEYS
from .local_planner import REASON_NAMES, Reason, reachable
from .object_path import ObjectPath, interpolate, object_path
from .params import params_from_config
from .path import PathEdge
from .plan_result import PlanResult, inside
from .reach_batch import BatchAnswer, EdgeRow, edge_batch
from .regrasp import RegraspResult, compile_regrasp, lift_heights, lifted_mode, touchdown_starts
from .search_tree import EdgeKind, EdgeTry, RegraspTry, SearchEdge, SearchTree
from .task import task_from_config
from .tree import Planner, node_margins

__all__ = ["PathPlanner"]

JITTER_DEG = 10.0  # a retry's waypoints turned about a random axis by up to tries x this [deg]
JITTER_M = 0.01
PER_LEVEL = 8  # states kept per half waypoint, in beams
DETOUR_DEG = 15.0  # a detour turns the object by up to tries x this [deg] (90 at most) ...
DETOUR_M = 0.015  # ... and shifts it by up to this per component [m]
PREFIX = 0.3  # a failed edge's prefix covering at least this fraction of it is tried next
RELOCATIONS_PER_CALL = 2  # relocations decided per call (each's lookahead: E / 4 rows at most)  # ... and shifted by up to tries x this per component [m]


class Row(NamedTuple):
    """An edge of a call and what it is for: from ``state`` to ``pos (3,)``, ``rot (3, 3)`` in
    ``dT`` [s], reaching ``progress``; ``goal``: the pose is X_goal; ``look``: a relocation's
    lookahead (the touchdown candidate's index, -1 for an extension) from posture ``q``."""

    state: PathState
    pos: np.ndarray
    rot: np.ndarray
    dT: float
    progress: float
    goal: bool
    look: int = -1
    q: np.ndarray | None = None
    sliding: bool = False  # only the modes with a sliding finger (contacts re-centred)
    partial: bool = False  # a failed edge's feasible prefix, re-timed to end at rest


@dataclasses.dataclass
class Relocation:
    """A relocation being decided at ``state``: the regrasp kernel's answer ``res`` and its
    try ``tried`` (logged once decided)."""

    state: PathState
    res: RegraspResult
    tried: RegraspTry


class PathPlanner:
    """The object-path search for one config (module docstring): compiled once, reused for
    every seed and every task that differs only in traced numbers (:meth:`set_task`). Seeds are
    planned one after another; the batch is the frontier's (``planner.path_batch`` edges per
    REACHABLE call). ``batch`` is accepted for the tree's signature and ignored."""

    def __init__(self, cfg: Config, model: HandModel, batch: int = 1):
        self.model = model
        self.E = int(cfg.planner.path_batch)
        self.batch = 1
        self._current: tuple[SearchTree, Frontier] | None = None
        # planner.path_fallback's tree, built at the first failure
        self._tree: Planner | None = None
        self._prefixes: list[Row] = []
        t0 = time.perf_counter()
        self._set(cfg)  # the object's path: its static check compiles here
        dummy = edge_batch(self.E, [], self.x0, self.R0, self.grasp.q)
        allowed = np.ones((self.E, len(self.modes)), bool)
        self._reach = reachable.lower(model, self.params, dummy, allowed).compile()
        node_margins(model, self.params, self.grasp.q, self.x0, self.R0)
        self._regrasp = None
        if self.cfg.planner.gaiting:
            self._regrasp = compile_regrasp(model, self.params, self.grasp.q, self.x0, self.R0)
        self.compile_s = time.perf_counter() - t0

    # -- the task --------------------------------------------------------------------------

    def _set(self, cfg: Config, params=None) -> None:
        task = task_from_config(cfg, self.model, params)
        if not task.grasp.feasible:
            raise JaxmanipError(
                f"{cfg.path}: the initial grasp cannot hold the object (see `jaxmanip grasp`)"
            )
        if cfg.planner.gaiting and self.model.n_fingers < 4:
            raise JaxmanipError(
                f"{cfg.path}: planner.gaiting = true needs a hand of four fingers or more "
                f"(this one has {self.model.n_fingers})"
            )
        self.task, self.cfg, self.params, self.grasp = task, task.cfg, task.params, task.grasp
        self.modes = np.array(self.params.modes)
        self._sliding_modes = np.any(self.modes == SLIDING, axis=1)  # (N,) a finger slides
        self.x0, self.R0, self.xg, self.Rg = task.x0, task.R0, task.xg, task.Rg
        self._rho_whole = float(self._rho(self.x0, self.R0, self.xg, self.Rg)[2])  # init -> goal
        n_max = math.ceil(180.0 / cfg.planner.path_step_deg) + 3
        self.path: ObjectPath = object_path(task, self.model, n_max)
        self._goal_grasp: dict | None = None

    def set_task(self, cfg: Config) -> None:
        """Plan another task with the programs already compiled (as
        :meth:`jaxmanip.planning.tree.Planner.set_task`). Host-side."""
        for key, a, b in zip(SHAPE_KEYS, shape_key(self.cfg), shape_key(cfg), strict=True):
            if a != b:
                raise JaxmanipError(
                    f"{cfg.path}: {key} = {b} differs from the compiled planner's {a}; "
                    "build a new planner"
                )
        self._set(cfg, params_from_config(cfg, self.model))
        if self._tree is not None:  # the tree after it plans the same task
            self._tree.set_task(cfg)

    def goal_grasp(self) -> dict:
        """Whether X_goal admits a static grasp (as :meth:`jaxmanip.planning.tree.Planner.goal_grasp`)."""
        if self._goal_grasp is None:
            from .goal import goal_grasp, summary

            self._goal_grasp = summary(goal_grasp(self.cfg, self.model, task=self.task), self.model)
        return self._goal_grasp

    # -- the search ------------------------------------------------------------------------

    def run(
        self,
        seeds: Iterable[int],
        on_done: Callable[[PlanResult], None] | None = None,
        on_step: Callable[[int, int], None] | None = None,
        explain: bool = True,
    ) -> list[PlanResult]:
        """The object-path search for every seed, one after another (the arguments and the
        result as :meth:`jaxmanip.planning.tree.Planner.run`'s). A seed's draws (the retries'
        jitter) come from ``numpy.random.default_rng(seed)`` alone. Host-side."""
        out = []
        for seed in seeds:
            r, tr = self._search(int(seed), on_step)
            if not r.success and r.stop != "capacity" and self.cfg.planner.path_fallback:
                r = self._tree_after(r, tr, on_step)
            if not r.success and explain:
                r.goal_grasp = self.goal_grasp()
            out.append(r)
            if on_done is not None:
                on_done(r)
        return out

    def _search(self, seed: int, on_step) -> tuple[PlanResult, SearchTree]:
        p = self.cfg.planner
        tr = SearchTree(
            seed, p.capacity, self.model.n_joints, owes_goal=False
        )  # the frontier decides
        self._prefixes = []  # failed edges' prefixes, tried in the next call
        fr = Frontier(p.path_beam, PER_LEVEL * p.path_beam,
                      self.model.n_fingers if p.gaiting else 0, p.regrasp_margin)  # fmt: skip
        self._current = (tr, fr)
        m0 = self._margin(self.grasp.q, self.x0, self.R0)
        tr.add_node(self.x0, self.R0, self.grasp.q, parent=-1, mode=-1, edge=None,
                    goal_parts=self._goal_parts(self.x0, self.R0), penalty=0.0)  # fmt: skip
        fr.add(PathState(0, 0.0, m0))
        rng = np.random.default_rng(seed)
        stop = ""
        while not tr.done:
            stop = self._stop(tr)
            chosen = fr.select() if not stop else []
            if not chosen:
                stop = stop or "frontier"
                break
            self._step(tr, fr, chosen, rng)
            if on_step is not None:
                on_step(1, 0)
        self._current = None
        r = PlanResult.of_search(tr, modes=self.modes, goal_pos=self.xg, goal_rot=self.Rg,
                                 compile_s=self.compile_s, stop=stop)  # fmt: skip
        r.path_search = self._account(tr, fr, r.success)
        return r, tr

    def _tree_after(self, r: PlanResult, tr: SearchTree, on_step) -> PlanResult:
        """``planner.path_fallback``: the tree (:class:`~jaxmanip.planning.tree.Planner`, one
        tree, built at the first failure and kept) goes on growing ``tr``, the failed search's
        tree (``r`` its result), with ``planner.max_iterations`` candidates of its own. Returns its
        result, the path search's account in it (``tree_after``: the candidates the tree drew
        and whether it planned)."""
        if self._tree is None:  # kept on the task by set_task from now on
            self._tree = Planner(self.cfg, self.model, batch=1)
            self.compile_s += self._tree.compile_s
        (out,) = self._tree.run([tr.seed], on_step=on_step, explain=False,
                                grown={tr.seed: tr})  # fmt: skip
        out.compile_s = self.compile_s
        drew = tr.candidates - tr.budget_from
        out.path_search = dict(r.path_search or {}, tree_after=dict(
            candidates=drew, success=out.success, stop=out.stop))  # fmt: skip
        return out

    def _stop(self, tr: SearchTree) -> str:
        if tr.full:
            return "capacity"
        if tr.candidates >= self.cfg.planner.max_iterations:
            return "max_iterations"
        return ""

    def _step(self, tr: SearchTree, fr: Frontier, chosen: list[PathState], rng) -> None:
        """One batched call: the prefixes owed (a quarter of the batch at most), up to
        :data:`RELOCATIONS_PER_CALL` relocations (their lookahead rows, a quarter of the batch
        each at most), the other chosen states' extensions sharing the rest."""
        moving = [s for s in chosen if fr.wants_regrasp(s)][:RELOCATIONS_PER_CALL]
        rows: list[Row] = [r for r in self._prefixes if fr.room(r.progress)][: self.E // 4]
        self._prefixes = []
        relocs = []
        for s in moving:
            s.regrasped = True
            reloc, look = self._relocation(tr, s, self.E // (2 * RELOCATIONS_PER_CALL))
            relocs.append(reloc)
            rows += look
        ext = [s for s in chosen if not fr.wants_regrasp(s) and s not in moving]
        ext = [s for s in ext if s.expansions < MAX_EXPANSIONS]
        free = self.E - len(rows)
        for j, s in enumerate(ext):
            share = free // len(ext) + (1 if j < free % len(ext) else 0)
            rows += self._variants(tr, fr, s, share, rng)
            s.expansions += 1
        if not rows:
            return
        batch = edge_batch(self.E, [(i, self._edge_row(tr, r)) for i, r in enumerate(rows)],
                           self.x0, self.R0, self.grasp.q)  # fmt: skip
        allowed = np.ones((self.E, len(self.modes)), bool)
        for i, r in enumerate(rows):
            if r.sliding:
                allowed[i] = self._sliding_modes
        answer = BatchAnswer.of(self._reach(self.model, self.params, batch, allowed))
        self._absorb(tr, fr, rows, answer)
        for reloc in relocs:
            self._decide(tr, fr, reloc, rows, answer)

    def _edge_row(self, tr: SearchTree, r: Row) -> EdgeRow:
        k = r.state.node
        q = tr.q[k] if r.q is None else r.q
        return EdgeRow(tr.pos[k], tr.rot[k], q, r.pos, r.rot, r.dT)

    # -- the rows of a call --------------------------------------------------------------------

    def _variants(self, tr: SearchTree, fr: Frontier, s: PathState, n: int, rng) -> list[Row]:
        """``n`` edges from state ``s`` toward its next waypoint t. On its first try: the
        waypoint, X_goal itself (the tree's line 6: a failed one leaves its prefix), the
        waypoint after t, a detour, the waypoint with the sliding modes only, in place with the
        sliding modes only (contacts re-centred), halfway, the waypoint in twice the duration.
        Then, and on a retry, random draws (:meth:`_draw`). A waypoint whose level of the
        frontier is full is passed over for the next, and no row ends at a full level."""
        W, dT = self.path, float(self.cfg.trajectory.dT)
        t = min(s.target, W.n)
        while t < W.n and not fr.room(float(t)):
            t += 1
        k = s.node
        rows: list[Row] = []
        if s.expansions == 0:
            rows.append(self._toward(tr, s, t, 1.0, dT))
            if t < W.n:
                rows.append(self._toward(tr, s, W.n, 1.0, dT))
            if t + 1 < W.n:
                rows.append(self._toward(tr, s, t + 1, 1.0, dT))
            rows += [self._detour(tr, s, 1, dT, rng), self._toward(tr, s, t, 1.0, dT, True)]
            if self._sliding_modes.any():
                rows.append(Row(s, tr.pos[k], tr.rot[k], dT, s.progress, False, sliding=True))
            rows += [self._toward(tr, s, t, 0.5, dT), self._toward(tr, s, t, 1.0, 2 * dT)]
        rows = [r for r in rows if r.goal or fr.room(r.progress)]
        draws = 0
        while len(rows) < n and draws < 4 * n:
            draws += 1
            r = self._draw(tr, s, t, rng)
            if r.goal or fr.room(r.progress):
                rows.append(r)
        return rows[:n]

    def _draw(self, tr: SearchTree, s: PathState, t: int, rng) -> Row:
        """A random edge from ``s`` (tries m): a detour (0.4), the waypoint t jittered by up to
        m x :data:`JITTER_DEG` and :data:`JITTER_M` (0.3; halfway toward X_goal, never
        jittered, when t is X_goal), in place with the sliding modes (0.1), or the waypoint
        (0.2); durations in [dT, 2 dT], the sliding modes only with probability 0.3."""
        W, dT, m = self.path, float(self.cfg.trajectory.dT), max(1, s.expansions)
        dur = dT * float(rng.uniform(1.0, 2.0))
        sliding = bool(rng.uniform() < 0.3) and bool(self._sliding_modes.any())
        u = float(rng.uniform())
        if u < 0.4:
            return self._detour(tr, s, m, dur, rng)
        if u < 0.7 and t == W.n:
            return self._toward(tr, s, t, float(rng.uniform(0.25, 0.75)), dur, sliding)
        if u < 0.7:
            pos, rot = self._jitter(W.pos[t], W.rot[t], m * JITTER_DEG, m * JITTER_M, rng)
            return Row(s, pos, rot, dur, self._progress(pos, rot), False, sliding=sliding)
        if u < 0.8 and self._sliding_modes.any():
            k = s.node
            return Row(s, tr.pos[k], tr.rot[k], dur, s.progress, False, sliding=True)
        return self._toward(tr, s, t, 1.0, dur, sliding)

    def _toward(self, tr, s: PathState, j: int, frac: float, dur: float, sliding=False) -> Row:
        """From ``s`` to waypoint j (``frac`` 1), or to the pose ``frac`` of the way there."""
        W = self.path
        if frac >= 1.0:
            return Row(s, W.pos[j], W.rot[j], dur, float(j), j == W.n, sliding=sliding)
        pos, rot = interpolate(tr.pos[s.node], tr.rot[s.node], W.pos[j], W.rot[j], frac)
        return Row(s, pos, rot, dur, self._progress(pos, rot), False, sliding=sliding)

    def _detour(self, tr, s: PathState, m: int, dur: float, rng) -> Row:
        """From ``s`` to a random pose around its own (turned by up to m x :data:`DETOUR_DEG`,
        shifted by up to :data:`DETOUR_M` per component): a new hand state to go on from, as
        the tree's random candidates give (its progress may fall)."""
        k = s.node
        pos, rot = self._jitter(tr.pos[k], tr.rot[k], min(m * DETOUR_DEG, 90.0), DETOUR_M, rng)
        return Row(s, pos, rot, dur, self._progress(pos, rot), False)

    @staticmethod
    def _jitter(pos, rot, deg: float, metres: float, rng):
        """(pos, rot) turned about a random axis by up to ``deg`` and shifted by up to
        ``metres`` per component, uniformly."""
        axis = rng.normal(size=3)
        turn = np.asarray(geometry.so3_exp(np.radians(deg * rng.uniform()) * axis
                                           / np.linalg.norm(axis)))  # fmt: skip
        return np.asarray(pos) + rng.uniform(-1.0, 1.0, 3) * metres, turn @ np.asarray(rot)

    def _relocation(self, tr: SearchTree, s: PathState, n: int) -> tuple[Relocation, list[Row]]:
        """The regrasp kernel at state ``s`` (every finger tried as the lifted one) and the
        lookahead rows of its feasible touchdowns (at most ``n``, the cheapest candidate of
        each): an edge from the touchdown's posture toward ``s``'s next waypoint."""
        k, dT = s.node, np.float64(self.cfg.trajectory.dT)
        starts = touchdown_starts(self.model, tr.q[k], self.grasp.q)
        assert self._regrasp is not None
        res = self._regrasp(self.model, self.params, tr.q[k], tr.pos[k], tr.rot[k], dT, starts,
                            lift_heights(self.params.radii), self._allowed_fingers(s), np.int32(-1))  # fmt: skip
        reloc = Relocation(s, res, RegraspTry.of(k, res))
        feasible = np.nonzero(np.asarray(res.feasible))[0]
        cost, td = np.asarray(res.cost), np.asarray(res.touchdown)
        best: dict[int, int] = {}
        for c in feasible[np.argsort(cost[feasible], kind="stable")]:
            best.setdefault(int(td[c]), int(c))
        t = min(s.target, self.path.n)
        W, q_td = self.path, np.asarray(res.touchdown_q)
        rows = [Row(s, W.pos[t], W.rot[t], float(dT), float(t), t == W.n, look=c, q=q_td[d])
                for d, c in list(best.items())[:n]]  # fmt: skip
        return reloc, rows

    # -- the answers ---------------------------------------------------------------------------

    def _absorb(self, tr: SearchTree, fr: Frontier, rows: list[Row], answer: BatchAnswer):
        """Log every extension row; a reachable one becomes a state (or, to X_goal, ends the
        search with the cheapest such edge)."""
        goal: tuple[float, int] | None = None
        for i, r in enumerate(rows):
            if r.look >= 0:
                continue
            ok = self._log(tr, r, answer, i)
            if not ok:
                self._prefix(tr, r, answer, i)
                continue
            if r.goal:
                if goal is None or answer.cost[i] < goal[0]:
                    goal = (float(answer.cost[i]), i)
            else:
                self._child(tr, fr, r, answer, i, parent=r.state.node)
        if goal is not None and not tr.done:
            i = goal[1]
            tr.reach_goal(rows[i].state.node, answer.path_edge(i, self.modes, rows[i].dT))

    def _prefix(self, tr: SearchTree, r: Row, answer: BatchAnswer, i: int) -> None:
        """A failed row's feasible prefix (as the tree's partial extension, docs/search.md): the
        edge from the same state to the object pose at the last sample any mode passed, when
        that covers at least :data:`PREFIX` of the edge, queued for the next call (prefixes of
        prefixes are not)."""
        T = self.cfg.trajectory.steps
        last = int(answer.first_fail[i].max()) - 1
        if r.partial or last < max(1, PREFIX * (T - 1)) or last >= T - 1:
            return
        pos, rot = answer.object_pos[i, last], answer.object_rot[i, last]
        progress = self._progress(pos, rot)
        self._prefixes.append(Row(r.state, pos, rot, r.dT, progress, False, partial=True))

    def _log(self, tr: SearchTree, r: Row, answer: BatchAnswer, i: int, near=None) -> bool:
        kind = EdgeKind.PARTIAL if r.partial else EdgeKind.GOAL if r.goal else EdgeKind.WAYPOINT
        e = SearchEdge(kind=kind, near=r.state.node if near is None else near, pos=r.pos,
                       rot=r.rot, dT=r.dT, goal_parts=self._goal_parts(r.pos, r.rot),
                       draw=tr.candidates)  # fmt: skip
        ok = bool(answer.ok[i])
        tr.log_edge(EdgeTry.of(e, ok, answer.reason[i].copy(), answer.first_fail[i].copy()))
        return ok

    def _child(self, tr, fr: Frontier, r: Row, answer: BatchAnswer, i: int, parent: int):
        """Row ``i``'s reachable edge from node ``parent`` as a new state (unless its level is
        full or the tree is); inside ``planner.goal_tolerance`` it ends the search."""
        if tr.full or not fr.room(r.progress):
            return
        q = answer.q_B[i]
        parts = self._goal_parts(r.pos, r.rot)
        node = tr.add_node(r.pos, r.rot, q, parent=parent, mode=int(answer.best[i]),
                           edge=answer.path_edge(i, self.modes, r.dT), goal_parts=parts,
                           penalty=0.0)  # fmt: skip
        r.state.children += 1
        fr.add(PathState(node, r.progress, self._margin(q, r.pos, r.rot)))
        mm, deg = self.cfg.planner.goal_tolerance
        if (mm > 0 or deg > 0) and bool(inside(parts, 1e-3 * mm, deg)):
            tr.reach_goal_region(node)

    def _decide(self, tr, fr: Frontier, reloc: Relocation, rows: list[Row], answer: BatchAnswer):
        """Choose the relocation by its lookahead: the touchdown whose edge gets furthest toward
        the next waypoint (reached, else its latest first failing step), ties by the touchdown's
        margin; kept when its edge was reached or the margin rises. The regrasp edge becomes a
        node at the state's pose, its lookahead edge (when reached) a state after it."""
        s, res = reloc.state, reloc.res
        looks = [(i, r) for i, r in enumerate(rows) if r.look >= 0 and r.state is s]
        if not looks:
            tr.log_edge(reloc.tried)
            return
        T = self.cfg.trajectory.steps
        margin = np.asarray(res.margin)
        reach = [float(T + 1 if answer.ok[i] else answer.first_fail[i].max()) for i, _ in looks]
        j = max(range(len(looks)), key=lambda j: (reach[j], margin[looks[j][1].look]))
        i, r = looks[j]
        if not answer.ok[i] and margin[r.look] <= s.margin:
            for i2, r2 in looks:
                self._log(tr, r2, answer, i2)
            tr.log_edge(reloc.tried)
            return
        if int(res.best) != r.look:
            assert self._regrasp is not None
            res = self._regrasp(self.model, self.params, tr.q[s.node], tr.pos[s.node],
                                tr.rot[s.node], np.float64(self.cfg.trajectory.dT),
                                touchdown_starts(self.model, tr.q[s.node], self.grasp.q),
                                lift_heights(self.params.radii), self._allowed_fingers(s),
                                np.int32(r.look))  # fmt: skip
        node = self._relocate(tr, fr, s, res)
        tr.log_edge(dataclasses.replace(reloc.tried, finger=int(np.asarray(res.finger)[r.look]),
                                        node=node))  # fmt: skip
        for i2, r2 in looks:
            self._log(tr, r2, answer, i2, near=node if i2 == i else None)
        same = r.q is not None and np.allclose(np.asarray(res.q_B), r.q, atol=1e-12)
        if answer.ok[i] and same and not r.goal:
            self._child(tr, fr, r, answer, i, parent=node)
        elif answer.ok[i] and same:
            tr.reach_goal(node, answer.path_edge(i, self.modes, r.dT))

    def _allowed_fingers(self, s: PathState) -> np.ndarray:
        """(F,) bool: the fingers a relocation at ``s`` may lift (not those its chain moved)."""
        return np.array([f not in s.lifted for f in range(self.model.n_fingers)])

    def _relocate(self, tr: SearchTree, fr: Frontier, s: PathState, res) -> int:
        """The kernel's chosen regrasp edge at state ``s`` as a node and a state at its pose."""
        k, F, N = s.node, self.model.n_fingers, len(self.modes)
        f = int(np.asarray(res.finger)[int(res.best)])
        arrays = {key: np.asarray(getattr(res, key))[None] for key in REACH_EDGE_KEYS}
        q = np.asarray(res.q_B)
        dT = float(self.cfg.trajectory.dT)
        node = tr.add_node(tr.pos[k], tr.rot[k], q, parent=k, mode=N + f,
                           edge=PathEdge.from_reach(arrays, 0, lifted_mode(F, f), dT),
                           goal_parts=tr.goal_parts[k], penalty=0.0)  # fmt: skip
        fr.add(PathState(node, s.progress, self._margin(q, tr.pos[k], tr.rot[k]),
                         lifted=s.lifted | {f}), relocation=True)  # fmt: skip
        return node

    # -- numbers -------------------------------------------------------------------------------

    def _rho(self, pos_a, rot_a, pos_b, rot_b) -> np.ndarray:
        """(distance [m], angle [rad], rho of eq. 12) between two poses, in numpy."""
        t = self.cfg.planner
        dist = float(np.linalg.norm(np.asarray(pos_b) - np.asarray(pos_a)))
        c = (np.trace(np.asarray(rot_a).T @ np.asarray(rot_b)) - 1.0) / 2.0
        ang = float(np.arccos(np.clip(c, -1.0, 1.0)))
        return np.array([dist, ang, t.w_p * dist + t.w_phi * ang])

    def _goal_parts(self, pos, rot) -> np.ndarray:
        return self._rho(pos, rot, self.xg, self.Rg)

    def _progress(self, pos, rot) -> float:
        """A pose's progress along the object's path in waypoints: n (1 - rho to X_goal / rho
        from X_init to X_goal), at least 0; on the geodesic exactly the waypoint's index (rho
        falls linearly along it), off it a measure of how near X_goal the pose is."""
        left = self._goal_parts(pos, rot)[2] / max(self._rho_whole, 1e-12)
        return max(0.0, self.path.n * (1.0 - left))

    def _margin(self, q, pos, rot) -> float:
        mq, mp = node_margins(self.model, self.params, q, pos, rot)
        return float(min(mq, mp))

    def _account(self, tr: SearchTree, fr: Frontier, success: bool) -> dict:
        """The search's account (``PlanResult.path_search``): the object's path, the progress
        reached and, on failure, where the frontier died and why (the latest first failing
        check of each edge tried from the furthest states)."""
        reached = float(self.path.n) if success else fr.best_progress
        out = dict(self.path.summary(), reached=round(reached, 3),
                   relocations_tried=sum(isinstance(e, RegraspTry) for e in tr.log))  # fmt: skip
        if success:
            return out
        far = {s.node for s in fr.furthest()}
        target = min(self.path.n, min(s.target for s in fr.furthest()))
        why: dict[str, int] = {}
        for e in tr.log:
            if isinstance(e, EdgeTry) and e.near in far:
                tried = e.reason != Reason.NOT_ALLOWED
                if not tried.any():
                    continue
                m = int(np.argmax(np.where(tried, e.first_fail, -1)))
                name = REASON_NAMES.get(int(e.reason[m]), str(int(e.reason[m])))
                why[name] = why.get(name, 0) + 1
        out["died_before"] = dict(waypoint=int(target),
                                  angle_deg=float(self.path.angle_deg[target]), reasons=why)  # fmt: skip
        return out

    def live(self) -> list[dict]:
        """The search growing now (call from ``on_step``): as
        :meth:`jaxmanip.planning.tree.Planner.live`, with ``waypoint`` (the progress reached)
        and ``waypoints`` (n). Host-side."""
        if self._current is None:
            return []
        tr, fr = self._current
        return [dict(seed=tr.seed, candidates=tr.candidates, subgoals=tr.n - 1,
                     elapsed_s=time.perf_counter() - tr.started,
                     waypoint=fr.best_progress, waypoints=self.path.n)]  # fmt: skip
