"""``jaxmanip check``: re-verify a plan file from its own samples and the model it names.

Independent of the planner's integrator and of its difference formulas: velocities and
accelerations of the object and the hand are seven-sample (sixth-order) differences of the
sampled poses and joint velocities inside each edge (:func:`sample_derivative`; the planner
uses five-sample ones), and the physics is re-evaluated from them (contact on both surfaces and
inside the plate, cones, no slip for rolling, slip-opposing friction for sliding, Newton-Euler
of the object, eq. 11 for the hand, clearance between fingers and of the links from the object,
limits, continuity at subgoals, the config's start and goal, counts). One line per check; any
failure -> exit 1.

Regrasp edges (finger gaiting, DESIGN section 6): on an edge whose mode lifts a finger (code
:data:`~jaxmanip.kernels.contact.LIFTED`) that finger has no contact at the edge's interior samples (its
contact point and normal are NaN there, and every per-sample contact check leaves it out) and no
force at any of its samples (the friction-cone check asks for zero; Newton-Euler and eq. 11 count
nothing for it); its first and last samples are contacts like any other (the old contact and the
touchdown: on the object, on the plate, inside it). Its own check ("regrasp edges") asks for one
lifted finger, the others rolling, the object at rest and the lifted finger at rest at both
ends; "clearance" asks that the lifted plate stays out of the object between.

Eq. (11) is checked relative to the torques, per sample: ``|tau - tau_ref| <= hand_dynamics_rtol
|tau_ref| + 2 u``, where tau_ref takes qdd from the seven-sample differences and u, the
differences' own uncertainty at that sample, is the largest gap between tau_ref and the torques
of the five- and nine-sample ones (polynomial fits of one order less and more). u is small where
the samples resolve the motion and large only where they do not (a fast transient at a short
edge's end): the check asks of a plan what its samples can show, and no more; where u exceeds
``hand_dynamics_spread`` of the torques, the samples confirm too little and the check fails.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from .io.planfile import plan_model
from .kernels import dynamics, ellipsoid
from .kernels.collision import plate_distances, plate_object_gap
from .kernels.contact import LIFTED, ROLLING, SLIDING, mode_name
from .kernels.hand import forward_kinematics, plate_frames, point_jacobian_from_frames
from .planning.path import switches

if TYPE_CHECKING:
    from .config import Config
    from .kernels.hand import HandModel

# Tolerances (SI). Seven-sample differences over a 51-sample edge of 0.5-2 s have errors well
# below 1e-6 of the quantities here where the motion is resolved; the absolute bounds leave a
# wide factor above what correct plans show.
TOL = dict(
    surface=1e-6,  # |level - 1| of the object contact point
    normal=1e-6,  # plate normal vs contact_normal
    cone=1e-6,  # N, cone and f_min slack
    slip_rolling=3e-3,  # m/s, |v_rel| of a rolling contact
    slip_normal=3e-3,  # m/s, |v_rel . n| of any contact
    friction_angle=0.995,  # cos of the angle between -f_t and v_t when slipping
    force_balance=5e-2,  # N
    moment_balance=1e-2,  # N m
    hand_dynamics_rtol=1e-4,  # eq. 11 residual relative to |tau_ref| (plus the uncertainty)
    hand_dynamics_atol=1e-9,  # N m, a floor for torques that vanish
    # the most the uncertainty may be, relative to |tau_ref|: beyond it the samples do not
    # resolve the motion well enough to confirm eq. 11 (plans measured: at most 3.7e-3)
    hand_dynamics_spread=1e-2,
    continuity=1e-9,
    rest=1e-6,  # rad/s, |qd| at the ends of an edge
    lifted_force=1e-9,  # N, |f| of a lifted finger (zero, as the planner writes it)
    object_rest=1e-9,  # m and rotation-matrix entries: the object's motion over a regrasp edge
)
POINTS = 7  # samples of the check's differences (sixth order); POINTS + 2 for the uncertainty


@dataclasses.dataclass
class Check:
    """One property of a plan: its name, verdict, a one-line detail, and for the constraint
    checks the worst margin as a number (``None`` for the others): ``friction cones`` min
    ``mu f_n - |f_t|`` [N]; ``contact inside plate`` 1 - the largest contact coordinate over the
    plate's half size; ``joint limits`` the least distance to a limit [rad]; ``torque limits``
    1 - the largest ``|tau|`` / effort."""

    name: str
    ok: bool
    detail: str
    margin: float | None = None

    def line(self) -> str:
        return f"{'PASS' if self.ok else 'FAIL'}  {self.name}: {self.detail}"


def _derivative_matrix(t, points: int) -> np.ndarray:
    """D (n, n) with ``D @ x`` the derivative at each of n samples t (n,) of the polynomial through
    the ``points`` samples nearest to it (a window kept inside [0, n), centred where it fits);
    an edge of fewer samples uses all it has (order n - 1; a single sample: derivative 0)."""
    n = len(t)
    points = min(points, n)
    D = np.zeros((n, n))
    if n < 2:
        return D
    for s in range(n):
        lo = min(max(s - points // 2, 0), n - points)
        h = (t[lo + points - 1] - t[lo]) / (points - 1)
        off = (t[lo : lo + points] - t[s]) / h  # scaled offsets: a well-conditioned Vandermonde
        V = np.vander(off, points, increasing=True).T  # V[i, j] = off_j^i
        rhs = np.zeros(points)
        rhs[1] = 1.0
        D[s, lo : lo + points] = np.linalg.solve(V, rhs) / h
    return D


def sample_derivative(x, t, edge, points: int = POINTS) -> np.ndarray:
    """d/dt of sampled x (K, ...) at times t (K,), edge by edge (edge (K,) int): the derivative
    of the polynomial through the ``points`` samples nearest inside the same edge (order
    ``points - 1``; one-sided windows at the edge ends, never across a subgoal, where velocities
    and forces may jump; an edge shorter than ``points`` samples uses all of them). Host-side
    (numpy)."""
    x = np.asarray(x, float)
    out = np.zeros_like(x)
    for e in np.unique(edge):
        idx = np.nonzero(edge == e)[0]
        D = _derivative_matrix(np.asarray(t, float)[idx], points)
        out[idx] = np.tensordot(D, x[idx], axes=1)
    return out


def angular_velocity(R, t, edge, points: int = POINTS) -> np.ndarray:
    """Angular velocity (K, 3) in {U} from rotation samples R (K, 3, 3): vee(Rdot R^T), Rdot by
    :func:`sample_derivative`. Host-side (numpy)."""
    Rd = sample_derivative(R, t, edge, points)
    W = np.einsum("kab,kcb->kac", Rd, R)
    return 0.5 * np.stack(
        [W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]], axis=1
    )


@dataclasses.dataclass(frozen=True)
class PlanSamples:
    """What the checks of :func:`check_plan` share, computed once from a read plan by
    :func:`_plan_samples` (host-side numpy, float64). Shapes: K samples, E edges, F fingers,
    J joints, L links. Velocities and accelerations are the check's own
    :func:`sample_derivative` differences within each edge."""

    plan: dict  # the read plan (meta, nodes)
    cfg: Config
    model: HandModel
    t: np.ndarray  # (K,) sample times
    edge: np.ndarray  # (K,) int, the edge of each sample
    x: np.ndarray  # (K, 3) object position
    R: np.ndarray  # (K, 3, 3) object rotation
    q: np.ndarray  # (K, J)
    qd: np.ndarray  # (K, J)
    tau: np.ndarray  # (K, J)
    # contact points and normals: the plan's, except where ``touching`` is False (a lifted
    # finger between its edge's ends, NaN in the plan): there the plate's face centre and normal,
    # finite stand-ins that no contact check reads
    c: np.ndarray  # (K, F, 3) contact points
    n: np.ndarray  # (K, F, 3) contact normals (the plates')
    f: np.ndarray  # (K, F, 3) contact forces on the object (the plan's)
    f_load: np.ndarray  # (K, F, 3) the forces the object and the hand feel: f, 0 where lifted
    mode: np.ndarray  # (E, F) each edge's contact modes (ROLLING / SLIDING / LIFTED)
    mode_kf: np.ndarray  # (K, F) the mode of each sample's edge
    lifted: np.ndarray  # (K, F) bool, the sample's edge lifts the finger (mode_kf == LIFTED)
    interior: np.ndarray  # (K,) bool, neither the first nor the last sample of its edge
    touching: np.ndarray  # (K, F) bool, a contact to check: not (lifted and interior)
    radii: np.ndarray  # (3,) object semi-axes
    g: np.ndarray  # (3,) gravity
    Rl: np.ndarray  # (K, L, 3, 3) link rotations (forward kinematics)
    pl: np.ndarray  # (K, L, 3) link origins
    frame: np.ndarray  # (K, F, 3, 3) plate frames, columns u, v, normal
    face: np.ndarray  # (K, F, 3) plate face centres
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
    def meta(self) -> dict:
        return self.plan["meta"]

    @property
    def n_edges(self) -> int:
        return len(self.mode)

    @property
    def loaded(self) -> np.ndarray:
        """(K, F) bool: the finger may carry force there (not lifted)."""
        return ~self.lifted


def check_plan(plan: dict) -> list[Check]:
    """Re-verify a read plan (:func:`~jaxmanip.io.planfile.read_plan`) from its own samples and
    the model its meta names; one :class:`Check` per property. Host-side; computes in float64
    inside a ``jax.enable_x64`` context, leaving the process's setting as it was."""
    with jax.enable_x64(True):
        s = _plan_samples(plan)
        return [check(s) for check in _CHECKS]


