"""A solution path and its edges, host-side: what the tree keeps of REACHABLE's answer, what
refinement rewrites and what a plan file stores (docs/design.md, "Plan files"), in one type
each.

:class:`PathEdge` is one edge of a path: the chosen mode's trajectories, T samples including
both ends, under the plan file's names. It is made from REACHABLE's result
(:meth:`PathEdge.from_reach`: the tree and the refiner) or from a read plan's samples
(:meth:`PathEdge.from_samples`), and turned into the plan file's arrays by
:func:`jaxmanip.io.planfile.path_arrays`. :class:`Path` is a feasible path with its nodes,
durations and costs (what refinement works on); :func:`switches` counts mode changes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

# the per-sample fields of an edge, in the plan file's names and order (io.plan.SAMPLE_KEYS,
# which derives from these, adds the edge index after t)
SAMPLE_FIELDS = (
    "t",
    "object_pos",
    "object_rot",
    "q",
    "qd",
    "tau",
    "contact_point",
    "contact_normal",
    "contact_force",
)
# the ReachResult field each sample field comes from (REACHABLE calls the contact forces
# ``force``; everywhere downstream of it they are ``contact_force``)
REACH_FIELDS = {k: ("force" if k == "contact_force" else k) for k in SAMPLE_FIELDS}


@dataclasses.dataclass
class PathEdge:
    """One edge of a path (host, float64 arrays): T samples including both ends, F fingers,
    J joints, times from the edge's start.

    t (T,) [s]; object_pos (T, 3), object_rot (T, 3, 3); q, qd, tau (T, J); contact_point,
    contact_normal, contact_force (T, F, 3) (normal into the object, the force each finger
    exerts on it); mode (F,) int (0 rolling, 1 sliding: OPTIMAL_CM's choice); dT [s].
    """

    t: np.ndarray
    object_pos: np.ndarray
    object_rot: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    contact_point: np.ndarray
    contact_normal: np.ndarray
    contact_force: np.ndarray
    mode: np.ndarray
    dT: float

    @classmethod
    def from_reach(cls, res, i: int, mode, dT) -> PathEdge:
        """Edge ``i`` of a REACHABLE answer: ``res`` a
        :class:`~jaxmanip.planning.local_planner.ReachResult` or a mapping of its field names to host
        arrays (E, T, ...); ``mode`` (F,) the chosen mode. The arrays are copies (a view
        would keep the whole batch alive); indexing happens on the host (indexing a device
        array compiles eager slices)."""
        get = res.__getitem__ if isinstance(res, dict) else lambda k: getattr(res, k)
        arrays = {k: np.asarray(get(src))[i].copy() for k, src in REACH_FIELDS.items()}
        return cls(**arrays, mode=np.array(mode, copy=True), dT=float(dT))

    @classmethod
    def from_samples(cls, plan, idx, mode) -> PathEdge:
        """The edge whose samples are ``idx`` (an index array, in order, or a slice such as
        ``plan.edges.samples(e)``) of a read plan (:class:`jaxmanip.io.plan.Plan`: its
        ``samples``), times shifted to start at 0, ``dT`` its last time; the arrays are copies."""
        arrays = {k: np.array(getattr(plan.samples, k)[idx]) for k in SAMPLE_FIELDS}
        arrays["t"] = arrays["t"] - arrays["t"][0]
        return cls(**arrays, mode=np.asarray(mode, np.int64), dT=float(arrays["t"][-1]))

    @property
    def q_B(self) -> np.ndarray:
        """(J,) the hand at the edge's end."""
        return self.q[-1]

    @property
    def mode_name(self) -> str:
        """The mode's name, e.g. "RRS"."""
        from ..kernels.contact import mode_name  # jax's import only where a name is asked for

        return mode_name(self.mode)


def switches(mode_sequence: Sequence[str]) -> int:
    """Mode changes between consecutive edges of a path, from its mode names (compare the
    paper's Table II "Switching", which appears to count every edge boundary)."""
    seq = list(mode_sequence)
    return sum(a != b for a, b in zip(seq[:-1], seq[1:], strict=True))


@dataclasses.dataclass
class Path:
    """A feasible path (host, float64): nodes X_0..X_m (``nodes_pos (m+1, 3)``, ``nodes_rot
    (m+1, 3, 3)``), durations ``dT (m,)``, per-edge costs ``costs (m,)`` (eq. 20) and the edges
    (:class:`PathEdge`, m of them)."""

    nodes_pos: np.ndarray
    nodes_rot: np.ndarray
    dT: np.ndarray
    costs: np.ndarray
    edges: list[PathEdge]

    @property
    def cost(self) -> float:
        return float(np.sum(self.costs))

    @property
    def n_edges(self) -> int:
        return len(self.dT)

    @property
    def duration(self) -> float:
        return float(np.sum(self.dT))

    @property
    def mode_sequence(self) -> list[str]:
        return [e.mode_name for e in self.edges]
