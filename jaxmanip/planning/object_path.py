"""The object level of the object-path search: waypoints from X_init to X_goal in SE(3).

The waypoints lie on the init -> goal geodesic (eqs. 13-14: the position on the straight line,
the orientation on the geodesic), ``planner.path_step_deg`` apart in angle and at most
:data:`STEP_M` apart in position; X_goal is the last. Each is pruned by "a static grasp holds
the object here" (:func:`jaxmanip.planning.goal.static_grasps`: the start postures of
``jaxmanip goal`` at every waypoint in one call): a waypoint that no start posture holds is
replaced by the nearest alternative around it that one does (:func:`alternatives`), and kept
as it is when none does (the hand may still carry the object through it in motion). X_init
and X_goal are never moved. docs/search.md, "The object-path search".

Host-side (numpy) but for the one batched static check.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from ..kernels import geometry
from ..kernels import shape as shapes
from .goal import held, starts, static_grasps

STEP_M = 0.02  # the waypoints' largest step in position [m]
# the alternatives around a waypoint no start posture holds: turned about the two axes normal
# to the geodesic's by these angles [deg], and shifted along {U}'s z by these offsets [m]
ALTERNATIVE_DEG = (-0.5, 0.5)  # fractions of planner.path_step_deg
ALTERNATIVE_M = (0.01, -0.01)


@dataclasses.dataclass(frozen=True)
class ObjectPath:
    """The waypoints W_0 = X_init, ..., W_n = X_goal (host arrays): ``pos (n+1, 3)``, ``rot
    (n+1, 3, 3)``; ``held (n+1,)``: a static grasp holds the object at the waypoint (as kept);
    ``moved (n+1,)``: the geodesic's pose was replaced by an alternative; ``angle_deg
    (n+1,)``: each waypoint's rotation angle from X_init."""

    pos: np.ndarray
    rot: np.ndarray
    held: np.ndarray
    moved: np.ndarray
    angle_deg: np.ndarray

    @property
    def n(self) -> int:
        """The waypoints after X_init (the last is X_goal)."""
        return self.pos.shape[0] - 1

    def summary(self) -> dict:
        """JSON-ready: per waypoint its angle from X_init [deg], whether held, whether moved."""
        return dict(
            waypoints=self.n,
            angle_deg=[round(float(a), 2) for a in self.angle_deg],
            held=[bool(h) for h in self.held],
            moved=[bool(m) for m in self.moved],
        )


def waypoint_count(x0, R0, xg, Rg, step_deg: float) -> int:
    """n: the waypoints after X_init on the geodesic, ``step_deg`` apart in angle and at most
    :data:`STEP_M` apart in position (at least 1, X_goal)."""
    angle = math.degrees(float(geometry.rotation_angle(jnp.asarray(R0), jnp.asarray(Rg))))
    dist = float(np.linalg.norm(np.asarray(xg) - np.asarray(x0)))
    return max(1, math.ceil(angle / step_deg - 1e-9), math.ceil(dist / STEP_M - 1e-9))