def _result(name: str, ok, detail: str, margin=None) -> Check:
    return Check(name, bool(ok), detail, None if margin is None else float(margin))


def _finger_jacobians(model: HandModel, Rk, pk, ck) -> list[jax.Array]:
    """The (3, J) point Jacobians of each finger's leaf link at its contact point ck (F, 3)."""
    return [
        point_jacobian_from_frames(model, Rk, pk, leaf, ck[i])
        for i, leaf in enumerate(list(model.leaf))
    ]


# The per-sample kernels of the checks, jitted once for the module: the hand model is an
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
        return jnp.stack([J @ qdk for J in _finger_jacobians(model, Rk, pk, ck)])

    return jax.vmap(one)(Rl, pl, c, qd)


@jax.jit
def _hand_torque(model: HandModel, g, q, qd, qdd, Rl, pl, c, f):
    """(K, J) ``M qdd + C qd + g_H + sum J_i^T f_i`` per sample."""

    def one(qk, qdk, qddk, Rk, pk, ck, fk_):
        tau0 = dynamics.inverse_dynamics(model, qk, qdk, qddk, g)
        for i, J in enumerate(_finger_jacobians(model, Rk, pk, ck)):
            tau0 = tau0 + J.T @ fk_[i]
        return tau0

    return jax.vmap(one)(q, qd, qdd, Rl, pl, c, f)


