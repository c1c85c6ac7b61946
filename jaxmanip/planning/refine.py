"""Path refinement (issue 14): shorter, cheaper plans from the batched local planner.

The random tree returns whatever path its samples gave; OPTIMAL_CM (eq. 20) optimised only the
mode of each edge. Here the whole path is improved with REACHABLE itself as the oracle, every
candidate checked in full (all checks of :func:`jaxmanip.planning.local_planner.reachable`), so the result
is feasible by the planner's own verdicts and never costlier than its input:

1. Shortcut (:meth:`Refiner.shortcut`). From X_0 with the hand state q_0, ONE batched REACHABLE
   call tries the edges X_0 -> X_j to every later subgoal and to the goal; the farthest feasible
   one is taken, and the search goes on from X_j with the hand state that edge reached (rolling
   is non-holonomic: the hand state at X_j depends on how it was reached, so the rest of the
   path is re-checked from there, including its original next edge). A node from which nothing
   is feasible sends the search back to the next-farthest choice before it (depth first,
   bounded by ``max_shortcut_calls``); when no path is found, the input path is kept.
2. Subgoal refinement (:meth:`Refiner.optimise`). Parameters: the intermediate subgoals'
   positions and so(3) tangent offsets (``R_k exp(dphi_k)``), and the log of each edge's
   duration (within ``trajectory.dT_range``), in units of ``pos_scale``, ``rot_scale`` and
   ``dT_scale``. The objective is the path's total cost (eq. 20 summed over its edges, each edge
   in its best mode). Its gradient is estimated by simultaneous perturbation (SPSA) from M
   antithetic pairs ``theta +- sigma u`` (u Rademacher), and the centre ``theta`` is moved by Adam
   (optax). Each iteration evaluates the centre and its 2M perturbed paths in one batched
   REACHABLE call per edge of the path (E = batch rows: the edges of a path are evaluated
   sequentially because an edge's end hand state q_B is the next edge's q_A; the paths side by
   side). The best path is replaced only by an evaluated path (centre or perturbed) that is
   feasible in every edge and cheaper; each iteration goes on from the best path, and an
   iteration whose centre was infeasible or no better halves the step and the perturbation.
   Why not autodiff: REACHABLE's loops (``lax.while_loop`` with early exits, in the integrator
   and the force solver) have no reverse mode, and its verdicts are discrete, so the cost is
   not differentiable across the feasibility boundary the optimum tends to sit on. The
   perturbed paths add no calls (they share the centre's batched call); on the CPU a call's time
   still grows with the batch, less than in proportion (bench/bench_refine.py).

Regrasp edges (finger gaiting, DESIGN section 6: an edge with a lifted finger, mode code 2)
are fixed: REACHABLE cannot re-check them (its modes are those of eq. 19, every finger
touching), so they are never shortcut, re-timed, moved or merged, and they reach the output
bit-identical (every sample array; their times shifted by the durations before them). The path
is split at them into runs (the edges between two regrasp edges, or before the first, or after
the last), and each run is refined on its own by the two steps above, from the hand state the
segment before it ends in (the plan's first sample, or the regrasp edge's touchdown) to its own
last node; no edge of the result spans a regrasp edge. A run that ends at a regrasp edge must
also end in the hand state that edge starts from (rolling is non-holonomic: a new path to the
same node arrives with other contacts, from which the fixed regrasp edge would not start), so
its refinement is kept only where its last hand state is that one within
:data:`jaxmanip.check.TOL` ``continuity`` (in practice re-timing alone); else the run stays as it
was (``info.kept_runs``). Only the run ending at the goal is free. Each run gets the whole
budget (``max_shortcut_calls``, ``iterations``); its cost never exceeds its input's.

Every REACHABLE call has the same batch size E (unused rows carry an edge that fails at its
first sample), so the local planner compiles once per :class:`Refiner`; the small helpers
(perturbed poses, the Adam step) compile once per path length. Keys: ``fold_in(PRNGKey(seed),
iteration)``: a seed gives the same refinement on the same machine.

Host-side driver; the output is a normal plan file (:func:`refined_arrays`) whose ``meta.refine``
says how it was made and from which plan.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..errors import JaxmanipError
from ..kernels import geometry
from ..kernels._pytree import replace
from ..kernels.contact import LIFTED
from ..kernels.hand import HandModel
from .local_planner import Edge, LocalPlannerParams, reachable
from .path import REACH_FIELDS, Path, PathEdge, switches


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


def plan_digest(plan: dict) -> str:
    """sha256 (hex) of a plan's sample and node arrays, in :data:`planfile.KEYS` order (the same
    for a plan read from a file and the arrays it was written from)."""
    from ..io.planfile import KEYS

    h = hashlib.sha256()
    for k in KEYS:
        if k == "meta":
            continue
        a = np.ascontiguousarray(plan[k])
        h.update(k.encode())
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def edge_cost(t, tau, W) -> float:
    """J of eq. (20) for one edge from its samples: the trapezoid rule over ``t`` of
    ``tau^T W tau``, as REACHABLE integrates it."""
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


def segments(path: Path) -> list[tuple[int, int, bool]]:
    """``path``'s edges as consecutive segments ``(a, b, fixed)``, edges ``a .. b - 1``: each
    regrasp edge alone (``fixed``), the runs of other edges between them."""
    out: list[tuple[int, int, bool]] = []
    a = 0
    for e, edge in enumerate(path.edges):
        if is_regrasp(edge):
            if e > a:
                out.append((a, e, False))
            out.append((e, e + 1, True))
            a = e + 1
    if a < path.n_edges:
        out.append((a, path.n_edges, False))
    return out


def path_of_plan(plan: dict, W) -> Path:
    """The :class:`~jaxmanip.planning.path.Path` a read plan holds (its samples, split at the edge
    boundaries), each edge's cost by :func:`edge_cost` with weights ``W`` (J,)."""
    edge = np.asarray(plan["edge"])
    edges = []
    for e in range(plan["mode"].shape[0]):
        idx = np.nonzero(edge == e)[0]
        if len(idx) < 2:
            raise JaxmanipError(f"plan edge {e} has {len(idx)} samples")
        edges.append(PathEdge.from_samples(plan, idx, plan["mode"][e]))
    return Path(
        nodes_pos=np.asarray(plan["nodes_pos"], np.float64),
        nodes_rot=np.asarray(plan["nodes_rot"], np.float64),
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


# ----------------------------------------------------------------------------- helpers (jit)


def _member_poses(base_pos, base_rot, base_dT, theta, scales, dT_lo, dT_hi):
    """The paths of parameter rows ``theta (P, d)``, ``d = 6 (m - 1) + m``: intermediate node k
    at ``(p_k + s_p dp_k, R_k exp(s_r dphi_k))``, edge e lasting ``clip(dT_e exp(s_d l_e),
    lo, hi)``; X_0 and X_m stay. Shapes: ``base_pos (m+1, 3), base_rot (m+1, 3, 3), base_dT
    (m,) -> pos (P, m+1, 3), rot (P, m+1, 3, 3), dT (P, m)``."""
    m = base_dT.shape[0]
    P = theta.shape[0]
    x = theta * scales
    n_int = m - 1
    dp = x[:, : 3 * n_int].reshape(P, n_int, 3)
    dr = x[:, 3 * n_int : 6 * n_int].reshape(P, n_int, 3)
    ld = x[:, 6 * n_int :]
    pos = jnp.broadcast_to(base_pos, (P, m + 1, 3))
    rot = jnp.broadcast_to(base_rot, (P, m + 1, 3, 3))
    if n_int:
        pos = pos.at[:, 1:m].add(dp)
        rot = rot.at[:, 1:m].set(jnp.einsum("kab,pkbc->pkac", base_rot[1:m], geometry.so3_exp(dr)))
    dT = jnp.clip(base_dT * jnp.exp(ld), dT_lo, dT_hi)
    return pos, rot, dT


def _directions(seed, it, M: int, d: int):
    """M Rademacher directions (M, d) of iteration ``it``: ``fold_in(PRNGKey(seed), it)``."""
    key = jax.random.fold_in(jax.random.PRNGKey(seed), it)
    return jax.random.rademacher(key, (M, d), dtype=jnp.float64)


_ADAM = optax.scale_by_adam()


def _adam_step(grad, state):
    """Adam's direction (to be scaled by ``-lr``) and its new state (optax's bias correction
    mixes its int32 step count with floats: standard promotion inside)."""
    with jax.numpy_dtype_promotion("standard"):
        return _ADAM.update(grad, state)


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
        self._poses = jax.jit(_member_poses)
        self._dirs = jax.jit(_directions, static_argnums=(2, 3))
        self._adam = jax.jit(_adam_step)
        self._adam_init = jax.jit(_ADAM.init)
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

    def _call(self, params, p_A, R_A, p_B, R_B, q_A, dT, live=None) -> dict:
        """REACHABLE with ``params`` (the refiner's, or with another plate margin) on up to
        ``batch`` edges (rows beyond them, and rows not ``live``, carry an edge that fails at
        its first sample); host arrays of the first rows back."""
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

    def _edge(self, out: dict, i: int, dT: float) -> PathEdge:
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
            out = self._call(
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
            edges=[self._edge(outs[e], i, dT[i, e]) for e in range(m)],
        )

    # -- 1. shortcut --------------------------------------------------------------------------

    def shortcut(self, path: Path, q0, max_calls: int = 12, params=None) -> Path | None:
        """The shortcut path through ``path``'s nodes (module docstring, step 1), or None when
        the search found none within ``max_calls`` REACHABLE calls. An original edge X_i ->
        X_{i+1} keeps its duration; a shortcut lasts ``trajectory.dT``. ``params``: the local
        planner's (default: the refiner's)."""
        params = self.params if params is None else params
        n = path.n_edges
        P, Rn = path.nodes_pos, path.nodes_rot
        calls = [0]

        def visit(i, q):
            targets = list(range(n, i, -1))  # farthest first
            feasible = []
            for c in range(0, len(targets), self.batch):
                if calls[0] >= max_calls:
                    return None
                js = targets[c : c + self.batch]
                k = len(js)
                dT = np.array([path.dT[i] if j == i + 1 else self.dT_default for j in js])
                out = self._call(
                    params,
                    np.broadcast_to(P[i], (k, 3)),
                    np.broadcast_to(Rn[i], (k, 3, 3)),
                    P[js],
                    Rn[js],
                    np.broadcast_to(q, (k, len(q))),
                    dT,
                )
                calls[0] += 1
                feasible += [(j, self._edge(out, r, dT[r]), out["edge_cost"][r])
                             for r, j in enumerate(js) if out["reachable"][r]]  # fmt: skip
            for j, edge, cost in feasible:
                if j == n:
                    return [(j, edge, cost)]
                rest = visit(j, edge.q_B)
                if rest is not None:
                    return [(j, edge, cost), *rest]
            return None

        chain = visit(0, np.asarray(q0, np.float64))
        if chain is None:
            return None
        idx = [0] + [j for j, _, _ in chain]
        return Path(
            nodes_pos=P[idx].copy(),
            nodes_rot=Rn[idx].copy(),
            dT=np.array([e.dT for _, e, _ in chain]),
            costs=np.array([c for _, _, c in chain]),
            edges=[e for _, e, _ in chain],
        )

    # -- 2. subgoal refinement ---------------------------------------------------------------

    def optimise(self, path: Path, q0, settings: RefineSettings, on_iteration=None, params=None):
        """Lower ``path``'s total cost (module docstring, step 2). Returns ``(best path,
        history)``: per iteration the best cost so far, the centre's cost, the step scale and
        the pairs that gave a gradient. ``on_iteration(it, best_cost)`` after each; ``params``:
        the local planner's (default: the refiner's)."""
        m = path.n_edges
        n_int = m - 1
        d = 6 * n_int + m
        s = settings
        scales = np.concatenate(
            [
                np.full(3 * n_int, s.pos_scale),
                np.full(3 * n_int, s.rot_scale),
                np.full(m, s.dT_scale if s.durations else 0.0),
            ]
        )
        if not scales.any():
            return path, []
        M = (self.batch - 1) // 2
        base = (path.nodes_pos, path.nodes_rot, path.dT)
        lo, hi = np.float64(self.dT_lo), np.float64(self.dT_hi)
        if s.durations:  # durations outside the range stay where they are
            lo, hi = np.float64(min(lo, path.dT.min())), np.float64(max(hi, path.dT.max()))
        best, best_theta = path, np.zeros(d)
        theta = np.zeros(d)
        state = self._adam_init(jnp.zeros(d))
        step, stale, history = 1.0, 0, []
        for it in range(s.iterations):
            U = np.asarray(self._dirs(np.int64(s.seed), np.int64(it), M, d))
            sigma = s.sigma * step  # perturbations shrink with the step
            rows = np.concatenate([theta[None], theta + sigma * U, theta - sigma * U])
            pos, rot, dT = (np.asarray(a) for a in self._poses(*base, rows, scales, lo, hi))
            cost, outs = self.evaluate(pos, rot, dT, q0, params)
            k = int(np.argmin(cost))
            improved = bool(np.isfinite(cost[k]) and cost[k] < best.cost)
            if improved:
                best, best_theta = self.path_from(pos, rot, dT, outs, k), rows[k].copy()
                stale = 0
            else:
                stale += 1
            cp, cm = cost[1 : M + 1], cost[M + 1 : 2 * M + 1]
            ok = np.isfinite(cp) & np.isfinite(cm)
            history.append(
                dict(best=best.cost, centre=float(cost[0]), step=step, pairs=int(ok.sum()))
            )
            if on_iteration is not None:
                on_iteration(it, best.cost)
            # the centre was infeasible or no better than the path it came from, or no pair
            # gave a gradient: smaller steps (once per iteration); always on from the best path
            if not (improved and np.isfinite(cost[0])) or not ok.any():
                step *= 0.5
            theta = best_theta.copy()
            if ok.any():
                g = np.mean(((cp[ok] - cm[ok]) / (2 * sigma))[:, None] * U[ok], axis=0)
                g = g / max(best.cost, 1e-12)  # relative cost: the same steps at any scale
                upd, state = self._adam(jnp.asarray(g), state)
                theta = theta - s.lr * step * np.asarray(upd)
            if stale >= s.patience or step < s.min_step:
                break
        return best, history

    # -- both -----------------------------------------------------------------------------------

    def refine(
        self,
        plan: dict,
        settings: RefineSettings | None = None,
        on_iteration=None,
        check: bool = True,
        source: str | None = None,
    ) -> Refinement:
        """Refine a read plan (:func:`jaxmanip.io.planfile.as_plan`): shortcut, then optimise
        (each run between regrasp edges on its own, ``on_iteration(it, best cost of the whole
        path)`` after each of a run's iterations), then (``check``) the policy every caller
        shares: both plans go through :func:`jaxmanip.check.check_plan`, and a refined plan
        that fails where its input passed is dropped for the input's path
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
        """Shortcut, then optimise (module docstring), each run between regrasp edges on its
        own (:func:`segments`; the regrasp edges as they are); the cheapest path, never costlier
        than the input's."""
        t0 = time.perf_counter()
        calls0 = self.calls
        original = path_of_plan(plan, self.W)
        segs = segments(original)
        fixed = [a for a, _, is_fixed in segs if is_fixed]
        stages: dict[str, float] = {"input": original.cost}
        # per stage, the path's cost after it (a run that did not run it: as it entered it; a
        # run kept as it was: its own cost)
        totals = {"shortcut": 0.0, "optimised": 0.0}
        ran: set[str] = set()
        parts: list[Path] = []
        history: list[dict] = []
        kept: list[list[int]] = []
        t_short, changed = 0.0, False
        q = np.asarray(plan["q"][0], np.float64)  # the hand state the next segment starts from
        for a, b, is_fixed in segs:
            run = sub_path(original, a, b)
            if is_fixed:
                for k in totals:
                    totals[k] += run.cost
            else:
                report = on_iteration
                if on_iteration is not None and fixed:  # the whole path's cost, not the run's
                    rest = sum(p.cost for p in parts) + float(np.sum(original.costs[b:]))
                    report = lambda it, cost, rest=rest: on_iteration(it, cost + rest)  # noqa: E731
                refined, run_stages, run_history, dt = self._refine_run(run, q, s, report, params)
                t_short += dt
                history += run_history
                ran |= run_stages.keys() & totals.keys()
                if refined is not run and b < original.n_edges and not self._same_end(refined, run):
                    kept.append([a, b - 1])  # the regrasp edge after it would not start there
                    refined = run
                    run_stages = {"before_" + k: run.cost for k in totals}
                for k in totals:
                    totals[k] += run_stages.get(k, run_stages["before_" + k])
                changed |= refined is not run
                run = refined
            parts.append(run)
            q = np.asarray(run.edges[-1].q_B, np.float64)
        stages.update({k: v for k, v in totals.items() if k in ran})
        current = join_paths(parts) if changed else original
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
            iterations=len(history),
            history=history,
            calls=self.calls - calls0,
            batch=self.batch,
            time_s=time.perf_counter() - t0,
            shortcut_s=t_short,
            compile_s=self.compile_s,
            settings=dataclasses.asdict(s),
            fixed_edges=fixed or None,
            kept_runs=kept or None,
        )
        return current, info

    def _refine_run(self, run: Path, q0, s: RefineSettings, on_iteration, params):
        """One run (a path without regrasp edges) from hand state ``q0``: shortcut, then
        optimise. Returns ``(path, stages, history, shortcut_s)``: the cheapest path found (the
        run itself, the same object, when nothing beat it), the cost after each stage run (and
        ``before_shortcut`` / ``before_optimised``: the cost each stage started from),
        :meth:`optimise`'s history and the shortcut's time [s]. ``on_iteration`` as
        :meth:`optimise`'s."""
        t0 = time.perf_counter()
        stages = {"before_shortcut": run.cost}
        current = run
        if s.shortcut and run.n_edges > 1:
            short = self.shortcut(run, q0, s.max_shortcut_calls, params)
            if short is not None:
                stages["shortcut"] = short.cost
                if short.n_edges < run.n_edges or short.cost < run.cost:
                    current = short
        t_short = time.perf_counter() - t0
        history: list[dict] = []
        stages["before_optimised"] = current.cost
        if s.iterations > 0:
            opt, history = self.optimise(current, q0, s, on_iteration, params)
            stages["optimised"] = opt.cost
            if opt.cost < current.cost:
                current = opt
        if current.cost > run.cost:  # never worse than the run's input
            current = run
        return current, stages, history, t_short

    @staticmethod
    def _same_end(path: Path, run: Path) -> bool:
        """Whether ``path`` ends in ``run``'s last hand state (and at rest), within the plan
        check's continuity tolerance: what a fixed regrasp edge after the run starts from."""
        from ..check import TOL

        tol = TOL["continuity"]
        end, want = path.edges[-1], run.edges[-1]
        return bool(
            np.allclose(end.q[-1], want.q[-1], rtol=0.0, atol=tol)
            and np.allclose(end.qd[-1], want.qd[-1], rtol=0.0, atol=tol)
        )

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
    regrasp edges the whole path's, each run as that stage left it, or as it was where it is in
    ``kept_runs``); ``iterations`` run (over all runs) and their ``history`` (per iteration: best cost, centre cost, step,
    pairs); REACHABLE ``calls`` of ``batch`` edges; ``time_s``, ``shortcut_s``, ``compile_s``
    [s]; ``settings`` (:class:`RefineSettings` as a dict); from the check
    (:meth:`Refiner.refine`): ``margins_before`` / ``margins_after`` (:func:`margins`) and
    ``rejected_by_check`` (the failed checks' names when the refined path was dropped); for a
    path with regrasp edges (module docstring): ``fixed_edges`` (the input's regrasp edges,
    kept as they are) and ``kept_runs`` (``[first, last]`` input edges of each run whose
    refinement was dropped because it did not end in the hand state the next regrasp edge
    starts from)."""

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

    # the dict reads of releases before RefineInfo (deprecated: read the attributes)
    def __getitem__(self, key: str):
        _deprecated(f"RefineInfo is a dataclass now: read info.{key} instead of info[{key!r}]")
        if key not in self.keys():
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key: str, default=None):
        _deprecated(f"RefineInfo is a dataclass now: read info.{key} instead of info.get()")
        return getattr(self, key) if key in self.keys() else default

    def keys(self) -> list[str]:
        return [f.name for f in dataclasses.fields(self)]

    def __contains__(self, key: str) -> bool:
        return key in self.keys()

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

    def __iter__(self):
        """``path, info = refiner.refine(...)``, the tuple of releases before Refinement
        (deprecated: read the attributes)."""
        _deprecated("Refiner.refine answers a Refinement now: read .path and .info")
        return iter((self.path, self.info))


def _deprecated(message: str) -> None:
    import warnings

    warnings.warn(message, DeprecationWarning, stacklevel=3)


def refined_arrays(plan: dict, path: Path, info: RefineInfo, source: str | None = None) -> dict:
    """The plan file's arrays for a refined ``path`` of the read ``plan``: meta as the input's
    (config, model, seed, planning counts, solver), the path's own counts (edges, switches,
    mode sequence), no ``tree`` (the refined path's subgoals are not the tree's nodes), and
    ``refine``: ``info`` plus where it came from (``source`` file name, ``source_sha256`` of the
    plan's arrays, :func:`plan_digest`)."""
    import json

    from .. import __version__
    from ..io.planfile import FORMAT_VERSION, path_arrays

    out = path_arrays(path.edges)
    out["nodes_pos"] = np.asarray(path.nodes_pos, np.float64)
    out["nodes_rot"] = np.asarray(path.nodes_rot, np.float64)
    meta = {k: v for k, v in plan["meta"].items() if k != "tree"}
    seq = path.mode_sequence
    meta.update(
        edges=len(seq),
        mode_sequence=seq,
        switches=switches(seq),
        version=__version__,
        format=FORMAT_VERSION,
    )
    prior = plan["meta"].get("refine")
    meta["refine"] = {
        **info.record(),
        "source": source,
        "source_sha256": plan_digest(plan),
        "source_refine": prior,  # a plan refined again keeps what the first refinement said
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
    """Python API: refine a plan (a path or a read plan) with a new :class:`Refiner` (or the
    given one), checked as :meth:`Refiner.refine` checks; returns ``(arrays of the refined
    plan file, info)``: the arrays of :mod:`jaxmanip.io.planfile` (K samples, E edges: t (K,),
    q (K, J), mode (E, F), ...) for :func:`~jaxmanip.io.planfile.write_plan`, and ``info``
    (:class:`RefineInfo`) with cost, edges and duration before and after. Host-side (the
    REACHABLE calls inside are jitted, compiled once per Refiner)."""
    from ..io.planfile import as_plan, plan_model

    source = str(plan) if not isinstance(plan, dict) else None
    plan = as_plan(plan)
    if refiner is None:
        cfg, model = plan_model(plan)
        refiner = Refiner(cfg, model, batch=batch)
    r = refiner.refine(plan, settings, source=source)
    return r.arrays, r.info
