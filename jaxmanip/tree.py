"""EXTEND_RANDOM_TREE: the global planner (paper Fig. 4), many seeds in lockstep.

A thin host loop. Each live tree contributes one edge per iteration to ONE batched
:func:`~jaxmanip.local_planner.reachable` call: its first edge is X_init -> X_goal (Fig. 4 line 1);
after that, a candidate edge X_near -> X_rand (lines 2-4), and right after a candidate became
a subgoal, the edge X_rand -> X_goal (line 6). Finished trees drop out and their slots take the
next seeds; empty slots carry a masked dummy edge, so the batch shape (and the compiled
program) never changes. Every random draw of a seed comes from ``fold_in(PRNGKey(seed),
candidate_index)``, so a seed's plan does not depend on which seeds share its batch.

Trees live in fixed-capacity arrays (``planner.capacity`` nodes); the nearest neighbour is a
vectorised reduction of rho (eq. 12) over them. The hand state reached at a subgoal is stored
with it, so the next edge starts from it and modes can switch at subgoals.

Beyond the paper, each an option of ``[planner]`` whose default is the paper's algorithm:
``steer_step`` (RRT-style: the edge goes from X_near toward X_rand by at most that rho, and the
pose reached becomes the subgoal), ``goal_bias`` (a candidate is X_goal itself with that
probability), ``sampling = "geodesic"`` (orientations about a random point of the init -> goal
geodesic rather than about R_init) and ``connect_radius`` (X_new -> X_goal is tried only from
subgoals within that rho of the goal). Every run also says why it stopped and, when it failed,
why (:meth:`PlanResult.diagnosis`): the rejection reasons per stage and mode, and how close the
tree came to the goal.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import geometry
from ._pytree import pytree_dataclass
from .config import SHAPE_KEYS, Config, shape_key
from .contact import mode_name
from .errors import JaxmanipError
from .grasp import goal_pose, initial_grasp, initial_pose, resolve_task
from .hand import HandModel
from .local_planner import EDGE_KEYS, REASON_NAMES, Edge, reachable
from .params import params_from_config

STOP_REASONS = {
    "goal": "the goal was reached",
    "max_iterations": "planner.max_iterations candidates were tried",
    "capacity": "the tree is full (planner.capacity nodes)",
}
STAGES = ("near -> rand", "-> goal")  # candidate edges; edges to X_goal (Fig. 4 lines 1, 6)


@dataclasses.dataclass
class Candidate:
    """A sampled X_rand and what REACHABLE said about the edge X_near -> X_rand (with
    ``planner.steer_step``, the pose tried is the steered one, ``pos``/``rot``)."""

    pos: np.ndarray  # (3,)
    rot: np.ndarray  # (3, 3)
    near: int  # tree node it was tried from
    reachable: bool
    reason: np.ndarray  # (N,) per-mode Reason codes
    first_fail: np.ndarray  # (N,) first failing step per mode (T when none)
    to_goal: bool = False  # the candidate was X_goal itself (goal_bias), reached in this edge


@dataclasses.dataclass
class GoalTry:
    """An edge tried to X_goal (from X_init, a new subgoal, or a goal-biased candidate)."""

    node: int
    reachable: bool
    reason: np.ndarray  # (N,)
    first_fail: np.ndarray  # (N,)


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
    stop: str = "goal"  # a key of STOP_REASONS
    goal_log: list = dataclasses.field(default_factory=list)  # GoalTry, in order
    closest: dict = dataclasses.field(default_factory=dict)  # the node nearest to X_goal
    goal_grasp: dict | None = None  # jaxmanip.goal's static check, attached on failure

    @property
    def mode_sequence(self) -> list[str]:
        """The chosen mode of each edge of the path (OPTIMAL_CM, Fig. 5), e.g. "RRR"."""
        return [mode_name(e["mode"]) for e in self.path]

    @property
    def edges(self) -> int:
        """Edges of the path (0 when it failed)."""
        return len(self.path)

    @property
    def switches(self) -> int:
        """Mode changes between consecutive edges of the path (compare Table II's
        "Switching", which appears to count every edge boundary)."""
        seq = self.mode_sequence
        return sum(a != b for a, b in zip(seq[:-1], seq[1:], strict=True))

    @property
    def ratio(self) -> float:
        """Candidates (X_rand) per subgoal (X_i), Table II's ratio; inf without subgoals."""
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
            stop=self.stop,
        )

    def rejections(self) -> dict:
        """Per stage (:data:`STAGES`) and mode name, how many edges ended with each reason
        (``{"near -> rand": {"RRR": {"ok": 3, "joint limit": 12, ...}, ...}, "-> goal": ...}``);
        every mode of every edge tried is counted once, at its first failing step."""
        out: dict[str, dict[str, dict[str, int]]] = {
            st: {mode_name(m): {} for m in self.modes} for st in STAGES
        }
        for stage, log in ((STAGES[0], self.candidate_log), (STAGES[1], self.goal_log)):
            for c in log:
                stage_c = STAGES[1] if getattr(c, "to_goal", False) else stage
                for m, r in zip(self.modes, c.reason, strict=True):
                    h = out[stage_c][mode_name(m)]
                    name = REASON_NAMES.get(int(r), str(int(r)))
                    h[name] = h.get(name, 0) + 1
        return out

    def diagnosis(self) -> dict:
        """Why the run stopped and what stood in its way, as plain values: ``stop`` (a key of
        :data:`STOP_REASONS`), ``rejections`` (:meth:`rejections`), ``closest`` (the tree node
        nearest to X_goal by rho, eq. 12: ``node``, ``rho``, ``distance_m``, ``angle_deg``),
        ``goal_edges`` (edges tried to the goal) and, on failure, ``goal_grasp`` (whether X_goal
        admits a static grasp, :func:`jaxmanip.goal.goal_grasp`)."""
        d = dict(
            stop=self.stop,
            rejections=self.rejections(),
            closest=dict(self.closest),
            goal_edges=len(self.goal_log) + sum(c.to_goal for c in self.candidate_log),
        )
        if self.goal_grasp is not None:
            d["goal_grasp"] = self.goal_grasp
        return d

    def record(self) -> dict:
        """A sweep's JSON record: the counts, and the diagnosis."""
        return {**self.counts(), "diagnosis": self.diagnosis()}