@jax.jit
def _plate_distances(model: HandModel, Rl, pl):
    """(K, P) the distances between the plates of different fingers, per sample."""
    return jax.vmap(lambda a, b: plate_distances(model, a, b))(Rl, pl)


@jax.jit
def _plate_object_gaps(model: HandModel, radii, x, R, Rl, pl):
    """(K, F) the separating-axis lower bounds of each plate's distance to the object."""
    return jax.vmap(lambda a, b, c, d: plate_object_gap(model, radii, a, b, c, d))(x, R, Rl, pl)


def _interior(edge) -> np.ndarray:
    """(K,) bool: the samples that are neither the first nor the last of their edge."""
    edge = np.asarray(edge)
    new = np.r_[True, edge[1:] != edge[:-1]]
    return ~new & ~np.r_[new[1:], True]


def _plan_samples(plan: dict) -> PlanSamples:
    """The shared samples of ``plan`` (call inside ``jax.enable_x64``)."""
    cfg, model = plan_model(plan)
    t, edge = plan["t"], plan["edge"]
    x, R = plan["object_pos"], plan["object_rot"]
    f, qd = plan["contact_force"], plan["qd"]
    mode_kf = plan["mode"][edge]
    lifted = mode_kf == LIFTED
    interior = _interior(edge)
    touching = ~(lifted & interior[:, None])
    radii = np.asarray(cfg.object.radii)
    Rl, pl, frame, face = (np.asarray(a) for a in _link_frames(model, jnp.asarray(plan["q"])))
    c = np.where(touching[..., None], plan["contact_point"], face)
    n = np.where(touching[..., None], plan["contact_normal"], frame[:, :, :, 2])
    r = c - x[:, None, :]
    fn = np.einsum("kfa,kfa->kf", f, n)
    ft = f - fn[..., None] * n
    v_obj = sample_derivative(x, t, edge)
    w_obj = angular_velocity(R, t, edge)
    v_o = v_obj[:, None, :] + np.cross(w_obj[:, None, :], r)

    v_rel = v_o - np.asarray(_finger_velocities(model, *(jnp.asarray(a) for a in (Rl, pl, c, qd))))
    v_n = np.einsum("kfa,kfa->kf", v_rel, n)
    return PlanSamples(
        plan=plan,
        cfg=cfg,
        model=model,
        t=t,
        edge=edge,
        x=x,
        R=R,
        q=plan["q"],
        qd=qd,
        tau=plan["tau"],
        c=c,
        n=n,
        f=f,
        f_load=np.where(lifted[..., None], 0.0, f),
        mode=plan["mode"],
        mode_kf=mode_kf,
        lifted=lifted,
        interior=interior,
        touching=touching,
        radii=radii,
        g=np.asarray(cfg.world.gravity),
        Rl=Rl,
        pl=pl,
        frame=frame,
        face=face,
        r=r,
        c_local=np.einsum("kba,kfb->kfa", R, r),
        fn=fn,
        ft=ft,
        ftn=np.linalg.norm(ft, axis=-1),
        v_obj=v_obj,
        w_obj=w_obj,
        a_obj=sample_derivative(v_obj, t, edge),
        alpha_obj=sample_derivative(w_obj, t, edge),
        v_rel=v_rel,
        v_n=v_n,
        v_t=v_rel - v_n[..., None] * n,
    )


