"""The contact level of the object-path search: the frontier of hand states along the object's
path, host-side. A state is a node of the search tree (the object at rest at a pose on or near
the path, the hand's joints there) with its progress along the path; the frontier keeps every
state and hands out the best few to extend next: furthest along the path first, then the
largest margin, each try of a state counting against it, so that a state whose extensions keep
failing yields to those behind it (backtracking). docs/search.md, "The object-path search".
"""

from __future__ import annotations

import dataclasses
import math

# a state is extended at most this many times (its first try, then jittered retries)
MAX_EXPANSIONS = 6
# the score of a state: progress [waypoints] + MARGIN_WEIGHT x margin - TRY_PENALTY x tries
MARGIN_WEIGHT = 0.5
TRY_PENALTY = 1.0


@dataclasses.dataclass
class PathState:
    """One hand state of the frontier: search-tree ``node``; ``progress`` along the object's
    path in waypoints (k: at waypoint k, fractions between); ``margin`` its least joint /
    plate margin (:func:`jaxmanip.planning.tree.node_margins`, 1 when not computed);
    ``expansions`` tries so far; ``regrasped`` a relocation was tried from it; ``children``
    states it made; ``lifted``: the fingers relocated in a row at its pose to make it (each
    finger at most once per such chain)."""

    node: int
    progress: float
    margin: float = 1.0
    expansions: int = 0
    regrasped: bool = False
    children: int = 0
    lifted: frozenset = frozenset()

    @property
    def target(self) -> int:
        """The next waypoint: the first after its progress."""
        return int(math.floor(self.progress + 1e-9)) + 1

    @property
    def level(self) -> int:
        """Its progress in half waypoints (the frontier keeps a few states per level)."""
        return int(math.floor(2 * self.progress + 1e-9))

    def score(self) -> float:
        return self.progress + MARGIN_WEIGHT * self.margin - TRY_PENALTY * self.expansions


class Frontier:
    """Every state of one search, and which to extend next (module docstring). ``beam``:
    states handed out per call; ``per_level``: states kept per half waypoint (later ones at a
    full level are dropped: their level is explored)."""

    def __init__(self, beam: int, per_level: int, max_chain: int, regrasp_margin: float = 0.0):
        self.beam, self.per_level, self.max_chain = int(beam), int(per_level), int(max_chain)
        self.regrasp_margin = float(regrasp_margin)
        self.states: list[PathState] = []
        self._levels: dict[int, int] = {}

    def room(self, progress: float) -> bool:
        """Whether a state at ``progress`` would be kept (its level not full)."""
        return self._levels.get(PathState(-1, progress).level, 0) < self.per_level

    def add(self, s: PathState, relocation: bool = False) -> bool:
        """Keep ``s`` unless its level is full (a relocation's state always: its chain is
        bounded by ``max_chain``, each finger once); returns whether it was kept."""
        if not relocation and not self.room(s.progress):
            return False
        self._levels[s.level] = self._levels.get(s.level, 0) + 1
        self.states.append(s)
        return True

    def open(self, s: PathState) -> bool:
        """Whether ``s`` may be extended (tries left) or relocated (gaiting, not yet)."""
        return s.expansions < MAX_EXPANSIONS or self.wants_regrasp(s)

    def wants_regrasp(self, s: PathState) -> bool:
        """Whether ``s``'s next turn is a relocation: not relocated from yet, fewer than
        ``max_chain`` fingers relocated in a row at its pose (0: no gaiting), and either tried once
        (HiDex's rule: the fingers move where the current contacts stop advancing) or its
        margin below ``regrasp_margin`` (the tree's rule: before a contact reaches its edge)."""
        low = s.margin < self.regrasp_margin
        return len(s.lifted) < self.max_chain and (s.expansions >= 1 or low) and not s.regrasped

    def select(self) -> list[PathState]:
        """The ``beam`` open states of the best scores (ties: the earlier state)."""
        open_ = [s for s in self.states if self.open(s)]
        open_.sort(key=lambda s: -s.score())
        return open_[: self.beam]

    @property
    def best_progress(self) -> float:
        return max((s.progress for s in self.states), default=0.0)

    def furthest(self) -> list[PathState]:
        """The states at the best progress (where the frontier died, on failure)."""
        best = self.best_progress
        return [s for s in self.states if s.progress >= best - 1e-9]