class _Tree:
    """Per-seed state of the host loop."""

    def __init__(
        self,
        seed: int,
        capacity: int,
        x0: np.ndarray,
        R0: np.ndarray,
        q0: np.ndarray,
        J: int,
        parts0: np.ndarray,
    ) -> None:
        self.seed = int(seed)
        self.pos = np.zeros((capacity, 3))
        self.rot = np.zeros((capacity, 3, 3))
        self.q = np.zeros((capacity, J))
        self.parent = -np.ones(capacity, dtype=np.int64)
        self.mode = -np.ones(capacity, dtype=np.int64)
        self.pos[0], self.rot[0], self.q[0] = x0, R0, q0
        # each node's distance [m], angle [rad] and rho (eq. 12, geometry.rho) to X_goal
        self.goal_parts = np.zeros((capacity, 3))
        self.goal_parts[0] = parts0
        self.goal_blocked = np.zeros(capacity, bool)  # nodes already extended toward X_goal
        self.current_goal_biased = False
        self.n = 1
        self.edge_traj: dict[int, dict] = {}  # node -> trajectories of the edge into it
        self.candidates = 0
        self.iterations = 0
        self.pending_goal: int | None = 0  # Fig. 4 line 1: try X_init -> X_goal first
        self.goal_edge: dict | None = None
        self.goal_from: int | None = None
        self.log: list[Candidate] = []
        self.goal_log: list[GoalTry] = []
        self.started = time.perf_counter()
        # what this slot's edge is: ("goal", node) or
        # ("cand", near, pos, rot, dT, to_goal, goal_parts); None before the first
        self.current: tuple[Any, ...] | None = None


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
    traced kernels they feed (:func:`jaxmanip.geometry.rho`, ...) are typed for the latter.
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


def search_task(cfg: Config) -> SearchTask:
    """The :class:`SearchTask` of a resolved config: numpy float64 () / (3,) / (3, 3) arrays
    and bools (the sampling ball and options of Fig. 4 lines 2-3, rho's weights of eq. 12).
    Host-side."""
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