def _check_counts(s: PlanSamples) -> Check:
    meta = s.meta
    names = [mode_name(mm) for mm in s.mode]
    n_switches = switches(names)
    ok = (
        meta.get("edges") == len(names)
        and meta.get("mode_sequence") == names
        and meta.get("switches") == n_switches
    )
    return _result(
        "counts",
        ok,
        f"{len(names)} edges, modes {' -> '.join(names)}, {n_switches} switches "
        f"(meta: {meta.get('edges')}, {meta.get('mode_sequence')}, {meta.get('switches')})",
    )


def _check_continuity(s: PlanSamples) -> Check:
    """Continuity at the subgoals and rest at the nodes."""
    E, edge, x, R, tol = s.n_edges, s.edge, s.x, s.R, TOL["continuity"]
    nodes_pos, nodes_rot = s.plan["nodes_pos"], s.plan["nodes_rot"]
    bad = []
    for e in range(E):
        idx = np.nonzero(edge == e)[0]
        if len(idx) < 2 or np.any(np.diff(idx) != 1):
            bad.append(f"edge {e} samples not contiguous")
            continue
        if not np.allclose(x[idx[0]], nodes_pos[e], atol=tol) or not np.allclose(
            R[idx[0]], nodes_rot[e], atol=tol
        ):
            bad.append(f"edge {e} does not start at node {e}")
        if e == E - 1 and (
            not np.allclose(x[idx[-1]], nodes_pos[E], atol=tol)
            or not np.allclose(R[idx[-1]], nodes_rot[E], atol=tol)
        ):
            bad.append("the last edge does not end at the goal")
        if e > 0:
            prev = np.nonzero(edge == e - 1)[0][-1]
            for k_, arr in (("q", s.q), ("object_pos", x), ("object_rot", R)):
                if not np.allclose(arr[prev], arr[idx[0]], atol=tol):
                    bad.append(f"{k_} jumps between edges {e - 1} and {e}")
            bad += _contact_jumps(s.plan, prev, idx[0], f"edges {e - 1} and {e}")
        if np.max(np.abs(s.qd[idx[[0, -1]]])) > TOL["rest"]:
            bad.append(f"hand not at rest at the ends of edge {e}")
    return _result(
        "continuity",
        not bad,
        "; ".join(bad)
        or f"{E} edges join at their subgoals (pose, joints, contacts), hand at rest there",
    )


def _contact_jumps(plan: dict, k0: int, k1: int, where: str) -> list[str]:
    """The contacts (the plan's points and normals, a touchdown included) that differ between
    samples k0 and k1 by more than ``TOL["continuity"]``, NaN counting as a jump."""
    bad = []
    for key in ("contact_point", "contact_normal"):
        a, b = plan[key][k0], plan[key][k1]
        jumps = np.nonzero(~np.all(np.isclose(a, b, rtol=0.0, atol=TOL["continuity"]), -1))[0]
        if len(jumps):
            bad.append(f"{key} of finger(s) {jumps.tolist()} jumps between {where}")
    return bad


def _check_regrasp_edges(s: PlanSamples) -> Check:
    """DESIGN section 6: every edge that lifts a finger lifts exactly one, the others rolling,
    with the object at rest; the lifted finger at rest at both ends, in contact there and at
    no sample between (NaN contact point and normal)."""
    edges = [e for e in range(s.n_edges) if np.any(s.mode[e] == LIFTED)]
    if not edges:
        return _result("regrasp edges", True, "no regrasp edges")
    bad = [m for e in edges for m in _regrasp_problems(s, e)]
    which = ", ".join(
        f"edge {e} {mode_name(s.mode[e])} lifts finger {int(np.argmax(s.mode[e] == LIFTED))}"
        for e in edges
    )
    return _result(
        "regrasp edges",
        not bad,
        "; ".join(bad)
        or f"{len(edges)} of {s.n_edges} edges ({which}): the others rolling, the object at rest (within "
        f"{TOL['object_rest']:g} m and rotation entries), the lifted finger at rest at both ends "
        f"(|qd| <= {TOL['rest']:g} rad/s) and off the object between (contact NaN)",
    )


def _regrasp_problems(s: PlanSamples, e: int) -> list[str]:
    """What regrasp edge e breaks of DESIGN section 6 (one message each)."""
    idx = np.nonzero(s.edge == e)[0]
    mode = s.mode[e]
    lifted = np.nonzero(mode == LIFTED)[0]
    bad = []
    if len(lifted) != 1:
        bad.append(f"edge {e} lifts fingers {lifted.tolist()}: a regrasp edge lifts one")
    if np.any(mode[mode != LIFTED] != ROLLING):
        bad.append(f"edge {e} ({mode_name(mode)}): the fingers it does not lift must roll")
    dx = np.abs(s.x[idx] - s.x[idx[0]]).max(1)
    dR = np.abs(s.R[idx] - s.R[idx[0]]).max((1, 2))
    moved = np.maximum(dx, dR)  # (samples of the edge,), NaN where a pose is not finite
    if not np.max(moved) <= TOL["object_rest"]:
        k = int(np.argmax(np.where(np.isnan(moved), np.inf, moved)))
        bad.append(
            f"edge {e}: the object moves during the regrasp (at sample {int(idx[k])} by "
            f"{dx[k]:.1e} m, rotation entries by {dR[k]:.1e}; at rest within "
            f"{TOL['object_rest']:g})"
        )
    for i in lifted:
        bad += _lifted_finger_problems(s, e, idx, int(i))
    return bad


