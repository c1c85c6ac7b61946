"""The search tree of EXTEND_RANDOM_TREE (paper Fig. 4) and its operations, host-side: one
seed's nodes in fixed-capacity arrays, the edges it owes before drawing the next candidate, and
the log of every edge tried, each with its :class:`EdgeKind`. The search around it is
:class:`~jaxmanip.planning.tree.Planner`; why each kind of edge exists: docs/search.md.
"""

from __future__ import annotations

import dataclasses
import enum
import time
from typing import ClassVar

import numpy as np

from .local_planner import REASON_NAMES
from .path import PathEdge

# added to the penalty of a node superseded in place (re-centred, regrasped): its child at the
# same pose wins rho's ties
SUPERSEDED = 1e-9


class EdgeKind(enum.Enum):
    """What an edge the search tries is for; the value names its stage in
    :meth:`~jaxmanip.planning.plan_result.PlanResult.rejections`."""

    CANDIDATE = "near -> rand"  # X_near -> X_rand or the pose steered toward it (Fig. 4 l. 2-4)
    GOAL = "-> goal"  # to X_goal itself: from a node (l. 1, 6) or as a goal-biased candidate
    PARTIAL = "partial"  # a failed edge's feasible prefix (planner.partial_extension)
    RECENTRE = "re-centre"  # in place, re-centring sliding contacts (planner.recentre_margin)
    REGRASP = "regrasp"  # in place, one finger lifted and put down (planner.gaiting)
    WAYPOINT = "-> waypoint"  # the object-path search: toward a waypoint of the object's path


@dataclasses.dataclass(frozen=True)
class SearchEdge:
    """An edge for REACHABLE: from tree node ``near`` to the pose ``pos (3,)``, ``rot (3, 3)``
    in ``dT`` [s]. ``goal_parts (3,)``: the pose's distance [m], angle [rad] and rho (eq. 12) to
    X_goal; ``goal_biased``: the edge is node ``near``'s extension toward X_goal, which the goal
    bias then draws no more; ``draw``: the candidate index of a drawn X_rand, -1 otherwise."""

    kind: EdgeKind
    near: int
    pos: np.ndarray
    rot: np.ndarray
    dT: float
    goal_parts: np.ndarray
    goal_biased: bool = False
    draw: int = -1


@dataclasses.dataclass(frozen=True)
class EdgeTry:
    """A :class:`SearchEdge` REACHABLE checked: its ``kind``, node ``near``, target ``pos``,
    ``rot``, ``draw``, whether it was ``reachable``, and per mode its Reason code ``reason (N,)``
    and first failing step ``first_fail (N,)`` (T when none)."""

    kind: EdgeKind
    near: int
    pos: np.ndarray
    rot: np.ndarray
    reachable: bool
    reason: np.ndarray
    first_fail: np.ndarray
    draw: int = -1

    @classmethod
    def of(cls, e: SearchEdge, reachable: bool, reason, first_fail) -> EdgeTry:
        return cls(kind=e.kind, near=e.near, pos=e.pos.copy(), rot=e.rot.copy(),
                   reachable=reachable, reason=reason, first_fail=first_fail, draw=e.draw)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class RegraspTry:
    """A regrasp tried at node ``near`` (:func:`jaxmanip.planning.regrasp.regrasp`): whether a
    candidate was feasible; per lifted finger whether the others hold the object ``holds (F,)``
    and how its candidates failed (``reasons``: per finger {reason name: count}); the finger
    relocated and the node made (-1, -1 when none was kept)."""

    kind: ClassVar[EdgeKind] = EdgeKind.REGRASP
    near: int
    reachable: bool
    holds: np.ndarray
    reasons: list
    finger: int = -1
    node: int = -1

    @classmethod
    def of(cls, near: int, res) -> RegraspTry:
        """The try of a :class:`~jaxmanip.planning.regrasp.RegraspResult` at node ``near``, no
        finger relocated yet; ``reasons`` counts the touchdowns that failed at rest by their
        reason, and the paths checked (their touchdown passed) by theirs."""
        holds = np.asarray(res.holds)
        reasons: list[dict] = [{} for _ in range(holds.shape[0])]
        td_ok = np.asarray(res.touchdown_reason) == 0
        path_checked = td_ok[np.asarray(res.touchdown)]
        pairs = [
            (res.touchdown_finger, res.touchdown_reason, ~td_ok),  # failed at rest
            (res.finger, res.reason, path_checked),  # paths checked
        ]
        for fingers, codes, keep in pairs:
            for f, r in zip(np.asarray(fingers)[keep], np.asarray(codes)[keep], strict=True):
                name = REASON_NAMES.get(int(r), str(int(r)))
                reasons[int(f)][name] = reasons[int(f)].get(name, 0) + 1
        return cls(near=near, reachable=bool(res.reachable), holds=holds, reasons=reasons)


