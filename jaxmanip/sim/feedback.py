"""Object-level feedback (``replay.feedback = "object"``): a grasp impedance on the object's
pose beside the joint servos, for users running plans on hardware (host only).

Open loop, each joint tracks its planned angle and nothing watches the object: an object that
drifts stays drifted. With object feedback the controller also reads the object's pose (as a
motion-capture or vision system would give it) and asks for a corrective wrench

    w = M (omega^2 e + 2 omega (v* - v)),  e = (x* - x, log(R* R^T)),

``M`` the plan's object mass and world-frame inertia (the nominal model: the controller does not
know a perturbation), ``omega`` = ``replay.object_bandwidth`` [rad/s] (critically damped), the
reference ``x*, R*, v*`` the plan's object trajectory. The wrench is spread over the fingers in
contact as the least-norm forces ``f = G^+ w`` (``G`` the grasp map of their point contacts) and
added to the motors' torques as ``J_i^T f_i`` (``J_i`` the finger's point Jacobian at its
contact). A lifted finger takes no share. docs/replay.md, "Object feedback".
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..io.plan import Plan
from .model import SimModel, _inertia64
from .wrench import grasp_map


@dataclasses.dataclass(frozen=True)
class ObjectReference:
    """The plan's object trajectory at the N+1 replay times (world = palm frame): ``pos`` (N+1,
    3), ``rot`` (N+1, 3, 3), ``vel`` (N+1, 3) and ``omega`` (N+1, 3) (world frame, constant
    between two samples; zero across an edge boundary, where the object is at rest)."""

    pos: np.ndarray
    rot: np.ndarray
    vel: np.ndarray
    omega: np.ndarray


def _so3_log(R: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors of (..., 3, 3) rotations (angles below pi)."""
    c = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    ang = np.arccos(c)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                  R[..., 1, 0] - R[..., 0, 1]], axis=-1)  # fmt: skip
    s = np.sin(ang)
    scale = np.where(s > 1e-9, ang / (2.0 * np.where(s > 1e-9, s, 1.0)), 0.5)
    return v * scale[..., None]


def _so3_exp(w: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations of (..., 3) rotation vectors (Rodrigues)."""
    ang = np.linalg.norm(w, axis=-1)[..., None, None]
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    small = ang < 1e-9
    a = np.where(small, 1.0, np.sin(ang) / np.where(small, 1.0, ang))
    b = np.where(small, 0.5, (1.0 - np.cos(ang)) / np.where(small, 1.0, ang * ang))
    return np.eye(3) + a * K + b * (K @ K)


def object_reference(plan: Plan, times: np.ndarray) -> ObjectReference:
    """The plan's object pose and velocity at ``times`` (N+1,): between samples k and k + 1
    the position linear and the orientation ``R_k exp(u log(R_k^T R_k+1))`` (the same
    interval as :func:`jaxmanip.sim.tracking.reference`'s)."""
    s = plan.samples
    t, x, R = s.t, s.object_pos, s.object_rot
    k = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    h = t[k + 1] - t[k]
    moving = h > 0
    h = np.where(moving, h, 1.0)
    u = np.clip((times - t[k]) / h, 0.0, 1.0)
    step = _so3_log(np.swapaxes(R[k], -1, -2) @ R[k + 1])  # body frame of R_k
    pos = x[k] + u[:, None] * (x[k + 1] - x[k])
    rot = R[k] @ _so3_exp(u[:, None] * step)
    vel = np.where(moving[:, None], (x[k + 1] - x[k]) / h[:, None], 0.0)
    omega = np.where(moving[:, None], np.einsum("nij,nj->ni", R[k], step) / h[:, None], 0.0)
    return ObjectReference(pos=pos, rot=rot, vel=vel, omega=omega)


@dataclasses.dataclass(frozen=True)
class ObjectGains:
    """The impedance of :func:`feedback_torques`: the plan's object ``mass`` [kg] and body-frame
    ``inertia`` (3, 3), and the bandwidth ``omega`` [rad/s]."""

    mass: float
    inertia: np.ndarray
    omega: float

    @classmethod
    def of(cls, plan: Plan, omega: float) -> ObjectGains:
        mm = plan.meta.model
        radii, mass = np.asarray(mm.object_radii, float), float(mm.object_mass)
        inertia = _inertia64(radii, mass, mm.object_exponent)
        return cls(mass=mass, inertia=inertia, omega=float(omega))


def feedback_torques(sim: SimModel, d, ref: ObjectReference, n: int, gains: ObjectGains,
                     points: np.ndarray, touching: np.ndarray, jac: np.ndarray) -> np.ndarray:  # fmt: skip
    """(J,) the joint torques of the corrective wrench at replay step ``n``: the object's state
    read from ``d``, the fingers in contact ``touching`` (F,) bool at ``points`` (F, 3) (this
    step's contacts, lifted fingers excluded), ``jac`` (3, nv) scratch. Zero when no finger
    touches. (Shifting the joint servos' targets to follow the object instead was tried: the
    fingers then carry the object, which shifts their targets further, and the loop diverges.)"""
    import mujoco

    J = len(sim.hand_dof)
    fingers = np.nonzero(touching)[0]
    if fingers.size == 0:
        return np.zeros(J)
    b, dof = sim.object_body, sim.object_dof
    x, R = d.xpos[b].copy(), d.xmat[b].reshape(3, 3).copy()
    v, w = d.qvel[dof : dof + 3], R @ d.qvel[dof + 3 : dof + 6]  # world frame
    g, om = gains, gains.omega
    e_rot = _so3_log(ref.rot[n] @ R.T)
    force = g.mass * (om * om * (ref.pos[n] - x) + 2.0 * om * (ref.vel[n] - v))
    torque = R @ g.inertia @ R.T @ (om * om * e_rot + 2.0 * om * (ref.omega[n] - w))
    G = grasp_map(points[fingers], x)
    f = np.linalg.lstsq(G, np.concatenate([force, torque]), rcond=None)[0]
    tau = np.zeros(J)
    for c, i in enumerate(fingers):
        mujoco.mj_jac(sim.m, d, jac, None, points[i], int(sim.finger_body[i]))
        tau += jac[:, sim.hand_dof].T @ f[3 * c : 3 * c + 3]
    return tau