def _lifted_finger_problems(s: PlanSamples, e: int, idx, i: int) -> list[str]:
    """What finger i, lifted on edge e (samples idx), breaks: rest and a contact at both
    ends, no contact (NaN) between."""
    joints = list(s.model.finger_joints[i])
    c, n = s.plan["contact_point"], s.plan["contact_normal"]
    bad = []
    for end, k in (("first", int(idx[0])), ("last", int(idx[-1]))):
        v = float(np.max(np.abs(s.qd[k, joints])))
        if not v <= TOL["rest"]:
            bad.append(
                f"edge {e}: lifted finger {i} not at rest at its {end} sample {k} "
                f"(max |qd| of its joints {v:.1e} rad/s > {TOL['rest']:g})"
            )
        if not (np.all(np.isfinite(c[k, i])) and np.all(np.isfinite(n[k, i]))):
            bad.append(f"edge {e}: lifted finger {i} has no contact at its {end} sample {k}")
    inner = idx[1:-1]
    for key, a in (("contact_point", c), ("contact_normal", n)):
        set_ = inner[~np.all(np.isnan(a[inner, i]), -1)]
        if len(set_):
            bad.append(
                f"edge {e}: lifted finger {i}'s {key} is not NaN at {len(set_)} samples "
                f"between the ends (first {int(set_[0])})"
            )
    return bad


def _check_start_and_goal(s: PlanSamples) -> Check:
    """The path's first node is the config's X_init and its last X_goal, or a pose inside
    ``planner.goal_tolerance`` of it (mm and deg, both). X_goal from the config's goal keys
    (:func:`jaxmanip.planning.task.goal_pose`), relative to ``task.init_position`` or, where the config
    leaves that to the grasp solve, to the plan's first node."""
    import dataclasses as dc

    from .planning.poses import goal_pose, initial_pose

    cfg, tol = s.cfg, TOL["continuity"]
    nodes_pos, nodes_rot = s.plan["nodes_pos"], s.plan["nodes_rot"]
    if cfg.task.init_position is None:
        init = tuple(float(v) for v in nodes_pos[0])
        cfg = dc.replace(cfg, task=dc.replace(cfg.task, init_position=init))
    x0, R0 = (np.asarray(a) for a in initial_pose(cfg))
    xg, Rg = (np.asarray(a) for a in goal_pose(cfg))
    bad = []
    if not (np.allclose(nodes_pos[0], x0, atol=tol) and np.allclose(nodes_rot[0], R0, atol=tol)):
        bad.append("the path does not start at X_init")
    d = float(np.linalg.norm(nodes_pos[-1] - xg))
    cos = np.clip((np.trace(Rg.T @ nodes_rot[-1]) - 1.0) / 2.0, -1.0, 1.0)
    ang = float(np.degrees(np.arccos(cos)))
    mm, deg = cfg.planner.goal_tolerance
    exact = np.allclose(nodes_pos[-1], xg, atol=tol) and np.allclose(nodes_rot[-1], Rg, atol=tol)
    region = (mm > 0 or deg > 0) and d <= 1e-3 * mm and ang <= deg
    if not (exact or region):
        bad.append(
            f"the path ends {1e3 * d:.3g} mm, {ang:.3g} deg from X_goal "
            f"(planner.goal_tolerance {mm:g} mm, {deg:g} deg)"
        )
    where = "X_goal" if exact else f"{1e3 * d:.2f} mm, {ang:.2f} deg from X_goal"
    return _result("start and goal", not bad, "; ".join(bad) or f"from X_init to {where}")


def _worst_at(s: PlanSamples, err, ok) -> str:
    """Where the largest entry of ``err`` (K, F) is, as words for a failing check's line ("" when
    ``ok``): finger, sample, edge."""
    if ok:
        return ""
    k, i = np.unravel_index(np.argmax(np.where(np.isnan(err), np.inf, err)), err.shape)
    return f"; worst: finger {int(i)} at sample {int(k)} of edge {int(s.edge[k])}"


def _check_contact_on_object(s: PlanSamples) -> Check:
    lvl = np.asarray(ellipsoid.level(jnp.asarray(s.radii), jnp.asarray(s.c_local)))
    err = np.where(s.touching, np.abs(lvl - 1), 0.0)  # lifted between its edge's ends: no contact
    ok = np.max(err) <= TOL["surface"]
    return _result(
        "contact on object",
        ok,
        f"max |level - 1| = {np.max(err):.1e}" + _worst_at(s, err, ok),
    )


