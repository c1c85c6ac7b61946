"""Path refinement: shorter, cheaper plans from the batched local planner (host-side driver).

The whole path is improved with REACHABLE itself as the oracle, every candidate checked in full
(all checks of :func:`jaxmanip.planning.local_planner.reachable`), so the result is feasible by
the planner's own verdicts and never costlier than its input (docs/refinement.md):

1. shortcut (:meth:`Refiner.shortcut`, :mod:`jaxmanip.planning.refine_shortcut`): the farthest
   feasible edges through the path's nodes, depth first;
2. subgoal refinement (:meth:`Refiner.optimise`, :mod:`jaxmanip.planning.refine_optimise`): the
   intermediate subgoals and the edge durations moved by SPSA and Adam on eq. 20's total cost.

Regrasp edges (mode code 2) are fixed: the path is split at them into runs
(:mod:`jaxmanip.planning.refine_runs`), each refined on its own; a run that ends at a regrasp
edge keeps its refinement only where it ends in the hand state that edge starts from
(docs/refinement.md, "Regrasp edges"). Every REACHABLE call has the refiner's batch size, so the
local planner compiles once per :class:`Refiner`; a seed gives the same refinement on the same
machine. The output is a normal plan file (:func:`refined_arrays`) whose ``meta.refine`` says
how it was made and from which plan.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import JaxmanipError
from ..kernels._pytree import replace
from ..kernels.hand import HandModel
from .local_planner import Edge, LocalPlannerParams, reachable
from .path import REACH_FIELDS, SAMPLE_FIELDS, Path, PathEdge, switches
from .refine_optimise import Programs, optimise
from .refine_runs import edge_cost, join_paths, refine_runs, segments
from .refine_shortcut import shortcut_path


@dataclasses.dataclass(frozen=True)
class RefineSettings:
    """How a path is refined (host-side; nothing here is traced).

    iterations: optimiser iterations at most (0: shortcut only); seed: of the perturbations;
    plate_margin [m]: every new edge keeps its contacts this far inside the plate edges
    (REACHABLE's ``contact.plate_margin`` during the refinement; None: the plan's own);
    shortcut / durations: whether to shortcut, whether edge durations are parameters;
    sigma: perturbation size, lr: Adam's step, both in parameter units; pos_scale [m],
    rot_scale [rad], dT_scale [log s]: one parameter unit; patience: stop after this many
    iterations without a better path; min_step: stop once the step has been halved below
    this fraction of ``lr``; max_shortcut_calls: REACHABLE calls the shortcut search may make.
    """

    iterations: int = 10
    seed: int = 0
    shortcut: bool = True
    durations: bool = True
    sigma: float = 0.5
    lr: float = 0.5
    pos_scale: float = 0.01
    rot_scale: float = 0.05
    dT_scale: float = 0.1
    patience: int = 3
    min_step: float = 0.05
    max_shortcut_calls: int = 12
    plate_margin: float | None = None

    def __post_init__(self):
        for name in ("iterations", "seed", "patience", "max_shortcut_calls"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 0:
                raise JaxmanipError(f"refine {name} must be an integer >= 0, got {v!r}")
        for name in ("sigma", "lr", "pos_scale", "rot_scale", "dT_scale", "min_step"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise JaxmanipError(f"refine {name} must be a number > 0, got {v!r}")
        m = self.plate_margin
        if m is not None and not (isinstance(m, (int, float)) and math.isfinite(m) and m >= 0):
            raise JaxmanipError(f"refine plate_margin must be a number >= 0, got {m!r}")


# ----------------------------------------------------------------------------- a read plan


def plan_digest(plan) -> str:
    """sha256 (hex) of a :class:`~jaxmanip.io.plan.Plan`'s sample, mode and node arrays, in
    :data:`planfile.KEYS` order (the same for a plan read from a file and the arrays it was
    written from)."""
    from ..io.planfile import KEYS

    arrays = {k: getattr(plan.samples, k) for k in SAMPLE_FIELDS + ("edge",)}
    arrays.update(mode=plan.edges.mode, nodes_pos=plan.nodes.pos, nodes_rot=plan.nodes.rot)
    h = hashlib.sha256()
    for k in KEYS:
        if k == "meta":
            continue
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode())
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def path_of_plan(plan, W) -> Path:
    """The :class:`~jaxmanip.planning.path.Path` a :class:`~jaxmanip.io.plan.Plan` holds (its
    samples, split at the edge boundaries), each edge's cost by :func:`edge_cost` with weights
    ``W`` (J,)."""
    edges = [
        PathEdge.from_samples(plan, plan.edges.samples(e), plan.edges.mode[e])
        for e in range(len(plan.edges))
    ]
    return Path(
        nodes_pos=np.asarray(plan.nodes.pos, np.float64),
        nodes_rot=np.asarray(plan.nodes.rot, np.float64),
        dT=np.asarray([d.dT for d in edges]),
        costs=np.asarray([edge_cost(d.t, d.tau, W) for d in edges]),
        edges=edges,
    )


MARGIN_NAMES = {
    "friction cones": "cone_N",  # min over samples of mu f_n - |f_t| [N]
    "contact inside plate": "plate",  # 1 - max |u|/half, |v|/half (fraction of the half size)
    "joint limits": "joint_rad",  # least distance to a joint limit [rad]
    "torque limits": "torque",  # 1 - max |tau| / effort
}


def margins(checks) -> dict:
    """The worst constraint margins of a plan, :func:`jaxmanip.check.check_plan`'s own numbers
    (:class:`~jaxmanip.check.Check` ``margin``): ``cone_N`` (least ``mu f_n - |f_t|`` [N]),
    ``plate`` (1 - the largest contact coordinate over the plate's half size), ``joint_rad``
    (least distance to a joint limit), ``torque`` (1 - the largest ``|tau|`` / effort); ``ok``
    whether every check passed."""
    out: dict[str, float | bool | None] = {v: None for v in MARGIN_NAMES.values()}
    for c in checks:
        if c.name in MARGIN_NAMES:
            out[MARGIN_NAMES[c.name]] = c.margin
    out["ok"] = all(c.ok for c in checks)
    return out


def _same_structure(a, b) -> bool:
    """Whether two pytrees have one structure (static fields included): one compiled program."""
    sa: object = jax.tree.structure(a)
    return sa == jax.tree.structure(b)


# ----------------------------------------------------------------------------- the refiner


class Refiner:
    """Refines plans of one config: REACHABLE compiled once for a batch of ``batch`` edges and
    reused for every call, plan and seed (``batch >= 3``: the centre and at least one antithetic
    pair per iteration; more rows, more pairs). ``compile_s``: the compile time."""

    def __init__(self, cfg, model: HandModel, batch: int = 7):
        if int(batch) < 3:
            raise JaxmanipError(f"refine batch must be >= 3, got {batch}")
        from .params import params_from_config

        self.model, self.batch = model, int(batch)
        self._use(cfg, params_from_config(cfg, model))
        J = model.n_joints
        lo, hi = np.asarray(model.lower, np.float64), np.asarray(model.upper, np.float64)
        # the hand state of an unused row: beyond the upper limits, so it fails at sample 0
        self._q_dead = hi + 0.5 * (hi - lo) + 0.1
        E = self.batch
        t0 = time.perf_counter()
        eye = np.broadcast_to(np.eye(3), (E, 3, 3))
        dummy = dict(p_A=np.zeros((E, 3)), R_A=eye, p_B=np.zeros((E, 3)), R_B=eye,
                     q_A=np.zeros((E, J)), dT=np.ones(E))  # fmt: skip
        self._reach = reachable.lower(model, self.params, Edge(**jax.device_put(dummy))).compile()
        self.compile_s = time.perf_counter() - t0
        self.programs = Programs()
        self.calls = 0

    def set_config(self, cfg) -> None:
        """Refine plans of ``cfg`` with the program already compiled: ``cfg`` may differ from
        the refiner's in every traced number (object, friction, tolerances, weights, durations)
        but not in what decides the compiled shapes (JaxmanipError)."""
        from .params import params_from_config

        params = params_from_config(cfg, self.model)
        if not _same_structure(params, self.params):
            raise JaxmanipError(f"{cfg.path}: changes the compiled refiner; build a new Refiner")
        self._use(cfg, params)

    def _use(self, cfg, params: LocalPlannerParams) -> None:
        self.cfg, self.params = cfg, params
        self.modes = np.array(params.modes)
        self.W = np.asarray(cfg.cost.torque_weights, np.float64)
        self.dT_default = float(cfg.trajectory.dT)
        self.dT_lo, self.dT_hi = (float(x) for x in cfg.trajectory.dT_range)

    # -- one batched call ------------------------------------------------------------------

    def reach_batch(self, params, p_A, R_A, p_B, R_B, q_A, dT, live=None) -> dict:
        """REACHABLE with ``params`` (the refiner's, or with another plate margin) on up to
        ``batch`` edges (n rows: ``p_A (n, 3), R_A (n, 3, 3), p_B, R_B, q_A (n, J), dT (n,)``;
        rows beyond them, and rows not ``live``, carry an edge that fails at its first sample).
        Host arrays of the first n rows back: the ReachResult fields of the sample arrays,
        ``reachable``, ``best``, ``cost``, ``q_B`` (n, J) and ``edge_cost`` (n,) (inf where
        unreachable)."""
        E, n = self.batch, len(dT)
        if n > E:
            raise ValueError(f"{n} edges in a batch of {E}")
        live = np.ones(n, bool) if live is None else np.asarray(live, bool)
        pad = lambda a, fill: np.concatenate([a, np.broadcast_to(fill, (E - n, *a.shape[1:]))])  # noqa: E731
        q = np.where(live[:, None], q_A, self._q_dead)
        fields: dict[str, Any] = dict(
            p_A=pad(np.asarray(p_A, np.float64), p_A[0]),
            R_A=pad(np.asarray(R_A, np.float64), R_A[0]),
            p_B=pad(np.asarray(p_B, np.float64), p_A[0]),
            R_B=pad(np.asarray(R_B, np.float64), R_A[0]),
            q_A=pad(np.asarray(q, np.float64), self._q_dead),
            dT=pad(np.asarray(dT, np.float64), np.float64(self.dT_default)),
        )
        res = self._reach(self.model, params, Edge(**fields))  # numpy in: no device_put
        self.calls += 1
        out = {
            k: np.asarray(getattr(res, k))[:n]
            for k in (*REACH_FIELDS.values(), "reachable", "best", "cost")
        }
        out["q_B"] = out["q"][:, -1]
        out["reachable"] = out["reachable"] & live
        out["edge_cost"] = np.where(
            out["reachable"], out["cost"][np.arange(n), out["best"]], np.inf
        )
        return out

    def path_edge(self, out: dict, i: int, dT: float) -> PathEdge:
        """Row ``i`` of a :meth:`reach_batch` answer as a path edge, in its best mode."""
        return PathEdge.from_reach(out, i, self.modes[int(out["best"][i])], dT)

    def evaluate(self, pos, rot, dT, q0, params=None):
        """Paths side by side (``pos (P, m+1, 3), rot (P, m+1, 3, 3), dT (P, m)``, P <= batch)
        from hand state ``q0``: edge e of every path in one call, its q_A the q_B the path's
        edge e - 1 reached. Returns ``(cost (P,) (inf where an edge is infeasible), outs)``
        (``outs``: per edge the call's host arrays, for :meth:`path_from`). ``params``: the
        local planner's (default: the refiner's)."""
        params = self.params if params is None else params
        P, m = dT.shape
        q = np.broadcast_to(np.asarray(q0, np.float64), (P, len(q0))).copy()
        alive = np.ones(P, bool)
        cost = np.zeros(P)
        outs = []
        for e in range(m):
            out = self.reach_batch(
                params, pos[:, e], rot[:, e], pos[:, e + 1], rot[:, e + 1], q, dT[:, e], alive
            )
            alive = out["reachable"]
            cost = cost + np.where(alive, out["edge_cost"], 0.0)
            q = out["q_B"]
            outs.append(out)
            if not alive.any():
                break
        return np.where(alive, cost, np.inf), outs

    def path_from(self, pos, rot, dT, outs, i) -> Path:
        """Row ``i`` of an :meth:`evaluate` batch as a :class:`Path`."""
        m = dT.shape[1]
        return Path(
            nodes_pos=np.asarray(pos[i], np.float64).copy(),
            nodes_rot=np.asarray(rot[i], np.float64).copy(),
            dT=np.asarray(dT[i], np.float64).copy(),
            costs=np.array([outs[e]["edge_cost"][i] for e in range(m)]),
            edges=[self.path_edge(outs[e], i, dT[i, e]) for e in range(m)],
        )

    # -- the two steps -----------------------------------------------------------------------

    def shortcut(self, path: Path, q0, max_calls: int = 12, params=None) -> Path | None:
        """The shortcut path through ``path``'s nodes from hand state ``q0``, or None when the
        search found none within ``max_calls`` REACHABLE calls
        (:func:`~jaxmanip.planning.refine_shortcut.shortcut_path`). ``params``: the local
        planner's (default: the refiner's)."""
        params = self.params if params is None else params
        return shortcut_path(self, path, q0, max_calls, params)

    def optimise(self, path: Path, q0, settings: RefineSettings, on_iteration=None, params=None):
        """Lower ``path``'s total cost (:func:`~jaxmanip.planning.refine_optimise.optimise`).
        Returns ``(best path, history)``: per iteration the best cost so far, the centre's
        cost, the step scale and the pairs that gave a gradient. ``on_iteration(it,
        best_cost)`` after each; ``params``: the local planner's (default: the refiner's)."""
        return optimise(self, path, q0, settings, on_iteration, params)

    # -- both -----------------------------------------------------------------------------------

    def refine(
        self,
        plan,
        settings: RefineSettings | None = None,
        on_iteration=None,
        check: bool = True,
        source: str | None = None,
    ) -> Refinement:
        """Refine a :class:`~jaxmanip.io.plan.Plan` (:func:`jaxmanip.io.planfile.as_plan`):
        shortcut, then optimise (each run between regrasp edges on its own, ``on_iteration(it,
        best cost of the whole path)`` after each of a run's iterations), then (``check``) the
        policy every caller shares: both plans go through :func:`jaxmanip.check.check_plan`,
        and a refined plan that fails where its input passed is dropped for the input's path
        (``info.rejected_by_check`` names the checks).

        Returns a :class:`Refinement`: the path kept (the plan's own when nothing beat it or
        the check rejected it; ``info.changed`` says which), :class:`RefineInfo` and the plan
        file's arrays (:func:`refined_arrays`, ``source`` the input's file name). Host-side."""
        s = settings or RefineSettings()
        params = self.params
        if s.plate_margin is not None:  # a traced number: nothing recompiles
            params = replace(params, plate_margin=jnp.asarray(s.plate_margin, jnp.float64))
        path, info = self._search(plan, s, on_iteration, params)
        if check:
            path, info = self._check(plan, path, info, source)
        return Refinement(path, info, refined_arrays(plan, path, info, source))

    def _search(self, plan, s: RefineSettings, on_iteration, params) -> tuple[Path, RefineInfo]:
        """Shortcut, then optimise, each run between regrasp edges on its own
        (:func:`~jaxmanip.planning.refine_runs.refine_runs`); the cheapest path, never costlier
        than the input's."""
        from ..check import TOL

        t0 = time.perf_counter()
        calls0 = self.calls
        original = path_of_plan(plan, self.W)
        fixed = [seg.a for seg in segments(original) if seg.fixed]
        q0 = np.asarray(plan.samples.q[0], np.float64)  # the hand state the path starts from
        runs = refine_runs(self, original, q0, s, on_iteration, params, TOL["continuity"])
        stages: dict[str, float] = {"input": original.cost}
        stages.update({k: v for k, v in runs.totals.items() if k in runs.ran})
        current = join_paths(runs.parts) if runs.changed else original
        # never worse in cost than the input; a shortcut with fewer edges is kept at equal cost
        if current.cost > original.cost:
            current = original
        info = RefineInfo(
            changed=current is not original,
            cost_before=original.cost,
            cost_after=current.cost,
            edges_before=original.n_edges,
            edges_after=current.n_edges,
            duration_before=original.duration,
            duration_after=current.duration,
            stages=stages,
            iterations=len(runs.history),
            history=runs.history,
            calls=self.calls - calls0,
            batch=self.batch,
            time_s=time.perf_counter() - t0,
            shortcut_s=runs.shortcut_s,
            compile_s=self.compile_s,
            settings=dataclasses.asdict(s),
            fixed_edges=fixed or None,
            kept_runs=runs.kept or None,
        )
        return current, info

    def _check(self, plan, path: Path, info: RefineInfo, source) -> tuple[Path, RefineInfo]:
        """check_plan on the input and on the plan file the refinement writes; the input's
        path when the refined plan fails and the input passes. Returns the path kept and
        ``info`` with the margins (and the rejection)."""
        from ..check import check_plan
        from ..io.planfile import as_plan

        before = margins(check_plan(plan))
        checks = check_plan(as_plan(refined_arrays(plan, path, info, source)))
        after = margins(checks)
        if before["ok"] and not after["ok"]:  # never worse: the input path, which passes
            path = path_of_plan(plan, self.W)
            info = dataclasses.replace(
                info,
                changed=False,
                cost_after=path.cost,
                edges_after=path.n_edges,
                duration_after=path.duration,
                rejected_by_check=[c.name for c in checks if not c.ok],
            )
            after = before
        return path, dataclasses.replace(info, margins_before=before, margins_after=after)