def geodesic(x0, R0, xg, Rg, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The poses at fractions ``s (K,)`` of the init -> goal geodesic: (pos (K, 3), rot (K, 3,
    3)); s = 0 is X_init, 1 X_goal."""
    x0, xg, R0 = (np.asarray(a, np.float64) for a in (x0, xg, R0))
    w = np.asarray(geometry.so3_log(jnp.asarray(R0.T @ np.asarray(Rg, np.float64))))
    pos = x0[None] + s[:, None] * (xg - x0)[None]
    rot = np.stack([R0 @ np.asarray(geometry.so3_exp(jnp.asarray(si * w))) for si in s])
    return pos, rot


def interpolate(pos_a, rot_a, pos_b, rot_b, s: float) -> tuple[np.ndarray, np.ndarray]:
    """The pose at fraction ``s`` of the way from (pos_a, rot_a) to (pos_b, rot_b), as an
    edge runs (straight line, geodesic rotation): (pos (3,), rot (3, 3))."""
    p, r = geodesic(pos_a, rot_a, pos_b, rot_b, np.array([s]))
    return p[0], r[0]


def alternatives(pos, rot, axis, step_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The poses tried in place of a waypoint (pos (3,), rot (3, 3)) no start posture holds:
    turned about the two unit axes normal to the geodesic's ``axis (3,)`` (in {U}) by
    :data:`ALTERNATIVE_DEG` x ``step_deg``, then shifted along z by :data:`ALTERNATIVE_M`:
    (pos (A, 3), rot (A, 3, 3)), nearest first."""
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a) if np.linalg.norm(a) > 1e-12 else np.array([0.0, 0.0, 1.0])
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    n1 = np.cross(a, helper)
    n1 /= np.linalg.norm(n1)
    n2 = np.cross(a, n1)
    out_p, out_r = [], []
    for frac in ALTERNATIVE_DEG:
        for n in (n1, n2):
            turn = np.asarray(geometry.so3_exp(jnp.asarray(math.radians(frac * step_deg) * n)))
            out_p.append(np.asarray(pos, np.float64))
            out_r.append(turn @ np.asarray(rot, np.float64))
    for dz in ALTERNATIVE_M:
        out_p.append(np.asarray(pos, np.float64) + np.array([0.0, 0.0, dz]))
        out_r.append(np.asarray(rot, np.float64))
    return np.stack(out_p), np.stack(out_r)


def object_path(task, model, n_max: int) -> ObjectPath:
    """The object's path of ``task`` (:func:`jaxmanip.planning.task.task_from_config`'s): the
    geodesic's waypoints (:func:`waypoint_count`, at most ``n_max``), each held or replaced by
    a held alternative (module docstring). One :func:`static_grasps` call over the padded
    (n_max + 1) (1 + A) poses and the start postures of ``jaxmanip goal`` (fixed shapes: the
    program compiles once per hand)."""
    cfg = task.cfg
    step = cfg.planner.path_step_deg
    n = min(n_max, waypoint_count(task.x0, task.R0, task.xg, task.Rg, step))
    pos, rot = geodesic(task.x0, task.R0, task.xg, task.Rg, np.arange(n + 1) / n)
    axis_w = np.asarray(task.R0) @ np.asarray(
        geometry.so3_log(jnp.asarray(np.asarray(task.R0).T @ np.asarray(task.Rg)))
    )
    cand_p, cand_r = [], []
    for k in range(n_max + 1):
        kk = min(k, n)
        alt_p, alt_r = alternatives(pos[kk], rot[kk], axis_w, step)
        cand_p.append(np.concatenate([pos[kk][None], alt_p]))
        cand_r.append(np.concatenate([rot[kk][None], alt_r]))
    A1 = cand_p[0].shape[0]
    P, R = np.concatenate(cand_p), np.concatenate(cand_r)
    _, q_starts = starts(cfg, model, task.grasp)
    radii = shapes.of_config(cfg.object)
    _, checks = static_grasps(model, task.params, radii, q_starts, P, R)
    ok = held(checks.reason).reshape(n_max + 1, A1)[: n + 1]
    moved = np.zeros(n + 1, bool)
    for k in range(1, n):  # X_init and X_goal stay
        if not ok[k, 0] and ok[k, 1:].any():
            j = 1 + int(np.argmax(ok[k, 1:]))
            pos[k], rot[k] = cand_p[k][j], cand_r[k][j]
            moved[k] = True
    kept = np.where(moved, True, ok[:, 0])
    angle = np.array(
        [math.degrees(float(geometry.rotation_angle(jnp.asarray(task.R0), jnp.asarray(r))))
         for r in rot]
    )  # fmt: skip
    return ObjectPath(pos=pos, rot=rot, held=kept, moved=moved, angle_deg=angle)
