"""What the checks of a plan share, computed once: :class:`PlanSamples` (host-side numpy,
float64; build it inside ``jax.enable_x64``, as :func:`jaxmanip.check.check_plan` does)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from ..io.planfile import plan_model
from ..kernels.contact import LIFTED
from ..kernels.hand import forward_kinematics, plate_frames, point_jacobian_from_frames
from .differences import angular_velocity, sample_derivative

if TYPE_CHECKING:
    from ..config import Config
    from ..io.plan import Plan, PlanMeta
    from ..kernels.hand import HandModel


@dataclasses.dataclass(frozen=True)
class PlanSamples:
    """A read plan, its model, and what its checks derive from its samples: K samples, E edges,
    F fingers, J joints, L links. Velocities and accelerations are the checker's own
    :func:`~jaxmanip.checks.differences.sample_derivative` differences within each edge. The
    plan's own arrays are read through the properties below (``t``, ``x``, ``q``, ...)."""

    plan: Plan
    cfg: Config
    model: HandModel
    mode_kf: np.ndarray  # (K, F) the mode of each sample's edge
    lifted: np.ndarray  # (K, F) bool, the sample's edge lifts the finger (mode_kf == LIFTED)
    interior: np.ndarray  # (K,) bool, neither the first nor the last sample of its edge
    touching: np.ndarray  # (K, F) bool, a contact to check: not (lifted and interior)
    Rl: np.ndarray  # (K, L, 3, 3) link rotations (forward kinematics)
    pl: np.ndarray  # (K, L, 3) link origins
    frame: np.ndarray  # (K, F, 3, 3) plate frames, columns u, v, normal
    face: np.ndarray  # (K, F, 3) plate face centres
    # contact points and normals: the plan's, except where ``touching`` is False (a lifted
    # finger between its edge's ends, NaN in the plan): there the plate's face centre and normal,
    # finite stand-ins that no contact check reads
    c: np.ndarray  # (K, F, 3) contact points
    n: np.ndarray  # (K, F, 3) contact normals (the plates')
    f_load: np.ndarray  # (K, F, 3) the forces the object and the hand feel: f, 0 where lifted
    r: np.ndarray  # (K, F, 3) contact points relative to the object's centre, c - x
    c_local: np.ndarray  # (K, F, 3) contact points in the object's frame
    fn: np.ndarray  # (K, F) normal force f . n
    ft: np.ndarray  # (K, F, 3) tangential force
    ftn: np.ndarray  # (K, F) |ft|
    v_obj: np.ndarray  # (K, 3) object velocity
    w_obj: np.ndarray  # (K, 3) object angular velocity in {U}
    a_obj: np.ndarray  # (K, 3) object acceleration
    alpha_obj: np.ndarray  # (K, 3) object angular acceleration
    v_rel: np.ndarray  # (K, F, 3) object minus finger velocity at the contact points
    v_n: np.ndarray  # (K, F) its normal part v_rel . n
    v_t: np.ndarray  # (K, F, 3) its tangential part

    @property
    def meta(self) -> PlanMeta:
        return self.plan.meta

    @property
    def t(self) -> np.ndarray:
        """(K,) sample times."""
        return self.plan.samples.t

    @property
    def edge(self) -> np.ndarray:
        """(K,) int, the edge of each sample."""
        return self.plan.samples.edge

    @property
    def x(self) -> np.ndarray:
        """(K, 3) object position."""
        return self.plan.samples.object_pos

    @property
    def R(self) -> np.ndarray:
        """(K, 3, 3) object rotation."""
        return self.plan.samples.object_rot

    @property
    def q(self) -> np.ndarray:
        return self.plan.samples.q

    @property
    def qd(self) -> np.ndarray:
        return self.plan.samples.qd

    @property
    def tau(self) -> np.ndarray:
        return self.plan.samples.tau

    @property
    def f(self) -> np.ndarray:
        """(K, F, 3) contact forces on the object (the plan's)."""
        return self.plan.samples.contact_force

    @property
    def mode(self) -> np.ndarray:
        """(E, F) each edge's contact modes (ROLLING / SLIDING / LIFTED)."""
        return self.plan.edges.mode

    @property
    def radii(self) -> np.ndarray:
        """(3,) object semi-axes."""
        return np.asarray(self.cfg.object.radii)

    @property
    def exponent(self) -> float:
        """The object's exponent (2: an ellipsoid)."""
        return float(self.cfg.object.exponent)

    @property
    def shape(self):
        """The object as the kernels take it (:class:`jaxmanip.kernels.shape.ObjectShape`)."""
        from ..kernels.shape import ObjectShape

        return ObjectShape(jnp.asarray(self.radii), self.exponent)

    @property
    def g(self) -> np.ndarray:
        """(3,) gravity."""
        return np.asarray(self.cfg.world.gravity)

    @property
    def n_edges(self) -> int:
        return len(self.mode)

    @property
    def loaded(self) -> np.ndarray:
        """(K, F) bool: the finger may carry force there (not lifted)."""
        return ~self.lifted


