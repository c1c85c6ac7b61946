"""EXTEND_RANDOM_TREE: the global planner (paper Fig. 4), many seeds in lockstep.

A thin host loop. Each live tree contributes one edge per iteration to ONE batched
:func:`~jaxmanip.planning.local_planner.reachable` call: its first edge is X_init -> X_goal (Fig. 4 line 1);
after that, a candidate edge X_near -> X_rand (lines 2-4), and right after a candidate became
a subgoal, the edge X_rand -> X_goal (line 6). Finished trees drop out and their slots take the
next seeds; empty slots carry a masked dummy edge, so the batch shape (and the compiled
program) never changes. Every random draw of a seed comes from ``fold_in(PRNGKey(seed),
candidate_index)``, so a seed's plan does not depend on which seeds share its batch.

Trees live in fixed-capacity arrays (``planner.capacity`` nodes); the nearest neighbour is a
vectorised reduction of rho (eq. 12) over them. The hand state reached at a subgoal is stored
with it, so the next edge starts from it and modes can switch at subgoals.

Beyond the paper, each an option of ``[planner]`` (config.SEARCH_KEYS):
``steer_step`` (RRT-style: the edge goes from X_near toward X_rand by at most that rho, and the
pose reached becomes the subgoal), ``goal_bias`` (a candidate is X_goal itself with that
probability), ``sampling = "geodesic"`` (orientations about a random point of the init -> goal
geodesic rather than about R_init), ``connect_radius`` (X_new -> X_goal is tried only from
subgoals within that rho of the goal), ``partial_extension`` (a failed edge's feasible prefix
is tried as an edge of its own in the next call: :meth:`Planner._partial`), ``margin_weight``
(X_near by rho and the node's joint and plate margins: :func:`node_margins`),
``recentre_margin`` (a subgoal whose contacts near a plate edge is followed by an in-place edge
that re-centres its sliding contacts), ``stall_candidates`` and ``goal_tolerance``; ``slip_targets`` is REACHABLE's. A config that
leaves them out gets config.search_defaults() (partial extension and slip targets on, the
best search bench_goals measured); the shipped configs name the paper's values. Every run also
says why it stopped and, when it failed,
why (:meth:`PlanResult.diagnosis`): the rejection reasons per stage and mode, and how close the
tree came to the goal.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Iterable, Sized
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..config import SHAPE_KEYS, Config, shape_key
from ..errors import JaxmanipError
from ..kernels import geometry
from ..kernels._pytree import pytree_dataclass
from ..kernels.contact import LIFTED, SLIDING, contact_state, mode_name
from ..kernels.hand import HandModel
from .local_planner import EDGE_KEYS as REACH_EDGE_KEYS
from .local_planner import REASON_NAMES, Edge, ReachResult, reachable
from .params import params_from_config
from .path import PathEdge, switches
from .poses import goal_pose, initial_pose
from .regrasp import LIFTS_M, hand_margins, lifted_mode, regrasp, touchdown_starts
from .task import Task, task_from_config

STOP_REASONS = {
    "goal": "the goal was reached",
    "max_iterations": "planner.max_iterations candidates were tried",
    "capacity": "the tree is full (planner.capacity nodes)",
    "stalled": "the tree came no closer to X_goal over planner.stall_candidates candidates",
}
# the goal regions success is also reported at (PlanResult.diagnosis: "within"), beside exact
TOLERANCES = {"2 mm / 2 deg": (0.002, 2.0), "5 mm / 5 deg": (0.005, 5.0)}
# candidate edges; edges to X_goal (Fig. 4 lines 1, 6); partial extensions
# (planner.partial_extension); re-centring in place (planner.recentre_margin)
STAGES = ("near -> rand", "-> goal", "partial", "re-centre")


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
    partial: bool = False  # the feasible prefix of a failed edge (planner.partial_extension)
    recentre: bool = False  # re-centring in place (planner.recentre_margin)


@dataclasses.dataclass
class RegraspTry:
    """A regrasp tried at a tree node (``planner.gaiting``, :func:`jaxmanip.planning.regrasp.regrasp`):
    whether some candidate was feasible, and per lifted finger whether the others hold the
    object (``holds (F,)``) and the reasons its candidates failed (``reasons``: per finger a
    {reason name: count} dict); ``finger`` the finger relocated (-1: none), ``node`` the new
    node (-1: none, also when the feasible regrasp's hand state has no larger margin than the
    node's, :meth:`Planner._gait`)."""

    near: int
    reachable: bool
    holds: np.ndarray
    reasons: list
    finger: int = -1
    node: int = -1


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
    ``path``: the solution's edges in order (:class:`~jaxmanip.planning.path.PathEdge`: the chosen
    mode's trajectories, T samples including both ends, its ``mode`` (F,) and ``dT``);
    ``path_nodes``: node indices from the root to the last subgoal (then the goal);
    ``goal_node``: with ``planner.goal_tolerance``, the subgoal inside the goal region that
    ended the search (the path's last node: ``path_nodes[-1]``); None when the path ends at
    X_goal itself.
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
    path: list[PathEdge]
    path_nodes: list
    goal_pos: np.ndarray
    goal_rot: np.ndarray
    stop: str = "goal"  # a key of STOP_REASONS
    goal_log: list = dataclasses.field(default_factory=list)  # GoalTry, in order
    closest: dict = dataclasses.field(default_factory=dict)  # the node nearest to X_goal
    goal_grasp: dict | None = None  # jaxmanip.planning.goal's static check, attached on failure
    # per goal region of TOLERANCES (and "exact"): whether the tree reached it (a plan, or a
    # node within that distance and angle of X_goal)
    within: dict = dataclasses.field(default_factory=dict)
    goal_node: int | None = None
    partial_log: list = dataclasses.field(default_factory=list)  # Candidate (partial), in order
    recentre_log: list = dataclasses.field(default_factory=list)  # Candidate (re-centring)
    regrasp_log: list = dataclasses.field(default_factory=list)  # RegraspTry (planner.gaiting)

    @property
    def mode_sequence(self) -> list[str]:
        """The chosen mode of each edge of the path (OPTIMAL_CM, Fig. 5), e.g. "RRR"."""
        return [e.mode_name for e in self.path]

    @property
    def edges(self) -> int:
        """Edges of the path (0 when it failed)."""
        return len(self.path)

    @property
    def all_modes(self) -> np.ndarray:
        """(N + F, F) the modes ``node_mode`` indexes: the admissible ones (``modes``), then one
        regrasp mode per finger (that finger lifted, :func:`jaxmanip.planning.regrasp.lifted_mode`)."""
        F = self.modes.shape[1]
        return np.concatenate([self.modes, [lifted_mode(F, f) for f in range(F)]])

    @property
    def relocations(self) -> int:
        """Regrasp edges of the path (finger gaiting: one finger lifted and put down)."""
        return sum(bool(np.any(np.asarray(e.mode) == LIFTED)) for e in self.path)

    @property
    def switches(self) -> int:
        """Mode changes between consecutive edges of the path (compare Table II's
        "Switching", which appears to count every edge boundary)."""
        return switches(self.mode_sequence)

    @property
    def ratio(self) -> float:
        """Candidates (X_rand) per subgoal (X_i), Table II's ratio; inf without subgoals.
        The subgoals include those partial extensions and re-centring edges made (options
        off in the paper's config)."""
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
            relocations=self.relocations,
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
        logs = zip(
            STAGES,
            (self.candidate_log, self.goal_log, self.partial_log, self.recentre_log),
            strict=True,
        )
        for stage, log in logs:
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
        ``goal_edges`` (edges tried to the goal), ``within`` (per goal region, "exact" and those
        of :data:`TOLERANCES`: whether the tree reached it) and, on failure, ``goal_grasp``
        (whether X_goal admits a static grasp, :func:`jaxmanip.planning.goal.goal_grasp`)."""
        d = dict(
            stop=self.stop,
            rejections=self.rejections(),
            closest=dict(self.closest),
            goal_edges=len(self.goal_log) + sum(c.to_goal for c in self.candidate_log),
            within=dict(self.within),
        )
        if self.regrasp_log:
            d["regrasps"] = dict(
                tried=len(self.regrasp_log),
                feasible=sum(r.reachable for r in self.regrasp_log),
                made=sum(r.node >= 0 for r in self.regrasp_log),
            )
        if self.goal_grasp is not None:
            d["goal_grasp"] = self.goal_grasp
        return d

    def record(self) -> dict:
        """A sweep's JSON record: the counts, and the diagnosis."""
        return {**self.counts(), "diagnosis": self.diagnosis()}


@dataclasses.dataclass(frozen=True)
class GoalEdge:
    """An edge to X_goal in flight: from tree node ``node`` (X_init first, Fig. 4 line 1,
    then each new subgoal, line 6), lasting ``dT`` [s]."""

    node: int
    dT: float


@dataclasses.dataclass(frozen=True)
class CandidateEdge:
    """A candidate edge in flight: X_near (tree node ``near``) -> the pose ``pos (3,)``,
    ``rot (3, 3)`` (X_rand, or the steered pose), lasting ``dT`` [s]. ``goal_target``: the
    candidate is X_goal (drawn so by the goal bias, from a node not extended toward it
    before: :func:`nearest_and_steer`); ``to_goal``: and the pose is X_goal itself (not a
    steered pose short of it); ``partial``: the edge is the feasible prefix of a failed one
    (``planner.partial_extension``), not a candidate drawn; ``recentre``: the edge from node
    ``near`` to its own pose that re-centres the sliding contacts (``planner.recentre_margin``);
    ``goal_parts (3,)``: the pose's distance [m], angle [rad] and rho (eq. 12) to X_goal."""

    near: int
    pos: np.ndarray
    rot: np.ndarray
    dT: float
    goal_target: bool
    to_goal: bool
    goal_parts: np.ndarray
    partial: bool = False
    recentre: bool = False


@dataclasses.dataclass(frozen=True)
class _BatchAnswer:
    """REACHABLE's answer for a batch: its verdicts on the host, ok (B,), best (B,), reason
    and first_fail (B, N), and the :class:`~jaxmanip.planning.local_planner.ReachResult` itself
    (``res``), whose trajectories are read only for the edges kept."""

    ok: np.ndarray
    best: np.ndarray
    reason: np.ndarray
    first_fail: np.ndarray
    res: ReachResult

    @functools.cached_property
    def object_pos(self) -> np.ndarray:
        """(B, T, 3) the object's positions at the samples, on the host (copied once)."""
        return np.asarray(self.res.object_pos, dtype=np.float64)

    @functools.cached_property
    def object_rot(self) -> np.ndarray:
        """(B, T, 3, 3) its orientations, on the host (copied once)."""
        return np.asarray(self.res.object_rot, dtype=np.float64)

    @classmethod
    def of(cls, res: ReachResult) -> _BatchAnswer:
        return cls(
            ok=np.asarray(res.reachable),
            best=np.asarray(res.best),
            reason=np.asarray(res.reason),
            first_fail=np.asarray(res.first_fail),
            res=res,
        )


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
        # node selection's penalty (planner.margin_weight (1 - the node's least margin))
        self.penalty = np.zeros(capacity)
        self.improved_at = 0  # candidates tried when the nearest node to X_goal last improved
        self.n = 1
        self.edge_traj: dict[int, PathEdge] = {}  # node -> the edge into it
        self.candidates = 0
        self.iterations = 0
        self.pending_goal: int | None = 0  # Fig. 4 line 1: try X_init -> X_goal first
        self.goal_edge: PathEdge | None = None
        self.goal_from: int | None = None
        self.goal_node: int | None = None  # a subgoal inside planner.goal_tolerance
        self.log: list[Candidate] = []
        self.goal_log: list[GoalTry] = []
        self.partial_log: list[Candidate] = []
        self.recentre_log: list[Candidate] = []
        self.regrasp_log: list[RegraspTry] = []
        self.pending_recentre: list[int] = []  # nodes to re-centre in place, in order
        # the feasible prefix of the last failed edge, tried in the next batched call
        self.pending_partial: CandidateEdge | None = None
        self.started = time.perf_counter()
        self.in_flight: GoalEdge | CandidateEdge | None = None  # the edge REACHABLE checks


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


def sample_candidate(seed, index, task: SearchTask):
    """X_rand for candidate ``index`` of a seed, its dT, and whether it is to be X_goal
    itself (goal bias; :func:`nearest_and_steer` puts the goal in its place).

    Keys: ``key = fold_in(PRNGKey(seed), index)``; the pose from ``key`` (paper sampling,
    :func:`geometry.sample_subgoal`), dT from ``fold_in(key, 7)``, the goal-bias draw from
    ``fold_in(key, 13)``, the geodesic point from ``fold_in(key, 11)``: with the default
    options the draws are the paper's alone. Shapes: ``seed, index () int -> (pos (3,),
    rot (3, 3), dT (), goal_biased () bool)``, floats of ``task``'s dtype. Fig. 4 line 2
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
    goal_biased = jax.random.uniform(jax.random.fold_in(key, 13), (), dtype=dt) < task.goal_bias
    return pos, rot, jnp.where(task.random_dT, dT, task.dT), goal_biased


def nearest_and_steer(
    nodes_pos,
    nodes_rot,
    n,
    pos,
    rot,
    task: SearchTask,
    goal_biased=False,
    blocked=None,
    penalty=None,
):
    """X_near and the pose the edge goes to, for the candidate X_rand = (pos, rot).

    ``goal_biased`` (goal bias): X_rand is X_goal instead, and X_near the node nearest to it
    among those not ``blocked`` (P,) bool (already extended toward the goal); when every node
    is blocked the candidate stays the random one. X_near is the node of least rho to X_rand
    (eq. 12) among the first ``n``, plus its ``penalty`` (P,) when given (node selection by
    the hand state: :func:`node_margins`). The edge goes to X_rand or, with ``steer_step > 0`` and
    X_rand farther than that, to the point of the X_near -> X_rand edge (straight line,
    geodesic rotation: the trajectory of eqs. 13-14) at rho = steer_step from X_near.

    Shapes: ``nodes_pos (P, 3), nodes_rot (P, 3, 3), n () int, pos (3,), rot (3, 3) ->
    (near () int, pos (3,), rot (3, 3), goal () bool: the candidate is X_goal, reached ()
    bool: the target is the candidate itself, goal_parts (3,): the target's distance [m],
    angle [rad] and rho (eq. 12) to X_goal)``.

    Traceable, not jitted here: :class:`Planner` jits and vmaps it over the trees of a batch
    (one call per batched iteration, compiled once at the fixed capacity P).
    """
    n = jnp.asarray(n)
    live = jnp.arange(nodes_pos.shape[0], dtype=n.dtype) < n
    if blocked is not None:
        goal = goal_biased & jnp.any(live & ~blocked)
        live = live & ~(blocked & goal)
    else:
        goal = jnp.asarray(goal_biased, bool)
    pos, rot = jnp.where(goal, task.xg, pos), jnp.where(goal, task.Rg, rot)
    r = geometry.rho(nodes_pos, nodes_rot, pos, rot, task.w_p, task.w_phi)
    if penalty is not None:
        r = r + penalty
    r = jnp.where(live, r, jnp.inf)
    near = jnp.argmin(r)
    d = r[near]
    reached = (task.steer_step <= 0) | (d <= task.steer_step)
    frac = jnp.where(reached, 1.0, task.steer_step / jnp.where(reached, 1.0, d))
    pA, RA = nodes_pos[near], nodes_rot[near]
    p_new = jnp.where(reached, pos, pA + frac * (pos - pA))
    R_new = jnp.where(reached, rot, RA @ geometry.so3_exp(frac * geometry.so3_log(RA.T @ rot)))
    goal_parts = jnp.stack(
        [
            jnp.linalg.norm(p_new - task.xg),
            geometry.rotation_angle(R_new, task.Rg),
            geometry.rho(p_new, R_new, task.xg, task.Rg, task.w_p, task.w_phi),
        ]
    )
    return near.astype(jnp.int32), p_new, R_new, goal, reached, goal_parts


@jax.jit
def node_margins(model: HandModel, params, q, pos, rot):
    """How far a node's hand state is from the checks that end edges: ``(joints (), plates
    ())``, each in [0, 1]. ``joints``: the least of ``2 min(q - lower, upper - q) / (upper -
    lower)`` over the joints with finite limits (1 at mid-range, 0 at a limit); ``plates``:
    the least of ``1 - |u| / h_u`` and ``1 - |v| / h_v`` over the contacts (their plate
    coordinates, :func:`jaxmanip.kernels.contact.contact_state`; h the plate's half size less
    ``contact.plate_margin``: 1 at the centre, 0 at an edge). Shapes: ``q (J,), pos (3,), rot
    (3, 3) -> 2 x ()``. Jitted at its own boundary."""
    return hand_margins(model, params, q, contact_state(model, params.radii, q, pos, rot))


def _within(goal_parts: np.ndarray, success: bool) -> dict:
    """Per goal region: "exact" (a plan reached X_goal) and each of :data:`TOLERANCES`
    (a plan, or a node whose distance and angle to X_goal are both within it); ``goal_parts``
    (n, 3): the nodes' distance [m], angle [rad] and rho to X_goal."""
    out = {"exact": bool(success)}
    for name, (m, deg) in TOLERANCES.items():
        out[name] = bool(success or _inside(goal_parts, m, deg).any())
    return out


def _inside(goal_parts: np.ndarray, metres: float, degrees: float) -> np.ndarray:
    """Whether poses at ``goal_parts`` (..., 3: distance [m], angle [rad], rho to X_goal) lie
    within ``metres`` and ``degrees`` of X_goal, both: (...,) bool."""
    return (goal_parts[..., 0] <= metres) & (goal_parts[..., 1] <= np.radians(degrees))


def _regrasp_reasons(res, F: int) -> list[dict]:
    """Per lifted finger, how its regrasp candidates ended ({reason name: count}): the
    touchdowns that failed at rest by their reason, and the paths checked by theirs."""
    out: list[dict] = [{} for _ in range(F)]
    td_ok = np.asarray(res.touchdown_reason) == 0
    path_checked = td_ok[np.asarray(res.touchdown)]  # the candidates whose touchdown passed
    pairs = [
        (res.touchdown_finger, res.touchdown_reason, ~td_ok),  # failed at rest
        (res.finger, res.reason, path_checked),  # paths checked
    ]
    for fingers, reasons, keep in pairs:
        for f, r in zip(np.asarray(fingers)[keep], np.asarray(reasons)[keep], strict=True):
            name = REASON_NAMES.get(int(r), str(int(r)))
            out[int(f)][name] = out[int(f)].get(name, 0) + 1
    return out


# added to the penalty of a node re-centred in place: its child at the same pose wins rho's ties
_SUPERSEDED = 1e-9


def _rho_parts(dist, angle, rho) -> dict:
    """A node's (distance [m], angle [rad], rho) to X_goal as plain values."""
    return dict(rho=float(rho), distance_m=float(dist), angle_deg=math.degrees(float(angle)))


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
    sampler (:func:`sample_candidate`), the nearest-node search (:func:`nearest_and_steer`,
    rho of eq. 12 by :func:`jaxmanip.kernels.geometry.rho`) and REACHABLE
    (:func:`jaxmanip.planning.local_planner.reachable`, Fig. 5) on ``batch`` edges.
    """

    def __init__(self, cfg: Config, model: HandModel, batch: int = 1):
        """Compile the planner for ``cfg`` (its task resolved) and the hand ``model``;
        ``batch``: trees grown in lockstep (the leading axis of every compiled call).
        ``compile_s`` holds the compile time [s]. Raises JaxmanipError when the initial grasp
        cannot hold the object. Host-side."""
        self.model, self.batch = model, int(batch)
        self._goal_grasp: dict | None = None
        self._slots: list[_Tree | None] = []  # the trees growing in run()
        self._set(cfg)
        self._sampler = jax.jit(jax.vmap(sample_candidate, in_axes=(0, 0, None)))
        self._select = jax.jit(jax.vmap(nearest_and_steer, in_axes=(0, 0, 0, 0, 0, None, 0, 0, 0)))
        t0 = time.perf_counter()
        dummy = self._dummy_edges()
        allowed = np.ones((self.batch, len(self.params.modes)), bool)
        self._reach = reachable.lower(model, self.params, dummy, allowed).compile()
        B, cap = self.batch, self.cfg.planner.capacity
        i32 = jnp.zeros(B, jnp.int32)
        self._sampler_c = self._sampler.lower(i32, i32, self.search).compile()
        self._select_c = self._select.lower(
            jnp.zeros((B, cap, 3)), jnp.zeros((B, cap, 3, 3)), i32, jnp.zeros((B, 3)),
            jnp.zeros((B, 3, 3)), self.search, jnp.zeros(B, bool), jnp.zeros((B, cap), bool),
            jnp.zeros((B, cap)),
        ).compile()  # fmt: skip
        # node selection's margins (planner.margin_weight, recentre_margin): compiled here too
        node_margins(model, self.params, self.grasp.q, self.x0, self.R0)
        self._regrasp = None
        if self.cfg.planner.gaiting:  # finger gaiting: the regrasp edges' kernel
            starts = touchdown_starts(model, self.grasp.q, self.grasp.q)
            self._regrasp = regrasp.lower(
                model, self.params, self.grasp.q, self.x0, self.R0, np.float64(1.0), starts,
                np.asarray(LIFTS_M), np.ones(model.n_fingers, bool),
            ).compile()  # fmt: skip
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
          seeds: int seeds (each tree's draws depend on its seed alone), taken one at a time
          as slots free up: a list, or any iterable (an iterator is drawn from only when a slot
          is free: a run over a shared queue of seeds keeps its slots busy as long as the
          iterator yields); on_done(result): called as each seed finishes (in finishing order);
          on_step(live, queued): after every batched call (ints: trees growing, seeds waiting,
          0 when ``seeds`` has no length); explain: attach the goal's static-grasp check
          (:meth:`goal_grasp`) to failed runs.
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
            self._refill(queue)
            live = [(i, tr) for i, tr in enumerate(self._slots) if tr is not None]
            if not live:
                break
            for (_, tr), edge in zip(live, self._next_edges(live, task_dev), strict=True):
                tr.in_flight = edge
            res = self._reach(self.model, self.params, self._edge_batch(live), self._allowed(live))
            answer = _BatchAnswer.of(res)
            for i, tr in live:
                if self._absorb(tr, answer, i):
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

    def _refill(self, queue: _SeedQueue) -> None:
        """Free slots take the next seeds, one each, while ``queue`` has any."""
        J, cap = self.model.n_joints, self.cfg.planner.capacity
        for i in range(self.batch):
            if self._slots[i] is None and (seed := queue.take()) is not None:
                tr = _Tree(seed, cap, self.x0, self.R0, self.grasp.q, J, self._init_parts)
                tr.penalty[0] = self._penalty(self._margins(self.grasp.q, self.x0, self.R0))
                self._slots[i] = tr

    def _next_edges(self, live, task_dev) -> list[GoalEdge | CandidateEdge]:
        """The edge each live tree tries next: its pending edge to X_goal (Fig. 4 lines 1, 6),
        else its pending partial extension (:meth:`_partial`), else its next node to re-centre
        in place, else a candidate X_near -> X_rand (lines 2-4), counted in the tree's
        ``candidates`` (planner.max_iterations and stall_candidates count these alone; the
        edges of the first three kinds follow a failed edge or a new node, so capacity bounds
        them).
        Candidates are sampled and their X_near found for every slot in one vectorised call
        each (slots that do not use theirs waste nothing: the shapes are fixed)."""
        B, cap = self.batch, self.cfg.planner.capacity
        seeds, index, n = np.zeros(B, np.int32), np.zeros(B, np.int32), np.ones(B, np.int32)
        tree_pos, tree_rot = np.zeros((B, cap, 3)), np.zeros((B, cap, 3, 3))
        # a goal-biased candidate extends the nearest node toward X_goal not extended so
        # before: from the same node, the same edge would give the same verdict again
        blocked = np.zeros((B, cap), bool)
        penalty = np.zeros((B, cap))
        for i, tr in live:
            seeds[i], index[i], n[i] = tr.seed, tr.candidates, tr.n
            tree_pos[i], tree_rot[i], blocked[i] = tr.pos, tr.rot, tr.goal_blocked
            penalty[i] = tr.penalty
        spos, srot, sdT, sbias = self._sampler_c(seeds, index, task_dev)
        sdT = np.asarray(sdT)
        near, pos, rot, is_goal, reached, parts = (
            np.asarray(a)
            for a in self._select_c(
                tree_pos, tree_rot, n, spos, srot, task_dev, sbias, blocked, penalty
            )
        )
        tr_cfg = self.cfg.trajectory
        edges: list[GoalEdge | CandidateEdge] = []
        for i, tr in live:
            k = tr.pending_goal
            if k is not None:
                fixed = k == 0 or not tr_cfg.random_dT  # X_init -> X_goal lasts trajectory.dT
                edges.append(GoalEdge(node=k, dT=float(tr_cfg.dT if fixed else sdT[i])))
                continue
            if tr.pending_partial is not None:
                edges.append(tr.pending_partial)
                tr.pending_partial = None
                continue
            if tr.pending_recentre:
                k = tr.pending_recentre.pop(0)
                edges.append(
                    CandidateEdge(near=k, pos=tr.pos[k].copy(), rot=tr.rot[k].copy(), dT=tr_cfg.dT,
                                  goal_target=False, to_goal=False,
                                  goal_parts=tr.goal_parts[k].copy(), recentre=True)
                )  # fmt: skip
                continue
            tr.candidates += 1
            edges.append(
                CandidateEdge(
                    near=int(near[i]),
                    pos=pos[i],
                    rot=rot[i],
                    dT=float(sdT[i]),
                    goal_target=bool(is_goal[i]),
                    to_goal=bool(is_goal[i] and reached[i]),
                    goal_parts=parts[i],
                )
            )
        return edges

    def _allowed(self, live) -> np.ndarray:
        """The modes each row of the batch may take, (B, N) bool: every mode, but for an edge
        re-centring in place the modes with a sliding finger only."""
        allowed = np.ones((self.batch, len(self.modes)), bool)
        for i, tr in live:
            e = tr.in_flight
            if isinstance(e, CandidateEdge) and e.recentre:
                allowed[i] = self._sliding_modes
        return allowed

    def _edge_batch(self, live) -> Edge:
        """The batch's :class:`~jaxmanip.planning.local_planner.Edge` (numpy, (B, ...)): each live
        tree's edge in flight; free slots carry X_init -> X_init with a NaN duration, which
        fails at its first sample (non-finite), so REACHABLE drops it after one chunk (held
        still, the hand would pass every check of every chunk: the costliest edge there is)."""
        B, J = self.batch, self.model.n_joints
        pA = np.broadcast_to(self.x0, (B, 3)).copy()
        RA = np.broadcast_to(self.R0, (B, 3, 3)).copy()
        pB, RB = pA.copy(), RA.copy()
        qA = np.broadcast_to(self.grasp.q, (B, J)).copy()
        dT = np.full(B, np.nan)
        for i, tr in live:
            e = tr.in_flight
            a = e.node if isinstance(e, GoalEdge) else e.near
            pA[i], RA[i], qA[i] = tr.pos[a], tr.rot[a], tr.q[a]
            if isinstance(e, GoalEdge):
                pB[i], RB[i] = self.xg, self.Rg
            else:
                pB[i], RB[i] = e.pos, e.rot
            dT[i] = e.dT
        # numpy straight into the compiled programs: jnp.asarray would stage each array
        # through an eagerly compiled identity (one compilation per shape in the first
        # call), and jax.device_put costs ~0.1 ms a call here, ~10x the compiled call's
        # own transfer (measured; issue 15)
        fields: dict[str, Any] = dict(p_A=pA, R_A=RA, p_B=pB, R_B=RB, q_A=qA, dT=dT)
        return Edge(**fields)

    def _absorb(self, tr: _Tree, answer: _BatchAnswer, i: int) -> bool:
        """Record REACHABLE's verdict on tree ``tr``'s edge in flight (row ``i`` of the
        batch): log it, add the subgoal or keep the goal edge. Returns whether the tree is
        done (the goal reached, or no candidates or room left)."""
        tr.iterations += 1
        e = tr.in_flight
        if e is None:  # set for every live tree before the call
            raise RuntimeError(f"seed {tr.seed}: no edge in flight (planner bug)")
        tr.in_flight = None
        ok = bool(answer.ok[i])
        if isinstance(e, GoalEdge):
            tr.pending_goal = None
            step = self.cfg.planner.steer_step
            if step <= 0 or tr.goal_parts[e.node, 2] <= step:
                tr.goal_blocked[e.node] = True  # a goal-biased extension is this edge
            tr.goal_log.append(
                GoalTry(e.node, ok, answer.reason[i].copy(), answer.first_fail[i].copy())
            )
            if ok:
                tr.goal_edge, tr.goal_from = self._path_edge(answer, i, e.dT), e.node
            else:
                tr.pending_partial = self._partial(e.node, e.dT, answer, i)
        else:
            self._absorb_candidate(tr, e, answer, i)
        if tr.goal_edge is not None or tr.goal_node is not None:
            return True
        if tr.n >= self.cfg.planner.capacity:  # a prefix or re-centring could add no node
            tr.pending_partial, tr.pending_recentre = None, []
        idle = tr.pending_goal is None and tr.pending_partial is None and not tr.pending_recentre
        return idle and self._stop(tr) != ""

    def _in_goal_region(self, goal_parts) -> bool:
        """Whether a pose at ``goal_parts`` (distance [m], angle [rad], rho to X_goal) is inside
        ``planner.goal_tolerance`` (never with the default 0, 0: X_goal exactly)."""
        mm, deg = self.cfg.planner.goal_tolerance
        return (mm > 0 or deg > 0) and bool(_inside(np.asarray(goal_parts), 1e-3 * mm, deg))

    def _stop(self, tr: _Tree) -> str:
        """Why a tree with no edge to X_goal pending stops now (a key of STOP_REASONS), or ""
        while it goes on."""
        p = self.cfg.planner
        if tr.n >= p.capacity:
            return "capacity"
        if tr.candidates >= p.max_iterations:
            return "max_iterations"
        if p.stall_candidates > 0 and tr.candidates - tr.improved_at >= p.stall_candidates:
            return "stalled"
        return ""

    def _absorb_candidate(self, tr: _Tree, e: CandidateEdge, answer: _BatchAnswer, i: int):
        """A candidate edge's verdict (row ``i``): logged; if reachable, the goal edge (when
        it went to X_goal) or a new subgoal, whose edge to X_goal is tried next."""
        ok = bool(answer.ok[i])
        if e.goal_target:
            tr.goal_blocked[e.near] = True
        log = tr.recentre_log if e.recentre else tr.partial_log if e.partial else tr.log
        log.append(
            Candidate(pos=e.pos.copy(), rot=e.rot.copy(), near=e.near, reachable=ok,
                      reason=answer.reason[i].copy(), first_fail=answer.first_fail[i].copy(),
                      to_goal=e.to_goal, partial=e.partial, recentre=e.recentre)
        )  # fmt: skip
        if not ok and not (e.partial or e.recentre):
            tr.pending_partial = self._partial(e.near, e.dT, answer, i)
        if ok and e.to_goal:  # the edge went to X_goal itself
            tr.goal_edge, tr.goal_from = self._path_edge(answer, i, e.dT), e.near
        elif ok and tr.n < self.cfg.planner.capacity:
            k = tr.n
            tr.pos[k], tr.rot[k] = e.pos, e.rot
            tr.q[k] = np.asarray(answer.res.q_B)[i]
            tr.parent[k], tr.mode[k] = e.near, answer.best[i]
            tr.edge_traj[k] = self._path_edge(answer, i, e.dT)
            if e.goal_parts[2] < tr.goal_parts[: tr.n, 2].min():
                tr.improved_at = tr.candidates
            tr.goal_parts[k] = e.goal_parts
            margins = self._margins(tr.q[k], e.pos, e.rot)
            tr.penalty[k] = self._penalty(margins)
            tr.n += 1
            if self._in_goal_region(e.goal_parts):
                tr.goal_node = k  # the search is done at this subgoal
                return
            if e.recentre:  # the same pose: X_near's ties go to the re-centred hand state
                tr.penalty[e.near] += _SUPERSEDED
            else:
                # finger gaiting first; re-centring then starts from the hand state it leaves
                j = self._gait(tr, k, margins)
                if j != k:
                    k, margins = j, self._margins(tr.q[j], tr.pos[j], tr.rot[j])
                if self._needs_recentring(margins):
                    tr.pending_recentre.append(k)
            radius = self.cfg.planner.connect_radius
            if radius <= 0 or e.goal_parts[2] <= radius:
                tr.pending_goal = k  # Fig. 4 line 6, in the next batched call

    def _gait(self, tr: _Tree, k: int, margins) -> int:
        """Finger gaiting (``planner.gaiting``): while node ``k``'s least margin is below
        ``planner.regrasp_margin``, try a regrasp edge there (:func:`jaxmanip.planning.regrasp.regrasp`,
        every finger lifted in turn) and, when one is feasible, add the hand state it reaches
        as a new node at the same pose (its parent ``k``, which then loses rho's ties to it);
        each finger at most once per chain, each regrasp raising the margin. Returns the last
        node
        (``k`` when none was added), from which the edge to X_goal is tried."""
        p = self.cfg.planner
        if self._regrasp is None or margins is None:
            return k
        F = self.model.n_fingers
        N = len(self.modes)
        allowed = np.ones(F, bool)
        while allowed.any():
            least = min(margins)
            if least >= p.regrasp_margin or tr.n >= p.capacity:
                break
            starts = touchdown_starts(self.model, tr.q[k], self.grasp.q)
            dT = np.float64(self.cfg.trajectory.dT)
            res = self._regrasp(self.model, self.params, tr.q[k], tr.pos[k], tr.rot[k], dT,
                                starts, np.asarray(LIFTS_M), allowed)  # fmt: skip
            ok, best = bool(res.reachable), int(res.best)
            finger = np.asarray(res.finger)
            reasons = _regrasp_reasons(res, F)
            log = RegraspTry(near=k, reachable=ok, holds=np.asarray(res.holds), reasons=reasons)
            tr.regrasp_log.append(log)
            if not ok or float(np.asarray(res.margin)[best]) <= least:
                break
            f = int(finger[best])
            allowed[f] = False
            arrays = {key: np.asarray(getattr(res, key))[None] for key in REACH_EDGE_KEYS}
            j = tr.n
            tr.pos[j], tr.rot[j], tr.q[j] = tr.pos[k], tr.rot[k], np.asarray(res.q_B)
            tr.parent[j], tr.mode[j] = k, N + f
            tr.edge_traj[j] = PathEdge.from_reach(arrays, 0, lifted_mode(F, f), float(dT))
            tr.goal_parts[j] = tr.goal_parts[k]
            margins = self._margins(tr.q[j], tr.pos[j], tr.rot[j])
            tr.penalty[j] = self._penalty(margins)
            tr.penalty[k] += _SUPERSEDED  # the same pose: ties go to the regrasped hand state
            log.finger, log.node = f, j
            tr.n += 1
            k = j
        return k

    def _margins(self, q, pos, rot) -> tuple[float, float] | None:
        """A node's (joint, plate) margins (:func:`node_margins`), computed once per node and
        only when an option reads them (``planner.margin_weight``, ``recentre_margin``)."""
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

    def _partial(self, near: int, dT: float, answer: _BatchAnswer, i: int):
        """Partial extension (``planner.partial_extension`` = f > 0): the failed edge of row
        ``i`` from node ``near``, every mode of which failed, leaves its feasible prefix as a
        candidate edge: node ``near`` to the object pose at the last sample any mode passed
        (sample s - 1 for the latest first failing step s), if that is at least f of the
        edge's T - 1 intervals from the start. The prefix is the same straight-line /
        geodesic path, so it is re-timed to end at rest at that pose in the same dT, and
        re-checked as an edge of its own (every mode, from the node's hand state): the
        failed edge's samples are not reused, its hand state at s - 1 need not be reachable
        at rest. None when off or when the prefix is shorter. A prefix's own failure leaves
        no further prefix (the depth is one)."""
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
        return CandidateEdge(near=near, pos=pos, rot=rot, dT=dT, goal_target=False,
                             to_goal=False, goal_parts=parts, partial=True)  # fmt: skip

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

    def _path_edge(self, answer: _BatchAnswer, i: int, dT) -> PathEdge:
        return PathEdge.from_reach(answer.res, i, self.modes[int(answer.best[i])], dT)

    def _closest(self, tr: _Tree) -> dict:
        """The tree node nearest to X_goal by rho (eq. 12), with rho's parts."""
        parts = tr.goal_parts[: tr.n]
        k = int(np.argmin(parts[:, 2]))
        return dict(node=k, **_rho_parts(*parts[k]))

    def _result(self, tr: _Tree) -> PlanResult:
        path: list[PathEdge] = []
        nodes: list[int] = []
        goal_edge = tr.goal_edge
        success = goal_edge is not None or tr.goal_node is not None
        if success:
            k = tr.goal_from if goal_edge is not None else tr.goal_node
            if k is None:  # set with goal_edge
                raise RuntimeError(f"seed {tr.seed}: a goal edge from no node (planner bug)")
            while k > 0:
                nodes.append(k)
                k = int(tr.parent[k])
            nodes.append(0)
            nodes.reverse()
            path = [tr.edge_traj[k] for k in nodes[1:]]
            if goal_edge is not None:
                path.append(goal_edge)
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
            stop="goal" if success else (self._stop(tr) or "max_iterations"),
            goal_log=tr.goal_log,
            closest=self._closest(tr),
            within=_within(tr.goal_parts[: tr.n], goal_edge is not None),
            goal_node=tr.goal_node,
            partial_log=tr.partial_log,
            recentre_log=tr.recentre_log,
            regrasp_log=tr.regrasp_log,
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