class SearchTree:
    """One seed's tree (``capacity`` nodes, J joints) and the state of its search.

    Nodes: ``pos (P, 3)``, ``rot (P, 3, 3)``, ``q (P, J)``, ``parent (P,)`` (-1: the root),
    ``mode (P,)`` (of the edge into the node), ``goal_parts (P, 3)`` (distance [m], angle [rad],
    rho to X_goal), ``penalty (P,)`` (node selection's), ``blocked (P,)`` (extended toward
    X_goal); the first ``n`` exist. ``log``: every edge tried, in order; ``candidates``: the
    X_rand drawn; ``iterations``: REACHABLE's verdicts; ``improved_at``: ``candidates`` when the
    nearest node to X_goal last improved; ``budget_from``: ``candidates`` when the search now
    growing it took it over (0, but for the tree after the object-path search: its budget
    counts from there). Read the fields; change them through the methods.
    """

    def __init__(self, seed: int, capacity: int, n_joints: int, owes_goal: bool = True) -> None:
        self.seed, self.capacity = int(seed), int(capacity)
        self.pos = np.zeros((capacity, 3))
        self.rot = np.zeros((capacity, 3, 3))
        self.q = np.zeros((capacity, n_joints))
        self.parent = -np.ones(capacity, dtype=np.int64)
        self.mode = -np.ones(capacity, dtype=np.int64)
        self.goal_parts = np.zeros((capacity, 3))
        self.penalty = np.zeros(capacity)
        self.blocked = np.zeros(capacity, bool)
        self.n = 0
        self.edge_into: dict[int, PathEdge] = {}
        self.log: list[EdgeTry | RegraspTry] = []
        self.candidates = self.iterations = self.improved_at = self.budget_from = 0
        self.started = time.perf_counter()
        # Fig. 4 line 1: X_init -> X_goal first (owes_goal; the object-path search owes none)
        self.pending_goal: int | None = 0 if owes_goal else None
        self.pending_partial: SearchEdge | None = None
        self.pending_recentre: list[int] = []  # nodes to re-centre in place, in order
        self.goal_edge: PathEdge | None = None  # the edge that reached X_goal ...
        self.goal_from: int | None = None  # ... from this node
        self.goal_node: int | None = None  # a subgoal inside planner.goal_tolerance

    # -- nodes ---------------------------------------------------------------------------------

    def add_node(self, pos, rot, q, parent: int, mode: int, edge: PathEdge | None, goal_parts,
                 penalty: float) -> int:  # fmt: skip
        """Add a node (the root first: ``parent`` -1, ``edge`` None) and return its index;
        one nearer to X_goal by rho than every node before it sets ``improved_at``."""
        k = self.n
        if k >= self.capacity:
            raise RuntimeError(f"seed {self.seed}: the tree is full (planner bug)")
        if k == 0 or goal_parts[2] < self.goal_parts[:k, 2].min():
            self.improved_at = self.candidates
        self.pos[k], self.rot[k], self.q[k] = pos, rot, q
        self.parent[k], self.mode[k] = parent, mode
        self.goal_parts[k], self.penalty[k] = goal_parts, penalty
        if edge is not None:
            self.edge_into[k] = edge
        self.n = k + 1
        return k

    def supersede(self, k: int) -> None:
        """Node ``k``'s hand state was replaced at the same pose (re-centred, regrasped): its
        child there wins rho's ties (:data:`SUPERSEDED`)."""
        self.penalty[k] += SUPERSEDED

    def block(self, k: int) -> None:
        """Node ``k`` was extended toward X_goal: the goal bias draws it no more."""
        self.blocked[k] = True

    @property
    def full(self) -> bool:
        return self.n >= self.capacity

    def path_to(self, k: int) -> list[int]:
        """The nodes from the root to node ``k``, in order."""
        nodes = []
        while k > 0:
            nodes.append(k)
            k = int(self.parent[k])
        nodes.append(0)
        return nodes[::-1]

    def closest(self) -> int:
        """The node nearest to X_goal by rho (eq. 12)."""
        return int(np.argmin(self.goal_parts[: self.n, 2]))

    # -- the log -------------------------------------------------------------------------------

    def log_edge(self, record: EdgeTry | RegraspTry) -> None:
        """Log an edge tried; REACHABLE's verdicts count in ``iterations``, drawn candidates
        in ``candidates``."""
        self.log.append(record)
        if isinstance(record, EdgeTry):
            self.iterations += 1
            self.candidates += record.draw >= 0

    # -- the edges owed ------------------------------------------------------------------------

    def queue_goal(self, k: int) -> None:
        """Try node ``k`` -> X_goal next (Fig. 4 line 6)."""
        self.pending_goal = k

    def queue_partial(self, edge: SearchEdge | None) -> None:
        """A failed edge's feasible prefix, to try next (None: it left none)."""
        self.pending_partial = edge

    def queue_recentre(self, k: int) -> None:
        """Re-centre node ``k`` in place, after the edges queued before."""
        self.pending_recentre.append(k)

    def drop_node_edges(self) -> None:
        """Drop the queued edges that would add a node (a prefix, re-centring): the tree is full."""
        self.pending_partial, self.pending_recentre = None, []

    def take_goal(self) -> int | None:
        """The node whose edge to X_goal is owed (taken off the queue), or None."""
        k, self.pending_goal = self.pending_goal, None
        return k

    def take_partial(self) -> SearchEdge | None:
        e, self.pending_partial = self.pending_partial, None
        return e

    def take_recentre(self) -> int | None:
        return self.pending_recentre.pop(0) if self.pending_recentre else None

    @property
    def idle(self) -> bool:
        """No edge owed: the next edge is a candidate drawn."""
        return (
            self.pending_goal is None and self.pending_partial is None and not self.pending_recentre
        )

    def hand_over(self) -> None:
        """Another search grows the tree from here: its budget and its stall count start now."""
        self.budget_from = self.improved_at = self.candidates

    # -- the end -------------------------------------------------------------------------------

    def reach_goal(self, k: int, edge: PathEdge) -> None:
        """The search is done: ``edge`` from node ``k`` reached X_goal."""
        self.goal_edge, self.goal_from = edge, k

    def reach_goal_region(self, k: int) -> None:
        """The search is done at subgoal ``k``, inside ``planner.goal_tolerance``."""
        self.goal_node = k

    @property
    def done(self) -> bool:
        return self.goal_edge is not None or self.goal_node is not None

    def solution(self) -> tuple[list[int], list[PathEdge]]:
        """The path's nodes from the root and its edges (then the goal edge, if one ended the
        search); ([], []) while not done."""
        k = self.goal_from if self.goal_edge is not None else self.goal_node
        if k is None:
            return [], []
        nodes = self.path_to(k)
        path = [self.edge_into[j] for j in nodes[1:]]
        if self.goal_edge is not None:
            path.append(self.goal_edge)
        return nodes, path