@dataclasses.dataclass
class RefineInfo:
    """What a refinement did, the plan file's ``meta.refine`` (:meth:`record`): cost (eq. 20),
    edges and duration [s] ``_before`` and ``_after``; ``changed``: a new path was kept;
    ``stages``: the cost after each stage run (``input``, ``shortcut``, ``optimised``; with
    regrasp edges the whole path's, each run as that stage left it, or as it was where it is
    in ``kept_runs``); ``iterations`` run (over all runs) and their ``history`` (per iteration:
    best cost, centre cost, step, pairs); REACHABLE ``calls`` of ``batch`` edges; ``time_s``,
    ``shortcut_s``, ``compile_s`` [s]; ``settings`` (:class:`RefineSettings` as a dict); from
    the check (:meth:`Refiner.refine`): ``margins_before`` / ``margins_after`` (:func:`margins`)
    and ``rejected_by_check`` (the failed checks' names when the refined path was dropped); for
    a path with regrasp edges: ``fixed_edges`` (the input's regrasp edges, kept as they are) and
    ``kept_runs`` (``[first, last]`` input edges of each run whose refinement was dropped
    because it did not end in the hand state the next regrasp edge starts from)."""

    changed: bool
    cost_before: float
    cost_after: float
    edges_before: int
    edges_after: int
    duration_before: float
    duration_after: float
    stages: dict
    iterations: int
    history: list
    calls: int
    batch: int
    time_s: float
    shortcut_s: float
    compile_s: float
    settings: dict
    rejected_by_check: list[str] | None = None
    margins_before: dict | None = None
    margins_after: dict | None = None
    fixed_edges: list[int] | None = None
    kept_runs: list[list[int]] | None = None

    def record(self) -> dict:
        """The JSON-ready ``meta.refine`` fields: every field (the history as its best costs;
        the check's fields only when the check ran)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "history"}
        optional = (
            "rejected_by_check",
            "margins_before",
            "margins_after",
            "fixed_edges",
            "kept_runs",
        )
        d = {k: v for k, v in d.items() if not (k in optional and v is None)}
        d["history"] = [h["best"] for h in self.history]  # last, as the dicts of before
        return _jsonable(d)

    @property
    def check_ok(self) -> bool | None:
        """Whether the kept plan passes check (None when the check did not run)."""
        return None if self.margins_after is None else bool(self.margins_after["ok"])


@dataclasses.dataclass
class Refinement:
    """A refinement's outcome: the ``path`` kept, its ``info`` and the plan file's ``arrays``
    (:func:`refined_arrays`)."""

    path: Path
    info: RefineInfo
    arrays: dict


def refined_arrays(plan, path: Path, info: RefineInfo, source: str | None = None) -> dict:
    """The plan file's arrays for a refined ``path`` of ``plan`` (a
    :class:`~jaxmanip.io.plan.Plan`): meta as the input's (config, model, seed, planning counts,
    solver), the path's own counts (edges, switches, mode sequence), no ``tree`` (the refined
    path's subgoals are not the tree's nodes), and ``refine``: ``info`` plus where it came from
    (``source`` file name, ``source_sha256`` of the plan's arrays, :func:`plan_digest`)."""
    import json

    from .. import __version__
    from ..io.planfile import FORMAT_VERSION, path_arrays

    out = path_arrays(path.edges)
    out["nodes_pos"] = np.asarray(path.nodes_pos, np.float64)
    out["nodes_rot"] = np.asarray(path.nodes_rot, np.float64)
    meta = {k: v for k, v in plan.meta.to_dict().items() if k != "tree"}
    seq = path.mode_sequence
    meta.update(
        edges=len(seq),
        mode_sequence=seq,
        switches=switches(seq),
        version=__version__,
        format=FORMAT_VERSION,
    )
    meta["refine"] = {
        **info.record(),
        "source": source,
        "source_sha256": plan_digest(plan),
        "source_refine": plan.meta.refine,  # a plan refined again keeps what the first said
    }
    out["meta"] = np.array(json.dumps(_jsonable(meta)))
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.generic,)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def refine_plan(plan, settings: RefineSettings | None = None, batch: int = 7, refiner=None):
    """Python API: refine a plan (a plan file's path, a :class:`~jaxmanip.io.plan.Plan` or a
    dict of a file's arrays) with a new :class:`Refiner` (or the given one), checked as
    :meth:`Refiner.refine` checks; returns ``(arrays of the refined plan file, info)``: the
    arrays of :mod:`jaxmanip.io.planfile` (K samples, E edges: t (K,), q (K, J), mode (E, F),
    ...) for :func:`~jaxmanip.io.planfile.write_plan`, and ``info`` (:class:`RefineInfo`) with
    cost, edges and duration before and after. Host-side (the REACHABLE calls inside are
    jitted, compiled once per Refiner)."""
    from ..io.planfile import as_plan, plan_model

    source = str(plan) if isinstance(plan, (str, os.PathLike)) else None
    plan = as_plan(plan)
    if refiner is None:
        cfg, model = plan_model(plan)
        refiner = Refiner(cfg, model, batch=batch)
    r = refiner.refine(plan, settings, source=source)
    return r.arrays, r.info