def _check_contact_on_plate(s: PlanSamples) -> Check:
    gap = np.einsum("kfa,kfa->kf", s.c - s.face, s.frame[:, :, :, 2])
    gap = np.where(s.touching, np.abs(gap), 0.0)
    gap_tol = s.cfg.contact.gap_tol
    ok = np.max(gap) <= gap_tol
    return _result(
        "contact on plate",
        ok,
        f"max plate distance {np.max(gap):.1e} m (tol {gap_tol:g})" + _worst_at(s, gap, ok),
    )


def _check_contact_inside_plate(s: PlanSamples) -> Check:
    uv = np.stack([np.einsum("kfa,kfa->kf", s.c - s.face, s.frame[:, :, :, i]) for i in (0, 1)], -1)
    uv = np.where(s.touching[..., None], uv, 0.0)
    half = np.asarray(s.model.plate_size)[:, :2] / 2
    inside = np.all(np.abs(uv) <= half[None] + 1e-9)
    return _result(
        "contact inside plate",
        inside,
        f"max |u|/half {np.max(np.abs(uv[..., 0]) / half[None, :, 0]):.3f}, "
        f"max |v|/half {np.max(np.abs(uv[..., 1]) / half[None, :, 1]):.3f}"
        + _worst_at(s, np.max(np.abs(uv) / half[None], -1), inside),
        1.0 - np.max(np.abs(uv) / half[None]),
    )


def _check_contact_normals(s: PlanSamples) -> Check:
    n_out = s.c_local / s.radii**2
    n_out = np.einsum("kab,kfb->kfa", s.R, n_out / np.linalg.norm(n_out, axis=-1, keepdims=True))
    err = np.maximum(np.abs(s.frame[:, :, :, 2] - s.n), np.abs(n_out + s.n)).max(-1)
    err = np.where(s.touching, err, 0.0)
    ok = np.max(err) <= TOL["normal"]
    return _result(
        "contact normals",
        ok,
        f"max error {np.max(err):.1e} (plate normal = -object normal = contact_normal)"
        + _worst_at(s, err, ok),
    )


def _check_friction_cones(s: PlanSamples) -> Check:
    contact = s.cfg.contact
    mu, f_min, margin = contact.friction, contact.f_min, contact.friction_margin
    mu_cone = mu * (1.0 - margin)  # rolling cones with the plan's margin
    loaded = s.loaded  # a lifted finger's set is {0}: _lifted_forces
    fn, ftn = np.where(loaded, s.fn, np.inf), np.where(loaded, s.ftn, 0.0)
    slack = np.min(np.where(loaded, mu * fn - ftn, np.inf))
    rolling = s.mode_kf == ROLLING
    roll_slack = np.min((mu_cone * fn - ftn)[rolling]) if rolling.any() else 0.0
    lifted_ok, lifted_detail = _lifted_forces(s)
    return _result(
        "friction cones",
        slack >= -TOL["cone"]
        and roll_slack >= -TOL["cone"]
        and np.min(fn) >= f_min - TOL["cone"]
        and lifted_ok,
        f"min mu f_n - |f_t| = {slack:.2e} N"
        + (
            f", rolling: min mu (1 - m) f_n - |f_t| = {roll_slack:.2e} N (m = {margin:g})"
            if margin > 0
            else ""
        )
        + f", min f_n = {np.min(fn):.3f} N (f_min {f_min:g})"
        + lifted_detail,
        slack,
    )


def _lifted_forces(s: PlanSamples) -> tuple[bool, str]:
    """Whether every lifted finger's force is zero (within ``TOL["lifted_force"]``) at every
    sample of its regrasp edge, and the friction-cone line's words on it ("" with none)."""
    if not s.lifted.any():
        return True, ""
    size = np.where(s.lifted, np.linalg.norm(s.f, axis=-1), 0.0)
    k, i = np.unravel_index(np.argmax(np.where(np.isnan(size), np.inf, size)), size.shape)
    worst, tol = size[k, i], TOL["lifted_force"]
    if worst <= tol:
        return True, f", lifted fingers: max |f| = {worst:.1e} N (must be 0, tol {tol:g})"
    return False, (
        f", lifted finger {int(i)} of edge {int(s.edge[k])} pushes with |f| = {worst:.2e} N at "
        f"sample {int(k)} (a lifted finger's force must be 0, tol {tol:g})"
    )


def _check_no_slip(s: PlanSamples) -> Check:
    rolling = (s.mode_kf != SLIDING) & s.touching  # a lifted finger: at its edge's ends only
    worst = np.max(np.linalg.norm(s.v_rel, axis=-1)[rolling]) if rolling.any() else 0.0
    return _result(
        "no slip (rolling)", worst <= TOL["slip_rolling"], f"max |v_rel| = {worst:.2e} m/s"
    )


