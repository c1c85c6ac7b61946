"""A path's runs refined one by one (host-side driver).

Refinement keeps every regrasp edge (a finger lifted, mode code 2) as it is and refines the runs
of other edges between them on their own, each by the shortcut search and then the optimiser,
from the hand state the segment before it ends in (docs/refinement.md, "Regrasp edges"). Here:
a :class:`~jaxmanip.planning.path.Path` cut into those segments and joined again, and the walk
over its runs (:func:`refine_runs`).
"""

from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple, Protocol

import numpy as np

from ..kernels.contact import LIFTED
from .path import Path, PathEdge


class Segment(NamedTuple):
    """Edges ``a .. b - 1`` of a path; ``fixed``: a regrasp edge, alone, kept as it is."""

    a: int
    b: int
    fixed: bool


def edge_cost(t, tau, W) -> float:
    """J of eq. (20) for one edge from its samples: the trapezoid rule over ``t`` (T,) of
    ``tau^T W tau`` (``tau`` (T, J), ``W`` (J,)), as REACHABLE integrates it."""
    L = np.einsum("kj,j,kj->k", tau, np.asarray(W, np.float64), tau)
    return float(np.sum(0.5 * (L[1:] + L[:-1]) * np.diff(t)))


def is_regrasp(edge: PathEdge) -> bool:
    """Whether an edge is a regrasp edge (a finger lifted: mode code 2), fixed in refinement."""
    return bool(np.any(np.asarray(edge.mode) == LIFTED))


def sub_path(path: Path, a: int, b: int) -> Path:
    """Edges ``a .. b - 1`` of ``path`` as a :class:`Path` (nodes ``a .. b``; the same arrays)."""
    return Path(
        nodes_pos=path.nodes_pos[a : b + 1],
        nodes_rot=path.nodes_rot[a : b + 1],
        dT=path.dT[a:b],
        costs=path.costs[a:b],
        edges=path.edges[a:b],
    )


def join_paths(parts: list[Path]) -> Path:
    """Consecutive paths, each starting at the node the one before ends at, as one path (the
    shared nodes once)."""
    return Path(
        nodes_pos=np.concatenate([parts[0].nodes_pos[:1]] + [p.nodes_pos[1:] for p in parts]),
        nodes_rot=np.concatenate([parts[0].nodes_rot[:1]] + [p.nodes_rot[1:] for p in parts]),
        dT=np.concatenate([p.dT for p in parts]),
        costs=np.concatenate([p.costs for p in parts]),
        edges=[e for p in parts for e in p.edges],
    )


def segments(path: Path) -> list[Segment]:
    """``path``'s edges as consecutive :class:`Segment` s: each regrasp edge alone (``fixed``),
    the runs of other edges between them."""
    out: list[Segment] = []
    a = 0
    for e, edge in enumerate(path.edges):
        if is_regrasp(edge):
            if e > a:
                out.append(Segment(a, e, False))
            out.append(Segment(e, e + 1, True))
            a = e + 1
    if a < path.n_edges:
        out.append(Segment(a, path.n_edges, False))
    return out


class RunRefiner(Protocol):
    """What the walk needs of a :class:`~jaxmanip.planning.refine.Refiner`: its two steps."""

    def shortcut(self, path: Path, q0, max_calls: int = 12, params=None) -> Path | None: ...

    def optimise(self, path: Path, q0, settings, on_iteration=None, params=None): ...


@dataclasses.dataclass
class Runs:
    """What refining a path's runs one by one gave (:func:`refine_runs`): the ``parts`` (runs
    refined or kept, regrasp edges as they were), per stage the whole path's cost after it
    (``totals``) and the stages that ran (``ran``), the optimiser's ``history``, the runs kept
    as they were (``kept``, ``[first, last]`` input edges), the shortcuts' time [s] and whether
    any run changed."""

    parts: list[Path] = dataclasses.field(default_factory=list)
    totals: dict[str, float] = dataclasses.field(
        default_factory=lambda: {"shortcut": 0.0, "optimised": 0.0}
    )
    ran: set[str] = dataclasses.field(default_factory=set)
    history: list[dict] = dataclasses.field(default_factory=list)
    kept: list[list[int]] = dataclasses.field(default_factory=list)
    shortcut_s: float = 0.0
    changed: bool = False


