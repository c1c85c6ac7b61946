"""One batched REACHABLE call of a search, host-side: the batch of edges sent (fixed size B,
the rows a search does not use filled with an edge that fails at once) and REACHABLE's answer
read back. Both searches use it: the paper's tree (:mod:`jaxmanip.planning.tree`) and the
object-path search (:mod:`jaxmanip.planning.path_search`); docs/search.md, "Lockstep".
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from .local_planner import Edge, ReachResult
from .path import PathEdge


class EdgeRow(NamedTuple):
    """One edge of a batch: from the object pose ``p_A (3,)``, ``R_A (3, 3)`` with the hand at
    ``q_A (J,)`` to ``p_B``, ``R_B`` in ``dT`` [s]."""

    p_A: np.ndarray
    R_A: np.ndarray
    q_A: np.ndarray
    p_B: np.ndarray
    R_B: np.ndarray
    dT: float


def edge_batch(B: int, rows: Sequence[tuple[int, EdgeRow]], x0, R0, q0) -> Edge:
    """The batch's :class:`~jaxmanip.planning.local_planner.Edge` (numpy, (B, ...)): ``rows``
    as (row index, :class:`EdgeRow`) pairs; the other rows carry X_init -> X_init (``x0 (3,)``,
    ``R0 (3, 3)``, ``q0 (J,)``) with a NaN duration, which fails at its first sample, so
    REACHABLE drops it after one chunk (docs/search.md, "Lockstep"). Numpy straight into the
    compiled program: ``jnp.asarray`` would stage each array through an eager identity."""
    pA = np.broadcast_to(x0, (B, 3)).copy()
    RA = np.broadcast_to(R0, (B, 3, 3)).copy()
    pB, RB = pA.copy(), RA.copy()
    qA = np.broadcast_to(q0, (B, len(q0))).copy()
    dT = np.full(B, np.nan)
    for i, r in rows:
        pA[i], RA[i], qA[i] = r.p_A, r.R_A, r.q_A
        pB[i], RB[i], dT[i] = r.p_B, r.R_B, r.dT
    fields: dict[str, Any] = dict(p_A=pA, R_A=RA, p_B=pB, R_B=RB, q_A=qA, dT=dT)
    return Edge(**fields)


@dataclasses.dataclass(frozen=True)
class BatchAnswer:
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

    @functools.cached_property
    def q_B(self) -> np.ndarray:
        """(B, J) the hand at each edge's end (of its chosen mode), on the host."""
        return np.asarray(self.res.q_B, dtype=np.float64)

    @functools.cached_property
    def cost(self) -> np.ndarray:
        """(B,) the chosen mode's cost J of eq. (20) (inf when unreachable), on the host."""
        cost = np.asarray(self.res.cost, dtype=np.float64)
        return np.take_along_axis(cost, self.best[:, None], axis=1)[:, 0]

    def path_edge(self, i: int, modes: np.ndarray, dT: float) -> PathEdge:
        """Row ``i``'s edge as a :class:`~jaxmanip.planning.path.PathEdge` (its chosen mode of
        ``modes`` (N, F))."""
        return PathEdge.from_reach(self.res, i, modes[int(self.best[i])], dT)

    @classmethod
    def of(cls, res: ReachResult) -> BatchAnswer:
        return cls(
            ok=np.asarray(res.reachable),
            best=np.asarray(res.best),
            reason=np.asarray(res.reason),
            first_fail=np.asarray(res.first_fail),
            res=res,
        )