def _check_normal_velocity(s: PlanSamples) -> Check:
    v_n = np.where(s.touching, s.v_n, 0.0)
    return _result(
        "normal velocity",
        np.max(np.abs(v_n)) <= TOL["slip_normal"],
        f"max |v_n| = {np.max(np.abs(v_n)):.2e} m/s",
    )


def _check_sliding_friction(s: PlanSamples) -> Check:
    v_t = s.v_t
    mu, fn, ftn = s.cfg.contact.friction, s.fn, s.ftn
    slipping = (s.mode_kf == SLIDING) & (
        np.linalg.norm(v_t, axis=-1) > 10 * s.cfg.contact.slip_tol + TOL["slip_rolling"]
    )
    if not slipping.any():
        return _result("sliding friction", True, "no slipping samples")
    cosang = -np.einsum("kfa,kfa->kf", s.ft, v_t)[slipping] / (
        ftn[slipping] * np.linalg.norm(v_t, axis=-1)[slipping] + 1e-300
    )
    on_edge = np.max(np.abs(ftn - mu * fn)[slipping])
    return _result(
        "sliding friction",
        np.min(cosang) >= TOL["friction_angle"] and on_edge <= 1e-6 + 1e-6 * np.max(fn),
        f"{int(slipping.sum())} slipping samples: min cos(-f_t, v_t) = {np.min(cosang):.4f}, "
        f"max ||f_t| - mu f_n| = {on_edge:.1e} N",
    )


def _check_object_newton_euler(s: PlanSamples) -> Check:
    """Newton-Euler of the object (eq. 10), accelerations by the check's differences."""
    m, w = s.cfg.object.mass, s.w_obj
    I_body = np.asarray(ellipsoid.inertia(jnp.asarray(s.radii), m))
    Iw = np.einsum("kab,bc,kdc->kad", s.R, I_body, s.R)
    f = s.f_load  # a lifted finger pushes with nothing
    res_f = f.sum(1) + m * s.g - m * s.a_obj
    res_m = np.cross(s.r, f).sum(1) - (
        np.einsum("kab,kb->ka", Iw, s.alpha_obj) + np.cross(w, np.einsum("kab,kb->ka", Iw, w))
    )
    return _result(
        "object Newton-Euler",
        np.max(np.abs(res_f)) <= TOL["force_balance"]
        and np.max(np.abs(res_m)) <= TOL["moment_balance"],
        f"max force residual {np.max(np.abs(res_f)):.2e} N, moment {np.max(np.abs(res_m)):.2e} N m",
    )


def _hand_torques(s: PlanSamples, qdd_list) -> list[np.ndarray]:
    """(K, J) ``M qdd + C qd + g_H + sum J_i^T f_i`` for each qdd (K, J) of ``qdd_list``."""
    g = jnp.asarray(s.g)
    q, qd = jnp.asarray(s.q), jnp.asarray(s.qd)
    others = tuple(jnp.asarray(v) for v in (s.Rl, s.pl, s.c, s.f_load))  # lifted: J^T 0
    return [
        np.asarray(_hand_torque(s.model, g, q, qd, jnp.asarray(a_), *others)) for a_ in qdd_list
    ]


def _check_hand_dynamics(s: PlanSamples) -> Check:
    """Eq. (11), ``tau = M qdd + C qd + g_H + sum J_i^T f_i``, within the differences' spread."""
    qdd_list = [sample_derivative(s.qd, s.t, s.edge, p) for p in (POINTS, POINTS - 2, POINTS + 2)]
    tau_ref, tau_ref5, tau_ref9 = _hand_torques(s, qdd_list)
    err = np.linalg.norm(s.tau - tau_ref, axis=1)
    scale = np.maximum(np.linalg.norm(tau_ref, axis=1), TOL["hand_dynamics_atol"])
    # M (qdd - qdd5), M (qdd - qdd9): the spread of the fits, the differences' own uncertainty
    unc = np.maximum(*(np.linalg.norm(tau_ref - x, axis=1) for x in (tau_ref5, tau_ref9)))
    tol = TOL["hand_dynamics_rtol"] * scale + 2 * unc + TOL["hand_dynamics_atol"]
    k = int(np.argmax(err / tol))
    spread = unc / scale
    resolved = float(np.max(spread)) <= TOL["hand_dynamics_spread"]
    return _result(
        "hand dynamics (eq. 11)",
        bool(np.all(err <= tol)) and resolved,
        f"max |tau - tau_ref| / |tau_ref| = {np.max(err / scale):.1e}, worst against its "
        f"tolerance at sample {k} (edge {int(s.edge[k])}): {err[k] / scale[k]:.1e} <= "
        f"{TOL['hand_dynamics_rtol']:g} + 2 x {spread[k]:.1e} (the spread of the {POINTS - 2}- to "
        f"{POINTS + 2}-sample qdd); the spread at most {np.max(spread):.1e} of |tau| (must be <= "
        f"{TOL['hand_dynamics_spread']:g}: samples that resolve the motion); tau_ref = M qdd + C qd "
        f"+ g_H + J^T f, qdd by {POINTS}-sample differences of qd",
    )


