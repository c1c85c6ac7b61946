"""Refinement's first step: the shortcut search through a path's nodes (host-side driver).

From X_0 with the hand state q_0, one batched REACHABLE call tries the edges X_0 -> X_j to
every later node; the farthest feasible one is taken and the search goes on from X_j with the
hand state that edge reached, depth first, back to the next-farthest choice where nothing is
feasible (docs/refinement.md, "Shortcuts").
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from .path import Path, PathEdge


class BatchedReach(Protocol):
    """What the search needs of a :class:`~jaxmanip.planning.refine.Refiner`: its ``batch``
    (edges per call), the default duration ``dT_default`` [s], one batched REACHABLE call and
    the edge a row of its answer gives."""

    batch: int
    dT_default: float

    def reach_batch(self, params, p_A, R_A, p_B, R_B, q_A, dT, live=None) -> dict: ...

    def path_edge(self, out: dict, i: int, dT: float) -> PathEdge: ...


class Hop(NamedTuple):
    """One edge of a shortcut path: to node ``j`` of the input, the ``edge`` and its ``cost``."""

    j: int
    edge: PathEdge
    cost: float


def shortcut_path(reach: BatchedReach, path: Path, q0, max_calls: int, params) -> Path | None:
    """The shortcut path through ``path``'s nodes from hand state ``q0`` (J,), or None when the
    search found none within ``max_calls`` REACHABLE calls. An original edge X_i -> X_{i+1}
    keeps its duration; a shortcut lasts ``dT_default``. ``params``: the local planner's."""
    n = path.n_edges
    P, Rn = path.nodes_pos, path.nodes_rot
    calls = [0]

    def feasible_from(i: int, q) -> list[Hop] | None:
        """The feasible edges from node ``i``, farthest first; None once the calls are spent."""
        targets = list(range(n, i, -1))  # farthest first
        feasible: list[Hop] = []
        for c in range(0, len(targets), reach.batch):
            if calls[0] >= max_calls:
                return None
            js = targets[c : c + reach.batch]
            k = len(js)
            dT = np.array([path.dT[i] if j == i + 1 else reach.dT_default for j in js])
            out = reach.reach_batch(
                params,
                np.broadcast_to(P[i], (k, 3)),
                np.broadcast_to(Rn[i], (k, 3, 3)),
                P[js],
                Rn[js],
                np.broadcast_to(q, (k, len(q))),
                dT,
            )
            calls[0] += 1
            feasible += [Hop(j, reach.path_edge(out, r, dT[r]), out["edge_cost"][r])
                         for r, j in enumerate(js) if out["reachable"][r]]  # fmt: skip
        return feasible

    def visit(i: int, q) -> list[Hop] | None:
        feasible = feasible_from(i, q)
        if feasible is None:
            return None
        for hop in feasible:
            if hop.j == n:
                return [hop]
            rest = visit(hop.j, hop.edge.q_B)
            if rest is not None:
                return [hop, *rest]
        return None

    chain = visit(0, np.asarray(q0, np.float64))
    if chain is None:
        return None
    idx = [0] + [h.j for h in chain]
    return Path(
        nodes_pos=P[idx].copy(),
        nodes_rot=Rn[idx].copy(),
        dT=np.array([h.edge.dT for h in chain]),
        costs=np.array([h.cost for h in chain]),
        edges=[h.edge for h in chain],
    )
