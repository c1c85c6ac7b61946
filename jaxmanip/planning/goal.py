"""Whether the goal pose admits a static grasp: the first question when a goal is not planned.

At X_goal, from each of a family of start postures, the plates are put on the object by the
grasp's inverse kinematics (:func:`jaxmanip.planning.grasp.solve_ik`) and the hand is checked as
REACHABLE checks a step, at rest (:func:`jaxmanip.planning.local_planner.check_instant` with qd = qdd =
0 and the object still): every plate touching inside its face, joints within their limits,
clearance between fingers and from the object, holding forces in the cones (every contact
sticking, the all-rolling mode; eqs. 6, 10) and torques within the efforts (eq. 11). The rank
conditions (eqs. 8, 9) concern motion, not holding, and are left out.

Layouts: with three joints a finger cannot put its plate's centre at a chosen object point
with a chosen normal (five conditions), but it can touch (one condition) at its plate centre
(two more) near a start posture. The starts are the initial grasp's posture with every joint 1
turned by an offset (the contact pattern turned about the palm's z axis) and every joint 2 and
joint 3 by others (the contacts raised or lowered, the plates tilted): a grid of 45, and, from a failed run, the hand states the tree
reached nearest to the goal. Damped Gauss-Newton on ``1e3 gap`` and ``uv`` (the contact's plate
coordinates) from each start, regularised toward the start and projected onto the joint limits.
A "no" is therefore: none of these postures holds the object, not a proof that none can.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..kernels.contact import contact_state, grasp_map, hand_jacobian
from ..kernels.geometry import ObjectState
from ..kernels.linalg import spd_solve
from .local_planner import REASON_NAMES, Instant, Reason, check_instant, geometric_checks

JOINT1_OFFSETS_DEG = (-40.0, -20.0, 0.0, 20.0, 40.0)  # every finger's first joint
JOINT2_OFFSETS_DEG = (-15.0, 0.0, 15.0)  # every finger's second joint
JOINT3_OFFSETS_DEG = (-15.0, 0.0, 15.0)  # every finger's third joint


@dataclasses.dataclass(frozen=True)
class GoalGrasp:
    """The static check at X_goal, per start posture L (host arrays).

    names (L,) start posture names; reason (L,) :class:`~jaxmanip.planning.local_planner.Reason` codes (OK: held);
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
      (:func:`jaxmanip.planning.grasp.initial_grasp`, its q (J,) the posture offset); extra: (name, q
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


@jax.jit
def touch_ik(model, radii, q0, x, R):
    """Joint angles near ``q0`` with every plate touching the ellipsoid at its face centre.

    The contact kinematics of DESIGN section 2 (the paper assumes the grasp given): damped
    Gauss-Newton on ``(1e3 gap, uv, 1e-2 (q - q0))``, 60 steps, each projected onto the joint
    limits.

    Args:
      model: the hand; radii (3,): the ellipsoid's semi-axes; q0 (J,) float: the start
      posture; x (3,), R (3, 3): the object's pose in {U}.
    Returns:
      q (J,) of q0's dtype.

    Jitted at its own boundary (``jax.jit``).
    """

    lower, upper = jnp.asarray(model.lower, q0.dtype), jnp.asarray(model.upper, q0.dtype)

    def residual(q):
        cs = contact_state(model, radii, q, x, R)
        return jnp.concatenate([1e3 * cs.gap, cs.uv.reshape(-1), 1e-2 * (q - q0)])

    def step(_, q):
        r = residual(q)
        Jr = jax.jacfwd(residual)(q)
        H = Jr.T @ Jr
        lam = 1e-9 + 1e-3 * jnp.trace(H) / H.shape[0] * jnp.minimum(1.0, r @ r)
        dq = spd_solve(H + lam * jnp.eye(H.shape[0], dtype=H.dtype), Jr.T @ r)
        return jnp.clip(q - dq, lower, upper)  # projected: the posture stays within the limits

    return jax.lax.fori_loop(0, 60, step, q0)


@jax.jit
def _check_static(model, params, q, x, R):
    """Reason (), cost (), tau (J,), force (F, 3) in {U}, margin (F,), contact points (F, 3)
    of the hand at q holding the object still at (x, R), every contact sticking."""
    dt = q.dtype
    cs = contact_state(model, params.radii, q, x, R)
    G = grasp_map(cs.point, cs.frame, x)
    J = hand_jacobian(model, cs)
    z = jnp.zeros(3, dt)
    X = ObjectState(pos=x, rot=R, vel=z, omega=z, acc=z, alpha=z)
    inst = Instant(cs=cs, G=G, J=J, X=X)
    mode = jnp.zeros(len(params.modes[0]), jnp.int32)  # all rolling: every contact sticking
    geo = geometric_checks(model, params, mode, q, inst)
    geo = geo._replace(rank_ok=jnp.bool_(True))  # holding needs no rank condition
    zq = jnp.zeros_like(q)
    reason, L, tau, point, normal, f = check_instant(
        model, params, mode, q, zq, zq, inst, True, geo
    )
    f_n = jnp.sum(f * normal, axis=-1)
    f_t = jnp.linalg.norm(f - f_n[:, None] * normal, axis=-1)
    return reason, L, tau, f, params.solver.mu * f_n - f_t, point


def goal_grasp(cfg, model, params=None, extra=(), task=None) -> GoalGrasp:
    """The static check at X_goal from every :func:`starts` posture (module docstring): the
    step checks of REACHABLE (Fig. 5) at rest, holding forces in the cones (eqs. 6, 10) and
    torques within the efforts (eq. 11). Host-side: one jitted :func:`touch_ik` and one jitted
    check per start posture (L calls of each, compiled once).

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
    radii = jnp.asarray(cfg.object.radii, jnp.float64)
    rows = []
    for q0 in q_starts:
        q = touch_ik(model, radii, jnp.asarray(q0), xg, Rg)
        rows.append((q, *_check_static(model, params, q, xg, Rg)))
    q, reason, cost, tau, force, margin, point = (
        np.stack([np.asarray(r[i]) for r in rows]) for i in range(7)
    )
    ok = reason == Reason.OK
    best = int(np.argmin(np.where(ok, cost, np.inf))) if ok.any() else -1
    return GoalGrasp(names, reason, q, force, tau, margin, cost, point, best)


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