def _check_clearance(s: PlanSamples) -> Check:
    """DESIGN section 4: plates of different fingers (exact face distances), the point samples
    of the links between fingers and against the object, as the planner checks."""
    from .planning.params import body_points

    model, Rl, pl = s.model, s.Rl, s.pl
    clr = s.cfg.contact.clearance
    d_plates = np.asarray(_plate_distances(model, jnp.asarray(Rl), jnp.asarray(pl))).reshape(
        len(s.t), -1
    )
    links, pts_local, finger, on_obj, between = body_points(model)
    pts = np.einsum("kpab,pb->kpa", Rl[:, links], pts_local) + pl[:, links]
    ia, ib = np.nonzero(
        between[:, None]
        & between[None]
        & (finger[:, None] != finger[None])
        & np.triu(np.ones((len(links),) * 2, dtype=bool), 1)
    )
    d_pts = np.linalg.norm(pts[:, ia] - pts[:, ib], axis=-1)
    d_plates_min = np.min(d_plates, initial=np.inf)
    d_fingers = min(d_plates_min, np.min(d_pts, initial=np.inf))
    obj_local = np.einsum("kba,kpb->kpa", s.R, pts[:, on_obj] - s.x[:, None, :])
    lvl_links = np.asarray(ellipsoid.level(jnp.asarray(s.radii), jnp.asarray(obj_local)))
    lvl_min = np.min(lvl_links, initial=np.inf)
    lifted_ok, lifted_detail = _lifted_plates_clear(s)
    return _result(
        "clearance",
        d_fingers >= clr - 1e-9 and lvl_min >= 1.0 + clr / np.max(s.radii) - 1e-9 and lifted_ok,
        f"min finger-finger distance {d_fingers * 1000:.1f} mm (plates {d_plates_min * 1000:.1f} mm), "
        f"links vs object: min level {lvl_min:.4f} (clearance {clr * 1000:g} mm)" + lifted_detail,
    )


def _lifted_plates_clear(s: PlanSamples) -> tuple[bool, str]:
    """Whether each lifted plate stays out of the object between its regrasp edge's ends:
    :func:`~jaxmanip.kernels.collision.plate_object_gap` >= -``contact.gap_tol`` (a lower bound of the
    distance, 0 touching; a contact's own tolerance), and the clearance line's words on it ("" with
    no such sample). The lifted plate's start and touchdown are contacts, checked as such."""
    free = ~s.touching
    if not free.any():
        return True, ""
    gap_tol = s.cfg.contact.gap_tol
    gap = np.asarray(
        _plate_object_gaps(s.model, *(jnp.asarray(a) for a in (s.radii, s.x, s.R, s.Rl, s.pl)))
    )
    gap = np.where(free, gap, np.inf)
    k, i = np.unravel_index(np.argmin(np.where(np.isnan(gap), -np.inf, gap)), gap.shape)
    worst = gap[k, i]
    where = f"finger {int(i)}, sample {int(k)} of edge {int(s.edge[k])}"
    return bool(worst >= -gap_tol), (
        f", lifted plates vs object: min gap bound {worst * 1000:.3g} mm at {where} (must be >= "
        f"-gap_tol = {-gap_tol * 1000:g} mm)"
    )


def _check_joint_limits(s: PlanSamples) -> Check:
    q, lo, hi = s.q, np.asarray(s.model.lower), np.asarray(s.model.upper)
    margin = np.min(np.minimum(q - lo, hi - q))
    return _result(
        "joint limits",
        np.all((q >= lo - 1e-9) & (q <= hi + 1e-9)),
        f"min margin {margin:.3f} rad",
        margin,
    )


def _check_torque_limits(s: PlanSamples) -> Check:
    eff = np.asarray(s.model.effort)
    scale = 1.0 - s.cfg.hand.effort_margin  # the plan's declared headroom
    ratio = np.max(np.abs(s.tau) / eff)
    return _result(
        "torque limits",
        np.all(np.abs(s.tau) <= scale * eff + 1e-9),
        f"max |tau|/effort = {ratio:.3f}" + (f" (planned within {scale:g})" if scale < 1 else ""),
        1.0 - ratio,
    )


# The checks of check_plan, in the order of its lines.
_CHECKS: tuple[Callable[[PlanSamples], Check], ...] = (
    _check_counts,
    _check_continuity,
    _check_regrasp_edges,
    _check_start_and_goal,
    _check_contact_on_object,
    _check_contact_on_plate,
    _check_contact_inside_plate,
    _check_contact_normals,
    _check_friction_cones,
    _check_no_slip,
    _check_normal_velocity,
    _check_sliding_friction,
    _check_object_newton_euler,
    _check_hand_dynamics,
    _check_clearance,
    _check_joint_limits,
    _check_torque_limits,
)
