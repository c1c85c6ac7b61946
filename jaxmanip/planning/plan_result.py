"""One seed's planning run as :class:`PlanResult` (host-side): the tree, the solution path, the
log of every edge tried, and from them Table II's counts and the diagnosis of a failure.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..kernels.contact import LIFTED, mode_name
from .local_planner import REASON_NAMES
from .path import PathEdge, switches
from .regrasp import lifted_mode
from .search_tree import EdgeKind, EdgeTry, RegraspTry, SearchTree

# the goal regions success is also reported at (PlanResult.diagnosis: "within"), beside exact
TOLERANCES = {"2 mm / 2 deg": (0.002, 2.0), "5 mm / 5 deg": (0.005, 5.0)}
# the stages of PlanResult.rejections: the kinds of the edges REACHABLE checks
STAGES = tuple(k.value for k in EdgeKind if k is not EdgeKind.REGRASP)


@dataclasses.dataclass
class PlanResult:
    """One seed's planning run (host-side; float64 arrays).

    Tree (n nodes, node 0 = X_init): ``nodes_pos (n,3)``, ``nodes_rot (n,3,3)``, ``nodes_q (n,J)``,
    ``parent (n,)`` (-1 for the root), ``node_mode (n,)`` (index into :attr:`all_modes` of the
    edge into the node). ``log``: every edge tried, in order
    (:class:`~jaxmanip.planning.search_tree.EdgeTry`, or ``RegraspTry`` for
    :attr:`EdgeKind.REGRASP`), read by kind with :meth:`tried`. ``path``: the solution's edges
    in order (:class:`~jaxmanip.planning.path.PathEdge`); ``path_nodes``: node indices from the
    root to the last subgoal; ``goal_node``: with ``planner.goal_tolerance``, the subgoal inside
    the goal region that ended the search (``path_nodes[-1]``), None when the path ends at X_goal.
    ``stop``: a key of :data:`jaxmanip.planning.tree.STOP_REASONS`.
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
    log: list[EdgeTry | RegraspTry]
    path: list[PathEdge]
    path_nodes: list
    goal_pos: np.ndarray
    goal_rot: np.ndarray
    stop: str = "goal"
    closest: dict = dataclasses.field(default_factory=dict)  # the node nearest to X_goal
    goal_grasp: dict | None = None  # jaxmanip.planning.goal's static check, attached on failure
    # per goal region of TOLERANCES (and "exact"): whether the tree reached it (a plan, or a
    # node within that distance and angle of X_goal)
    within: dict = dataclasses.field(default_factory=dict)
    goal_node: int | None = None
    # the object-path search's account (jaxmanip.planning.path_search): the waypoints, how far
    # the frontier got and, on failure, where it died and why; None for the tree
    path_search: dict | None = None

    @classmethod
    def of_search(cls, tr: SearchTree, *, modes, goal_pos, goal_rot, compile_s: float,
                  stop: str) -> PlanResult:  # fmt: skip
        """The result of one seed's search held in ``tr`` (either search): its nodes, log and
        solution; ``modes`` (N, F) the admissible modes, X_goal (``goal_pos (3,)``, ``goal_rot
        (3, 3)``), the planner's ``compile_s`` and why it stopped (``stop``)."""
        nodes, path = tr.solution()
        n, k = tr.n, tr.closest()
        return cls(
            seed=tr.seed, success=tr.done, iterations=tr.iterations, candidates=tr.candidates,
            subgoals=n - 1, time_s=time.perf_counter() - tr.started, compile_s=compile_s,
            nodes_pos=tr.pos[:n].copy(), nodes_rot=tr.rot[:n].copy(), nodes_q=tr.q[:n].copy(),
            parent=tr.parent[:n].copy(), node_mode=tr.mode[:n].copy(), modes=modes, log=tr.log,
            path=path, path_nodes=nodes, goal_pos=goal_pos, goal_rot=goal_rot,
            stop="goal" if tr.done else stop,
            closest=dict(node=k, **rho_parts(*tr.goal_parts[k])),
            within=within(tr.goal_parts[:n], tr.goal_edge is not None), goal_node=tr.goal_node,
        )  # fmt: skip

    def tried(self, kind: EdgeKind) -> list:
        """The log's edges of one kind, in order (``RegraspTry`` for ``EdgeKind.REGRASP``,
        ``EdgeTry`` else)."""
        return [e for e in self.log if e.kind is kind]

    @property
    def drawn(self) -> list[EdgeTry]:
        """The edges to the candidates drawn (Table II's X_rand), in order: kind CANDIDATE, or
        GOAL for a goal-biased candidate that went to X_goal itself."""
        return [e for e in self.log if isinstance(e, EdgeTry) and e.draw >= 0]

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
        """Mode changes between consecutive edges of the path (docs/search.md, "Counts")."""
        return switches(self.mode_sequence)

    @property
    def ratio(self) -> float:
        """Candidates (X_rand) per subgoal (X_i), Table II's ratio; inf without subgoals. The
        subgoals include those partial extensions and re-centring edges made."""
        return self.candidates / self.subgoals if self.subgoals else math.inf

    def counts(self) -> dict:
        """The Table II row (docs/search.md, "Counts") as plain values."""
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
        """Per stage (:data:`STAGES`, an :class:`EdgeKind`'s value) and mode name, how many
        edges ended with each reason (``{"near -> rand": {"RRR": {"ok": 3, "joint limit": 12,
        ...}, ...}, "-> goal": ...}``); every mode of every edge tried is counted once, at its
        first failing step. Counted in the order drawn candidates, edges to X_goal from nodes,
        prefixes, re-centrings."""
        out: dict[str, dict[str, dict[str, int]]] = {
            st: {mode_name(m): {} for m in self.modes} for st in STAGES
        }
        from_nodes = [e for e in self.tried(EdgeKind.GOAL) if e.draw < 0]
        order = (
            self.drawn,
            from_nodes,
            self.tried(EdgeKind.PARTIAL),
            self.tried(EdgeKind.RECENTRE),
        )
        for log in order:
            for c in log:
                for m, r in zip(self.modes, c.reason, strict=True):
                    h = out[c.kind.value][mode_name(m)]
                    name = REASON_NAMES.get(int(r), str(int(r)))
                    h[name] = h.get(name, 0) + 1
        return out

    def diagnosis(self) -> dict:
        """Why the run stopped and what stood in its way, as plain values: ``stop``,
        ``rejections`` (:meth:`rejections`), ``closest`` (the tree node nearest to X_goal by
        rho, eq. 12: ``node``, ``rho``, ``distance_m``, ``angle_deg``), ``goal_edges`` (edges
        tried to the goal), ``within`` (per goal region, "exact" and those of
        :data:`TOLERANCES`: whether the tree reached it), ``regrasps`` (tried, feasible, made;
        with gaiting) and, on failure, ``goal_grasp`` (:func:`jaxmanip.planning.goal.goal_grasp`)."""
        d = dict(
            stop=self.stop,
            rejections=self.rejections(),
            closest=dict(self.closest),
            goal_edges=len(self.tried(EdgeKind.GOAL)),
            within=dict(self.within),
        )
        regrasps = self.tried(EdgeKind.REGRASP)
        if regrasps:
            d["regrasps"] = dict(
                tried=len(regrasps),
                feasible=sum(r.reachable for r in regrasps),
                made=sum(r.node >= 0 for r in regrasps),
            )
        if self.goal_grasp is not None:
            d["goal_grasp"] = self.goal_grasp
        if self.path_search is not None:
            d["path_search"] = self.path_search
        return d

    def record(self) -> dict:
        """A sweep's JSON record: the counts, and the diagnosis."""
        return {**self.counts(), "diagnosis": self.diagnosis()}


def within(goal_parts: np.ndarray, success: bool) -> dict:
    """Per goal region: "exact" (a plan reached X_goal) and each of :data:`TOLERANCES`
    (a plan, or a node whose distance and angle to X_goal are both within it); ``goal_parts``
    (n, 3): the nodes' distance [m], angle [rad] and rho to X_goal."""
    out = {"exact": bool(success)}
    for name, (m, deg) in TOLERANCES.items():
        out[name] = bool(success or inside(goal_parts, m, deg).any())
    return out


def inside(goal_parts: np.ndarray, metres: float, degrees: float) -> np.ndarray:
    """Whether poses at ``goal_parts`` (..., 3: distance [m], angle [rad], rho to X_goal) lie
    within ``metres`` and ``degrees`` of X_goal, both: (...,) bool."""
    return (goal_parts[..., 0] <= metres) & (goal_parts[..., 1] <= np.radians(degrees))


def rho_parts(dist, angle, rho) -> dict:
    """A node's (distance [m], angle [rad], rho) to X_goal as plain values."""
    return dict(rho=float(rho), distance_m=float(dist), angle_deg=math.degrees(float(angle)))