class RunResult(NamedTuple):
    """One run refined (:func:`refine_run`): the cheapest ``path`` found (the run itself, the
    same object, when nothing beat it), the cost after each stage run (and ``before_shortcut``
    / ``before_optimised``: the cost each stage started from), the optimiser's ``history`` and
    the shortcut's time [s]."""

    path: Path
    stages: dict[str, float]
    history: list[dict]
    shortcut_s: float


def refine_runs(rf: RunRefiner, original: Path, q, s, on_iteration, params, tol: float) -> Runs:
    """Each run of ``original`` between regrasp edges refined on its own (:func:`refine_run`,
    settings ``s``) from the hand state the segment before it ends in (``q`` (J,) for the
    first); a run ending at a regrasp edge keeps its refinement only where it ends in that
    edge's start state within ``tol`` (:func:`same_end`). ``on_iteration(it, cost)`` gets the
    whole path's cost. Per stage the whole path's cost after it: a run that did not run the
    stage as it entered it, a run kept as it was its own cost."""
    segs = segments(original)
    has_fixed = any(seg.fixed for seg in segs)
    w = Runs()
    for a, b, is_fixed in segs:
        run = sub_path(original, a, b)
        if is_fixed:
            for k in w.totals:
                w.totals[k] += run.cost
        else:
            report = on_iteration
            if on_iteration is not None and has_fixed:  # the whole path's cost, not the run's
                rest = sum(p.cost for p in w.parts) + float(np.sum(original.costs[b:]))
                report = lambda it, cost, rest=rest: on_iteration(it, cost + rest)  # noqa: E731
            r = refine_run(rf, run, q, s, report, params)
            w.shortcut_s += r.shortcut_s
            w.history += r.history
            w.ran |= r.stages.keys() & w.totals.keys()
            refined, run_stages = r.path, r.stages
            if refined is not run and b < original.n_edges and not same_end(refined, run, tol):
                w.kept.append([a, b - 1])  # the regrasp edge after it would not start there
                refined = run
                run_stages = {"before_" + k: run.cost for k in w.totals}
            for k in w.totals:
                w.totals[k] += run_stages.get(k, run_stages["before_" + k])
            w.changed |= refined is not run
            run = refined
        w.parts.append(run)
        q = np.asarray(run.edges[-1].q_B, np.float64)
    return w


def refine_run(rf: RunRefiner, run: Path, q0, s, on_iteration, params) -> RunResult:
    """One run (a path without regrasp edges) from hand state ``q0``: shortcut, then optimise
    (:class:`RunResult`), never costlier than the run. ``on_iteration`` as the optimiser's."""
    t0 = time.perf_counter()
    stages = {"before_shortcut": run.cost}
    current = run
    if s.shortcut and run.n_edges > 1:
        short = rf.shortcut(run, q0, s.max_shortcut_calls, params)
        if short is not None:
            stages["shortcut"] = short.cost
            if short.n_edges < run.n_edges or short.cost < run.cost:
                current = short
    t_short = time.perf_counter() - t0
    history: list[dict] = []
    stages["before_optimised"] = current.cost
    if s.iterations > 0:
        opt, history = rf.optimise(current, q0, s, on_iteration, params)
        stages["optimised"] = opt.cost
        if opt.cost < current.cost:
            current = opt
    if current.cost > run.cost:  # never worse than the run's input
        current = run
    return RunResult(current, stages, history, t_short)


def same_end(path: Path, run: Path, tol: float) -> bool:
    """Whether ``path`` ends in ``run``'s last hand state (and at rest) within ``tol`` (joint
    positions and rates): what a fixed regrasp edge after the run starts from."""
    end, want = path.edges[-1], run.edges[-1]
    return bool(
        np.allclose(end.q[-1], want.q[-1], rtol=0.0, atol=tol)
        and np.allclose(end.qd[-1], want.qd[-1], rtol=0.0, atol=tol)
    )
