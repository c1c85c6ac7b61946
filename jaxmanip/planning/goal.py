"""Whether the goal pose admits a static grasp: the first question when a goal is not planned.

At X_goal, from each of a family of start postures (:func:`starts`: a grid of 45 around the
initial grasp's posture, and any extra ones), the plates are put on the object at their face
centres by the touch IK (:func:`touch_ik`) and the hand is checked as REACHABLE checks a step,
at rest (:func:`jaxmanip.planning.local_planner.check_instant` with qd = qdd = 0, the object
still, every contact sticking, the rank conditions left out): eqs. 6, 10, 11. A "no" says
that none of these postures holds the object, not that none can (docs/local_planner.md,
"The goal's static check").
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..kernels import shape as shapes
from .ik import damped_gauss_newton, touch_residual
from .instant import (
    REASON_NAMES,
    Reason,
    check_instant,
    geometric_checks,
    static_instant,
)

JOINT1_OFFSETS_DEG = (-40.0, -20.0, 0.0, 20.0, 40.0)  # every finger's first joint
JOINT2_OFFSETS_DEG = (-15.0, 0.0, 15.0)  # every finger's second joint
JOINT3_OFFSETS_DEG = (-15.0, 0.0, 15.0)  # every finger's third joint


@dataclasses.dataclass(frozen=True)
class GoalGrasp:
    """The static check at X_goal, per start posture L (host arrays).

    names (L,) start posture names; reason (L,) :class:`~jaxmanip.planning.instant.Reason`
    codes (OK: held);
    q (L, J) joint angles; force (L, F, 3) finger-on-object forces in {U}; tau (L, J);
    margin (L, F) cone margins mu f_n - |f_t| [N]; cost (L,) tau^T W tau; point (L, F, 3)
    contact points in {U}; best: the held start posture of least torque cost
    (or -1).
    """

    names: tuple
    reason: np.ndarray
    q: np.ndarray
    force: np.ndarray
    tau: np.ndarray
    margin: np.ndarray
    cost: np.ndarray
    point: np.ndarray
    best: int

    @property
    def feasible(self) -> bool:
        """Whether some start posture holds the object at X_goal (``best >= 0``). Host-side."""
        return self.best >= 0


def starts(cfg, model, grasp, extra=()):
    """The IK's start postures (module docstring), host-side (numpy).

    Args:
      cfg, model: the config and its hand (J joints); grasp: the initial grasp
      (:func:`jaxmanip.planning.grasp.initial_grasp`, its q (J,) the posture offset); extra:
      (name, q
      (J,)) pairs to add.
    Returns:
      (names: tuple of L str, q (L, J) float64 [rad], within the joint limits), L = 45 +
      len(extra).
    """
    names, qs = [], []
    first = [f[0] for f in model.finger_joints]
    second = [f[1] for f in model.finger_joints if len(f) > 1]
    third = [f[2] for f in model.finger_joints if len(f) > 2]
    for d1, d2, d3 in itertools.product(JOINT1_OFFSETS_DEG, JOINT2_OFFSETS_DEG, JOINT3_OFFSETS_DEG):
        q = np.array(grasp.q, dtype=np.float64)
        q[first] += math.radians(d1)
        q[second] += math.radians(d2)
        q[third] += math.radians(d3)
        names.append(f"initial posture, joints 1/2/3 {d1:+.0f}/{d2:+.0f}/{d3:+.0f} deg")
        qs.append(np.clip(q, model.lower, model.upper))
    for name, q in extra:
        names.append(name)
        qs.append(np.asarray(q, dtype=np.float64))
    return tuple(names), np.stack(qs)


TOUCH_ITERATIONS = 60  # the touch IK's damped Gauss-Newton steps


@jax.jit
def touch_ik(model, radii, q0, x, R):
    """Joint angles q (J,) near ``q0`` (J,) with every plate touching the ellipsoid (semi-axes
    ``radii`` (3,), posed at x (3,), R (3, 3) in {U}) at its face centre:
    :func:`jaxmanip.planning.ik.damped_gauss_newton` on the touch residual (60 steps),
    each projected onto the joint limits (docs/local_planner.md, "The goal's static check").
    q of q0's dtype. Jitted at its own boundary."""
    lower, upper = jnp.asarray(model.lower, q0.dtype), jnp.asarray(model.upper, q0.dtype)
    residual = touch_residual(model, radii, q0, x, R)
    return damped_gauss_newton(residual, q0, TOUCH_ITERATIONS, lower=lower, upper=upper)


class StaticCheck(NamedTuple):
    """:func:`_check_static`'s answer: reason () int32 (:class:`Reason`), cost () tau^T W tau,
    tau (J,), force (F, 3) in {U}, margin (F,) mu f_n - |f_t| [N], point (F, 3) in {U}."""

    reason: jnp.ndarray
    cost: jnp.ndarray
    tau: jnp.ndarray
    force: jnp.ndarray
    margin: jnp.ndarray
    point: jnp.ndarray


@jax.jit
def _check_static(model, params, q, x, R) -> StaticCheck:
    """The checks of the hand at q (J,) holding the object still at (x, R), every contact
    sticking (:func:`check_instant` at rest, the rank conditions left out)."""
    inst = static_instant(model, params, q, x, R)
    mode = jnp.zeros(len(params.modes[0]), jnp.int32)  # all rolling: every contact sticking
    geo = geometric_checks(model, params, mode, q, inst)
    geo = geo._replace(rank_ok=jnp.bool_(True))  # holding needs no rank condition
    zq = jnp.zeros_like(q)
    v = check_instant(model, params, mode, q, zq, zq, inst, True, geo)
    f, normal = v.force, v.contact_normal
    f_n = jnp.sum(f * normal, axis=-1)
    f_t = jnp.linalg.norm(f - f_n[:, None] * normal, axis=-1)
    return StaticCheck(v.reason, v.L, v.tau, f, params.solver.mu * f_n - f_t, v.contact_point)