def plan_samples(plan: Plan) -> PlanSamples:
    """The shared samples of ``plan`` with the config and hand model of its meta (call inside
    ``jax.enable_x64``)."""
    cfg, model = plan_model(plan)
    smp = plan.samples
    mode_kf = plan.edges.mode[smp.edge]
    lifted = mode_kf == LIFTED
    interior = _interior(smp.edge)
    touching = ~(lifted & interior[:, None])
    Rl, pl, frame, face = (np.asarray(a) for a in _link_frames(model, jnp.asarray(smp.q)))
    c = np.where(touching[..., None], smp.contact_point, face)
    n = np.where(touching[..., None], smp.contact_normal, frame[:, :, :, 2])
    r = c - smp.object_pos[:, None, :]
    return PlanSamples(
        plan=plan,
        cfg=cfg,
        model=model,
        mode_kf=mode_kf,
        lifted=lifted,
        interior=interior,
        touching=touching,
        Rl=Rl,
        pl=pl,
        frame=frame,
        face=face,
        c=c,
        n=n,
        f_load=np.where(lifted[..., None], 0.0, smp.contact_force),
        r=r,
        c_local=np.einsum("kba,kfb->kfa", smp.object_rot, r),
        **_forces(smp.contact_force, n),
        **_motion(model, smp, Rl, pl, c, n, r),
    )


def _forces(f, n) -> dict[str, np.ndarray]:
    """The normal force ``fn`` (K, F), the tangential force ``ft`` (K, F, 3) and its size
    ``ftn`` (K, F) of the forces f (K, F, 3) at normals n (K, F, 3)."""
    fn = np.einsum("kfa,kfa->kf", f, n)
    ft = f - fn[..., None] * n
    return dict(fn=fn, ft=ft, ftn=np.linalg.norm(ft, axis=-1))


def _motion(model: HandModel, smp, Rl, pl, c, n, r) -> dict[str, np.ndarray]:
    """The object's velocities and accelerations by the checker's differences (``v_obj``,
    ``w_obj``, ``a_obj``, ``alpha_obj``, (K, 3)) and the relative velocity at each contact
    (``v_rel`` (K, F, 3), its normal part ``v_n`` (K, F) and tangential part ``v_t``)."""
    t, edge = smp.t, smp.edge
    v_obj = sample_derivative(smp.object_pos, t, edge)
    w_obj = angular_velocity(smp.object_rot, t, edge)
    v_o = v_obj[:, None, :] + np.cross(w_obj[:, None, :], r)
    v_finger = _finger_velocities(model, *(jnp.asarray(a) for a in (Rl, pl, c, smp.qd)))
    v_rel = v_o - np.asarray(v_finger)
    v_n = np.einsum("kfa,kfa->kf", v_rel, n)
    return dict(
        v_obj=v_obj,
        w_obj=w_obj,
        a_obj=sample_derivative(v_obj, t, edge),
        alpha_obj=sample_derivative(w_obj, t, edge),
        v_rel=v_rel,
        v_n=v_n,
        v_t=v_rel - v_n[..., None] * n,
    )


def _interior(edge) -> np.ndarray:
    """(K,) bool: the samples that are neither the first nor the last of their edge."""
    edge = np.asarray(edge)
    new = np.r_[True, edge[1:] != edge[:-1]]
    return ~new & ~np.r_[new[1:], True]


def finger_jacobians(model: HandModel, Rk, pk, ck) -> list[jax.Array]:
    """The (3, J) point Jacobians of each finger's leaf link at its contact point ck (F, 3)."""
    return [
        point_jacobian_from_frames(model, Rk, pk, leaf, ck[i])
        for i, leaf in enumerate(list(model.leaf))
    ]


# The per-sample kernels of the checks are jitted once for the module: the hand model is an
# argument (a pytree: its arrays traced, its static fields in the cache key), so checking a
# second plan of the same hand compiles nothing again.


@jax.jit
def _link_frames(model: HandModel, q):
    """(K, J) -> the link frames (K, L, 3, 3), (K, L, 3) and the plate frames of each sample."""
    Rl, pl = jax.vmap(lambda qq: forward_kinematics(model, qq))(q)
    frame, face = jax.vmap(lambda a, b: plate_frames(model, a, b))(Rl, pl)
    return Rl, pl, frame, face


@jax.jit
def _finger_velocities(model: HandModel, Rl, pl, c, qd):
    """(K, F, 3) the velocity of each finger's point at its contact, ``J_i qd``."""

    def one(Rk, pk, ck, qdk):
        return jnp.stack([J @ qdk for J in finger_jacobians(model, Rk, pk, ck)])

    return jax.vmap(one)(Rl, pl, c, qd)