def sample_candidate(seed, index, task: SearchTask):
    """X_rand for candidate ``index`` of a seed, its dT, and whether it is to be X_goal
    itself (goal bias; :func:`nearest_and_steer` puts the goal in its place).

    Keys: ``key = fold_in(PRNGKey(seed), index)``; the pose from ``key`` (paper sampling,
    :func:`geometry.sample_subgoal`), dT from ``fold_in(key, 7)``, the goal-bias draw from
    ``fold_in(key, 13)``, the geodesic point from ``fold_in(key, 11)``: with the default
    options the draws are the paper's alone. Shapes: ``seed, index () int -> (pos (3,),
    rot (3, 3), dT (), to_goal () bool)``, floats of ``task``'s dtype. Fig. 4 line 2
    (RANDOM_STATE).

    Traceable, not jitted here: :class:`Planner` jits and vmaps it over the trees of a batch.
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
    to_goal = jax.random.uniform(jax.random.fold_in(key, 13), (), dtype=dt) < task.goal_bias
    return pos, rot, jnp.where(task.random_dT, dT, task.dT), to_goal


def nearest_and_steer(
    nodes_pos, nodes_rot, n, pos, rot, task: SearchTask, to_goal=False, blocked=None
):
    """X_near and the pose the edge goes to, for the candidate X_rand = (pos, rot).

    ``to_goal`` (goal bias): X_rand is X_goal instead, and X_near the node nearest to it
    among those not ``blocked`` (P,) bool (already extended toward the goal); when every node
    is blocked the candidate stays the random one. X_near is the node of least rho to X_rand
    (eq. 12) among the first ``n``. The edge goes to X_rand or, with ``steer_step > 0`` and
    X_rand farther than that, to the point of the X_near -> X_rand edge (straight line,
    geodesic rotation: the trajectory of eqs. 13-14) at rho = steer_step from X_near.

    Shapes: ``nodes_pos (P, 3), nodes_rot (P, 3, 3), n () int, pos (3,), rot (3, 3) ->
    (near () int, pos (3,), rot (3, 3), goal () bool: the candidate is X_goal, reached ()
    bool: the target is the candidate itself, to_goal (3,): the target's distance [m],
    angle [rad] and rho (eq. 12) to X_goal)``.

    Traceable, not jitted here: :class:`Planner` jits and vmaps it over the trees of a batch
    (one call per batched iteration, compiled once at the fixed capacity P).
    """
    n = jnp.asarray(n)
    live = jnp.arange(nodes_pos.shape[0], dtype=n.dtype) < n
    if blocked is not None:
        goal = to_goal & jnp.any(live & ~blocked)
        live = live & ~(blocked & goal)
    else:
        goal = jnp.asarray(to_goal, bool)
    pos, rot = jnp.where(goal, task.xg, pos), jnp.where(goal, task.Rg, rot)
    r = geometry.rho(nodes_pos, nodes_rot, pos, rot, task.w_p, task.w_phi)
    r = jnp.where(live, r, jnp.inf)
    near = jnp.argmin(r)
    d = r[near]
    reached = (task.steer_step <= 0) | (d <= task.steer_step)
    frac = jnp.where(reached, 1.0, task.steer_step / jnp.where(reached, 1.0, d))
    pA, RA = nodes_pos[near], nodes_rot[near]
    p_new = jnp.where(reached, pos, pA + frac * (pos - pA))
    R_new = jnp.where(reached, rot, RA @ geometry.so3_exp(frac * geometry.so3_log(RA.T @ rot)))
    to_goal = jnp.stack(
        [
            jnp.linalg.norm(p_new - task.xg),
            geometry.rotation_angle(R_new, task.Rg),
            geometry.rho(p_new, R_new, task.xg, task.Rg, task.w_p, task.w_phi),
        ]
    )
    return near.astype(jnp.int32), p_new, R_new, goal, reached, to_goal


def _rho_parts(dist, angle, rho) -> dict:
    """A node's (distance [m], angle [rad], rho) to X_goal as plain values."""
    return dict(rho=float(rho), distance_m=float(dist), angle_deg=math.degrees(float(angle)))