@jax.jit
def static_grasps(model, params, radii, q_starts, pos, rot) -> tuple[jnp.ndarray, StaticCheck]:
    """The static check at each of W object poses from each of L start postures, in one call:
    :func:`touch_ik` from every start posture at every pose, then :func:`_check_static` there.

    Args:
      model, params: the hand and the local planner's parameters; radii (3,): the object's
      semi-axes; q_starts (L, J): start postures (:func:`starts`); pos (W, 3), rot (W, 3, 3):
      the object's poses in {U}.
    Returns:
      (q (W, L, J), :class:`StaticCheck` with leading axes (W, L)). Jitted at its own boundary
      (compiles once per (W, L)).
    """

    def one(q0, x, R):
        q = touch_ik(model, radii, q0, x, R)
        return q, _check_static(model, params, q, x, R)

    per_start = jax.vmap(one, in_axes=(0, None, None))
    return jax.vmap(per_start, in_axes=(None, 0, 0))(q_starts, pos, rot)


def held(reason) -> np.ndarray:
    """Whether some start posture holds the object, per pose: ``reason`` (W, L) of
    :func:`static_grasps` -> (W,) bool. Host-side."""
    return np.any(np.asarray(reason) == Reason.OK, axis=-1)


def goal_grasp(cfg, model, params=None, extra=(), task=None) -> GoalGrasp:
    """The static check at X_goal from every :func:`starts` posture (module docstring): the
    step checks of REACHABLE (Fig. 5) at rest, holding forces in the cones (eqs. 6, 10) and
    torques within the efforts (eq. 11). Host-side: one :func:`static_grasps` call (the goal
    pose, every start posture).

    Args:
      cfg: a validated config (its task resolved here); model: its hand; params: the local
      planner's (:func:`jaxmanip.planning.params.params_from_config`), when the caller has them;
      extra: more (name, q (J,)) start postures; task: ``cfg`` already resolved
      (:func:`jaxmanip.planning.task.task_from_config`; then ``cfg`` and ``params`` are its own).
    Returns:
      :class:`GoalGrasp` (numpy arrays with leading axis L).
    """
    from .task import task_from_config

    task = task_from_config(cfg, model, params) if task is None else task
    cfg, params, grasp, xg, Rg = task.cfg, task.params, task.grasp, task.xg, task.Rg
    names, q_starts = starts(cfg, model, grasp, extra)
    radii = shapes.of_config(cfg.object)
    pos, rot = np.asarray(xg, np.float64)[None], np.asarray(Rg, np.float64)[None]
    q, checks = static_grasps(model, params, radii, q_starts, pos, rot)
    c: Any = jax.tree.map(lambda a: np.asarray(a)[0], checks)  # a StaticCheck of (L, ...) arrays
    ok = c.reason == Reason.OK
    best = int(np.argmin(np.where(ok, c.cost, np.inf))) if ok.any() else -1
    return GoalGrasp(names, c.reason, np.asarray(q)[0], c.force, c.tau, c.margin, c.cost,
                     c.point, best)  # fmt: skip


def summary(g: GoalGrasp, model) -> dict:
    """JSON-ready: ``feasible``, ``starts`` (postures tried), ``held`` (how many hold),
    ``reasons`` (count per reason name over the start postures), and for the best one its
    ``start``, ``q_deg`` (J floats), ``force_norms`` (F floats, |f| [N]), least cone margin
    ``min_cone_margin`` [N] (eq. 6) and largest |tau| / effort ``max_torque_ratio``.
    Host-side; ``g``: a :func:`goal_grasp` answer, ``model``: its hand. -> dict."""
    reasons: dict[str, int] = {}
    for r in g.reason:
        name = REASON_NAMES.get(int(r), str(int(r)))
        reasons[name] = reasons.get(name, 0) + 1
    out: dict[str, Any] = dict(
        feasible=g.feasible, starts=len(g.names), held=int(np.sum(g.reason == 0))
    )
    out["reasons"] = reasons
    if g.feasible:
        k = g.best
        normals_f = np.linalg.norm(g.force[k], axis=-1)
        out["best"] = dict(
            start=g.names[k],
            q_deg=[round(float(v), 3) for v in np.rad2deg(g.q[k])],
            force_norms=[round(float(v), 4) for v in normals_f],
            min_cone_margin=float(np.min(g.margin[k])),
            max_torque_ratio=float(np.max(np.abs(g.tau[k]) / np.asarray(model.effort))),
        )
    return out


def format_goal(s: dict, cfg) -> str:
    """The :func:`summary` ``s`` as text (``jaxmanip goal``, and a failed ``jaxmanip plan``):
    a few lines, str. Host-side; ``cfg`` unused (kept for the callers)."""
    why = ", ".join(f"{k} {v}" for k, v in sorted(s["reasons"].items(), key=lambda kv: -kv[1]))
    head = (
        f"goal pose admits a static grasp: {s['held']} of {s['starts']} start postures hold it"
        if s["feasible"]
        else f"goal pose admits NO static grasp from {s['starts']} start postures"
    )
    lines = [head, f"  start postures by first failing check: {why}"]
    if s["feasible"]:
        b = s["best"]
        lines.append(
            f"  least-torque start posture '{b['start']}': |f| = "
            + ", ".join(f"{v:.2f}" for v in b["force_norms"])
            + f" N, least cone margin {b['min_cone_margin']:.3f} N, "
            f"peak |tau| / effort {b['max_torque_ratio']:.2f}"
        )
    return "\n".join(lines)