class Planner:
    """EXTEND_RANDOM_TREE (paper Fig. 4) for one config: compiled once, reused for every seed
    and batch, and for every task that differs only in traced numbers (:meth:`set_task`).

    Host-side: a Python loop over batched iterations that calls three programs compiled here,
    each with fixed shapes (``batch`` trees of ``planner.capacity`` nodes): the candidate
    sampler (:func:`sample_candidate`), the nearest-node search (:func:`nearest_and_steer`,
    rho of eq. 12 by :func:`jaxmanip.geometry.rho`) and REACHABLE
    (:func:`jaxmanip.local_planner.reachable`, Fig. 5) on ``batch`` edges.
    """

    def __init__(self, cfg: Config, model: HandModel, batch: int = 1):
        """Compile the planner for ``cfg`` (its task resolved) and the hand ``model``;
        ``batch``: trees grown in lockstep (the leading axis of every compiled call).
        ``compile_s`` holds the compile time [s]. Raises JaxmanipError when the initial grasp
        cannot hold the object. Host-side."""
        self.model, self.batch = model, int(batch)
        self._goal_grasp: dict | None = None
        self._set(cfg)
        self._sampler = jax.jit(jax.vmap(sample_candidate, in_axes=(0, 0, None)))
        self._select = jax.jit(jax.vmap(nearest_and_steer, in_axes=(0, 0, 0, 0, 0, None, 0, 0)))
        t0 = time.perf_counter()
        dummy = self._dummy_edges()
        self._reach = reachable.lower(model, self.params, dummy).compile()
        B, cap = self.batch, self.cfg.planner.capacity
        i32 = jnp.zeros(B, jnp.int32)
        self._sampler_c = self._sampler.lower(i32, i32, self.task).compile()
        self._select_c = self._select.lower(
            jnp.zeros((B, cap, 3)), jnp.zeros((B, cap, 3, 3)), i32, jnp.zeros((B, 3)),
            jnp.zeros((B, 3, 3)), self.task, jnp.zeros(B, bool), jnp.zeros((B, cap), bool),
        ).compile()  # fmt: skip
        self.compile_s = time.perf_counter() - t0

    def _set(self, cfg: Config) -> None:
        cfg = resolve_task(cfg, self.model)
        params = params_from_config(cfg, self.model)
        grasp = initial_grasp(cfg, self.model)
        if not grasp.feasible:
            raise JaxmanipError(
                f"{cfg.path}: the initial grasp cannot hold the object (see `jaxmanip grasp`)"
            )
        self.cfg, self.params, self.grasp = cfg, params, grasp
        self.task = search_task(cfg)
        self.modes = np.array(params.modes)
        t = self.task
        # the host's poses: search_task's numpy arrays themselves (np.asarray copies nothing)
        self.x0, self.R0, self.xg, self.Rg = (np.asarray(a) for a in (t.x0, t.R0, t.xg, t.Rg))
        self._goal_grasp = None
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
        self._set(cfg)

    def goal_grasp(self) -> dict:
        """Whether X_goal admits a static grasp: :func:`jaxmanip.goal.summary` of
        :func:`jaxmanip.goal.goal_grasp` (a JSON-ready dict), cached per task. Host-side."""
        if self._goal_grasp is None:
            from .goal import goal_grasp, summary

            self._goal_grasp = summary(goal_grasp(self.cfg, self.model, self.params), self.model)
        return self._goal_grasp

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

    def run(
        self,
        seeds: Iterable[int],
        on_done: Callable[[PlanResult], None] | None = None,
        on_step: Callable[[int, int], None] | None = None,
        explain: bool = True,
    ) -> list[PlanResult]:
        """EXTEND_RANDOM_TREE (Fig. 4) for every seed, ``batch`` trees at a time in lockstep.

        Args:
          seeds: int seeds (each tree's draws depend on its seed alone); on_done(result):
          called as each seed finishes (in finishing order); on_step(live, queued): after
          every batched call (ints: trees growing, seeds waiting); explain: attach the goal's
          static-grasp check (:meth:`goal_grasp`) to failed runs.
        Returns:
          a :class:`PlanResult` per seed, in seed order (numpy float64 arrays).

        Host-side: one call of each compiled program per batched iteration.
        """
        cfg, B = self.cfg, self.batch
        queue = [int(s) for s in seeds]
        order = list(queue)
        queue.reverse()
        slots: list[_Tree | None] = [None] * B
        self._slots = slots  # for live()
        results: dict[int, PlanResult] = {}
        J = self.model.n_joints
        cap = cfg.planner.capacity
        radius = cfg.planner.connect_radius
        task_dev = jax.device_put(self.task)
        while True:
            for i in range(B):
                if slots[i] is None and queue:
                    slots[i] = _Tree(
                        queue.pop(), cap, self.x0, self.R0, self.grasp.q, J, self._init_parts
                    )
            live = [(i, tr) for i, tr in enumerate(slots) if tr is not None]  # (slot, tree)
            if not live:
                break
            # sample candidates for the slots that need one (one vectorised call)
            seeds_arr = np.zeros(B, np.int32)
            idx_arr = np.zeros(B, np.int32)
            n_arr = np.ones(B, np.int32)
            for i, tr in live:
                seeds_arr[i] = tr.seed
                idx_arr[i] = tr.candidates
                n_arr[i] = tr.n
            spos, srot, sdT, sbias = self._sampler_c(seeds_arr, idx_arr, task_dev)
            tree_pos = np.stack([tr.pos if tr is not None else np.zeros((cap, 3)) for tr in slots])
            tree_rot = np.stack(
                [tr.rot if tr is not None else np.zeros((cap, 3, 3)) for tr in slots]
            )
            sdT = np.asarray(sdT)
            # a goal-biased candidate extends the nearest node toward X_goal not extended so
            # before: from the same node, the same edge would give the same verdict again
            blocked = np.zeros((B, cap), bool)
            for i, tr in live:
                blocked[i] = tr.goal_blocked
            near_a, tpos, trot, sgoal, treached, tgoal = (
                np.asarray(a)
                for a in self._select_c(
                    tree_pos,
                    tree_rot,
                    n_arr,
                    spos,
                    srot,
                    task_dev,
                    sbias,
                    blocked,
                )
            )
            pA = np.broadcast_to(self.x0, (B, 3)).copy()
            RA = np.broadcast_to(self.R0, (B, 3, 3)).copy()
            pB, RB = pA.copy(), RA.copy()
            qA = np.broadcast_to(self.grasp.q, (B, J)).copy()
            dT = np.full(B, cfg.trajectory.dT)
            for i, tr in live:
                if tr.pending_goal is not None:
                    k = tr.pending_goal
                    tr.current = ("goal", k)
                    pA[i], RA[i], qA[i] = tr.pos[k], tr.rot[k], tr.q[k]
                    pB[i], RB[i] = self.xg, self.Rg
                    dT[i] = cfg.trajectory.dT if k == 0 or not cfg.trajectory.random_dT else sdT[i]
                else:
                    near = int(near_a[i])
                    to_goal = bool(sgoal[i] and treached[i])
                    tr.current = ("cand", near, tpos[i], trot[i], float(sdT[i]), to_goal, tgoal[i])
                    tr.current_goal_biased = bool(sgoal[i])
                    tr.candidates += 1
                    pA[i], RA[i], qA[i] = tr.pos[near], tr.rot[near], tr.q[near]
                    pB[i], RB[i], dT[i] = tpos[i], trot[i], sdT[i]
            # numpy straight into the compiled programs: jnp.asarray would stage each array
            # through an eagerly compiled identity (one compilation per shape in the first
            # call), and jax.device_put costs ~0.1 ms a call here, ~10x the compiled call's
            # own transfer (measured; issue 15)
            fields: dict[str, Any] = dict(p_A=pA, R_A=RA, p_B=pB, R_B=RB, q_A=qA, dT=dT)
            edges = Edge(**fields)
            res = self._reach(self.model, self.params, edges)
            ok = np.asarray(res.reachable)
            best = np.asarray(res.best)
            reason, first_fail = np.asarray(res.reason), np.asarray(res.first_fail)
            for i, tr in live:
                tr.iterations += 1
                current = tr.current
                if current is None:  # set for every live tree above
                    raise RuntimeError(f"seed {tr.seed}: no edge in flight (planner bug)")
                kind = current[0]
                if kind == "goal":
                    k = current[1]
                    tr.pending_goal = None
                    step = cfg.planner.steer_step
                    if step <= 0 or tr.goal_parts[k, 2] <= step:
                        tr.goal_blocked[k] = True  # a goal-biased extension is this edge
                    tr.goal_log.append(
                        GoalTry(k, bool(ok[i]), reason[i].copy(), first_fail[i].copy())
                    )
                    if ok[i]:
                        tr.goal_edge = self._edge_dict(res, i, best[i], dT[i])
                        tr.goal_from = k
                else:
                    _, near, pos, rot, edT, to_goal, parts = current
                    if tr.current_goal_biased:
                        tr.goal_blocked[near] = True
                    tr.log.append(
                        Candidate(
                            pos=pos.copy(),
                            rot=rot.copy(),
                            near=near,
                            reachable=bool(ok[i]),
                            reason=reason[i].copy(),
                            first_fail=first_fail[i].copy(),
                            to_goal=to_goal,
                        )
                    )
                    if ok[i] and to_goal:  # the edge went to X_goal itself
                        tr.goal_edge = self._edge_dict(res, i, best[i], edT)
                        tr.goal_from = near
                    elif ok[i] and tr.n < cap:
                        k = tr.n
                        tr.pos[k], tr.rot[k] = pos, rot
                        tr.q[k] = np.asarray(res.q_B)[i]
                        tr.parent[k], tr.mode[k] = near, best[i]
                        tr.edge_traj[k] = self._edge_dict(res, i, best[i], edT)
                        tr.goal_parts[k] = parts
                        tr.n += 1
                        if radius <= 0 or parts[2] <= radius:
                            tr.pending_goal = k  # Fig. 4 line 6, in the next batched call
                done = (
                    tr.goal_edge is not None
                    or (tr.pending_goal is None and tr.candidates >= cfg.planner.max_iterations)
                    or (tr.pending_goal is None and tr.n >= cap)
                )
                if done:
                    r = self._result(tr)
                    if not r.success and explain:
                        r.goal_grasp = self.goal_grasp()
                    results[tr.seed] = r
                    slots[i] = None
                    if on_done is not None:
                        on_done(r)
            if on_step is not None:
                on_step(sum(s is not None for s in slots), len(queue))
        return [results[s] for s in order]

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
            for tr in getattr(self, "_slots", [])
            if tr is not None
        ]

    def _edge_dict(self, res, i, best, dT):
        # index on the host (indexing the device array compiles eager slices); a copy, not a
        # view that would keep the whole batch alive
        d = {k: np.asarray(getattr(res, k))[i].copy() for k in EDGE_KEYS}
        d["mode"] = self.modes[int(best)].copy()
        d["dT"] = float(dT)
        return d

    def _closest(self, tr: _Tree) -> dict:
        """The tree node nearest to X_goal by rho (eq. 12), with rho's parts."""
        parts = tr.goal_parts[: tr.n]
        k = int(np.argmin(parts[:, 2]))
        return dict(node=k, **_rho_parts(*parts[k]))

    def _result(self, tr: _Tree) -> PlanResult:
        path: list[dict] = []
        nodes: list[int] = []
        goal_edge = tr.goal_edge
        success = goal_edge is not None
        if goal_edge is not None:
            k = tr.goal_from
            if k is None:  # set with goal_edge
                raise RuntimeError(f"seed {tr.seed}: a goal edge from no node (planner bug)")
            while k > 0:
                nodes.append(k)
                k = int(tr.parent[k])
            nodes.append(0)
            nodes.reverse()
            path = [tr.edge_traj[k] for k in nodes[1:]] + [goal_edge]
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
            stop=(
                "goal"
                if success
                else ("capacity" if tr.n >= self.cfg.planner.capacity else "max_iterations")
            ),
            goal_log=tr.goal_log,
            closest=self._closest(tr),
        )


def plan(
    cfg: Config, model: HandModel, seeds: Iterable[int] = (0,), batch: int | None = None, **kw
) -> list[PlanResult]:
    """Plan each seed (Python API): ``Planner(cfg, model, batch).run(seeds, **kw)``,
    EXTEND_RANDOM_TREE of Fig. 4. ``batch`` trees grow in lockstep (default: all seeds); ``kw``: those of
    :meth:`Planner.run`. Returns a :class:`PlanResult` per seed, in seed order. Host-side
    (compiles the planner on each call; keep a :class:`Planner` to plan again)."""
    seeds = list(seeds)
    planner = Planner(cfg, model, batch=batch or len(seeds))
    return planner.run(seeds, **kw)
