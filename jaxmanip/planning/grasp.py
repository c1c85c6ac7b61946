"""The initial grasp: inverse kinematics of the plates onto the ellipsoid, and its statics.

Each finger's plate touches the configured surface point (``grasp.azimuth_deg``,
``grasp.elevation_deg``) at its face centre with its face normal along the inward surface
normal there (:func:`solve_ik`, damped Gauss-Newton on all joints at once); the object is held
against gravity by the least-torque forces in the cones (eq. 20's integrand). Where
``task.init_position`` is left out, :func:`resolve_task` finds it first: the same placement
solved jointly over the joints and the object's centre (docs/local_planner.md, "The initial
grasp").
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..config import Config
from ..errors import ConfigError, JaxmanipError
from ..kernels import dynamics, ellipsoid, fingertip, friction, geometry
from ..kernels import shape as shapes
from ..kernels.contact import ContactState, contact_state, grasp_map, hand_jacobian
from ..kernels.hand import HandModel, forward_kinematics, plate_boxes, plate_frames, plate_half_size
from .ik import Linearization, damped_gauss_newton, damped_step
from .poses import initial_pose


def grasp_targets(obj, x_O, R_O, azimuth, elevation):
    """Target contact points (F, 3) and inward normals (F, 3) in {U} from parametric angles
    [rad] on the object ``obj`` (an ObjectShape or an ellipsoid's radii)."""
    pts, nin = [], []
    for az, el in zip(azimuth, elevation, strict=True):
        p = shapes.surface_point(obj, az, el)
        n = shapes.outward_normal(obj, p)
        pts.append(x_O + R_O @ p)
        nin.append(-(R_O @ n))
    return jnp.stack(pts), jnp.stack(nin)


IK_ITERATIONS = 60  # the grasp IK's damped Gauss-Newton steps


# a round tip touches wherever its sphere meets the object: the direction of its cap is left
# to the guess (weight 0 against the plates' 1; the contact must then lie on the usable cap,
# checked after the solve; docs/design.md, "Round fingertips")
ROUND_TIP_NORMAL_WEIGHT = 0.0


def _touch(model: HandModel, obj, x_O, R_O, q, targets, normals):
    """Each fingertip's placement at q against target points and inward normals (F, 3):
    ``(gap (F,), miss (F, 3), normal miss (F, 3))``. A plate: its face plane's gap, face
    centre - target, face normal - target normal. A round tip: its sphere's gap, centre - (target
    - r normal) (the sphere touching at the target), and ROUND_TIP_NORMAL_WEIGHT (cap centre -
    target normal), 0: no term."""
    R, p = forward_kinematics(model, q)
    frame, face = plate_frames(model, R, p)
    miss, dn = face - targets, frame[:, :, 2] - normals
    if not all(model.round_tips):  # plates touch ellipsoids only (config.check_against_model)
        radii = shapes.as_shape(obj).radii
        gap = ellipsoid.distance_to_plane(radii, x_O, R_O, face, frame[:, :, 2])
    else:
        gap = jnp.zeros_like(miss[:, 0])
    if any(model.round_tips):
        sph = np.asarray(model.round_tips)[:, None]
        R_tip, centre = plate_boxes(model, R, p)
        r = jnp.asarray(model.tip_radius, q.dtype)
        _, _, g_s, _ = fingertip.sphere_contacts(obj, x_O, R_O, centre, R_tip, r)
        gap = jnp.where(sph[:, 0], g_s, gap)
        miss = jnp.where(sph, centre + r[:, None] * normals - targets, miss)
        dn = jnp.where(sph, ROUND_TIP_NORMAL_WEIGHT * dn, dn)
    return gap, miss, dn


def _placement_residual(model: HandModel, targets, normals, radii, x_O, R_O):
    """The grasp IK's residual of q (J,): ``(1e3 gap (F,), miss (3F,), normal miss (3F,))`` of
    :func:`_touch`: the touch exact, the place matched in least squares."""

    def residual(q):
        gap, miss, dn = _touch(model, radii, x_O, R_O, q, targets, normals)
        return jnp.concatenate([1e3 * gap, miss.reshape(-1), dn.reshape(-1)])

    return residual


class IKSolution(NamedTuple):
    """:func:`solve_ik`'s answer: q (J,) and rms () the RMS of its residual."""

    q: jnp.ndarray
    rms: jnp.ndarray


@jax.jit
def _ik(model: HandModel, q0, targets, normals, radii, x_O, R_O) -> IKSolution:
    residual = _placement_residual(model, targets, normals, radii, x_O, R_O)
    q = damped_gauss_newton(residual, q0, IK_ITERATIONS, solve=jnp.linalg.solve)
    r = residual(q)
    return IKSolution(q, jnp.sqrt(jnp.mean(r * r)))


def solve_ik(model: HandModel, q0, targets, normals, radii, x_O, R_O) -> IKSolution:
    """Joint angles q (J,) that make every plate touch the ellipsoid (radii, posed at x_O, R_O)
    with its face centre near ``targets`` (F,3) and its face normal near ``normals`` (F,3):
    :func:`jaxmanip.planning.ik.damped_gauss_newton` from q0 (J,) on the
    :func:`_placement_residual`, 60 steps. Returns an :class:`IKSolution` (q, rms)."""
    return _ik(model, q0, targets, normals, radii, x_O, R_O)


# Acceptance of the joint (q, x_O) solve of :func:`resolve_task` (stated tolerances): every
# plate touches (|gap| [m]); the least-squares misfit, RMS over the fingers, of the plates' face
# centres to the target points [m] and of their normals to the inward surface normals (unit
# vectors) is small; the solve has converged (the Gauss-Newton step it leaves, rad and m).
RESOLVE_GAP_TOL = 1e-6
RESOLVE_POINT_TOL = 0.03
RESOLVE_NORMAL_TOL = 0.05
RESOLVE_STEP_TOL = 1e-7
# weight of (q - q_guess) [rad] against metres: picks the solution near the guess
RESOLVE_REG = 1e-3
RESOLVE_ITERATIONS = 200  # per phase (_resolve)
RESOLVE_IK_TOL = 1e-4  # [rad]: initial_grasp's IK from q_guess finds the same hand state


class Resolution(NamedTuple):
    """:func:`_resolve`'s answer: q (J,), x (3,) the solution; R_O (3, 3); gap (F,); the
    plates' point and normal misfits (F,); step () the largest component of the Gauss-Newton
    step left (~0 at a least-squares minimum, large at a stall); contacts (ContactState) there;
    targets, normals (F, 3) in {U} (for :func:`_ik`)."""

    q: jnp.ndarray
    x: jnp.ndarray
    R_O: jnp.ndarray
    gap: jnp.ndarray
    point_misfit: jnp.ndarray
    normal_misfit: jnp.ndarray
    step: jnp.ndarray
    contacts: ContactState
    targets: jnp.ndarray
    normals: jnp.ndarray


def _resolve_parts(model: HandModel, radii, R_O, p_obj, normals, J: int):
    """The placement residual's parts (:func:`_touch`) at z = (q (J,), x_O (3,)); p_obj the
    targets in the object frame."""

    def parts(z):
        q, x = z[:J], z[J:]
        return _touch(model, radii, x, R_O, q, x + p_obj @ R_O.T, normals)

    return parts


def _lm_linearize(residual, z, w_gap) -> Linearization:
    """residual(z, w_gap) and its Jacobian in one forward-mode pass."""
    Jr, r = jax.jacfwd(lambda z, w: (residual(z, w),) * 2, has_aux=True)(z, w_gap)
    return Linearization(r, Jr, Jr.T @ Jr)


@jax.jit
def _resolve(model: HandModel, q_guess, radii, quat, azimuth, elevation, reg) -> Resolution:
    """Levenberg-Marquardt over z = (q, x_O) on the placement residual of :func:`_ik` (targets
    and normals posed at x_O) plus ``reg (q - q_guess)``, from q_guess and the x_O that puts the
    target points' centroid on the plates' centroid. quat: the object's orientation (w, x, y, z);
    azimuth, elevation (F,): the grasp angles [rad]. Returns a :class:`Resolution`.

    Two phases of RESOLVE_ITERATIONS: the touch weighted 1, then 1e3 as in :func:`_ik`
    (docs/local_planner.md, "The initial grasp")."""
    J = q_guess.shape[0]
    R_O = geometry.matrix_from_quat_wxyz(quat / jnp.linalg.norm(quat))
    dt = shapes.as_shape(radii).radii.dtype
    p_obj, n_obj = grasp_targets(radii, jnp.zeros(3, dt), jnp.eye(3, dtype=dt), azimuth, elevation)
    normals = n_obj @ R_O.T
    parts = _resolve_parts(model, radii, R_O, p_obj, normals, J)

    def residual(z, w_gap):
        gap, dp, dn = parts(z)
        return jnp.concatenate(
            [w_gap * gap, dp.reshape(-1), dn.reshape(-1), reg * (z[:J] - q_guess)]
        )

    def step(i, state):
        z, lam = state
        w_gap = jnp.where(i < RESOLVE_ITERATIONS, 1.0, 1e3)  # the phase
        lam = jnp.where(i == RESOLVE_ITERATIONS, 1e-3, lam)
        lin = _lm_linearize(residual, z, w_gap)
        damp = lam * jnp.trace(lin.H) / lin.H.shape[0] + 1e-12
        z_new = z - damped_step(lin, damp, jnp.linalg.solve)
        r_new = residual(z_new, w_gap)
        better = r_new @ r_new < lin.r @ lin.r
        # a step that lowers the residual is taken and the damping relaxed; else damp more
        lam = jnp.where(better, jnp.maximum(lam / 3, 1e-12), lam * 4)
        return jnp.where(better, z_new, z), lam

    R, p = forward_kinematics(model, q_guess)
    _, face = plate_frames(model, R, p)
    z = jnp.concatenate([q_guess, jnp.mean(face, 0) - R_O @ jnp.mean(p_obj, 0)])
    lam = jnp.asarray(1e-3, z.dtype)
    z, _ = jax.lax.fori_loop(0, 2 * RESOLVE_ITERATIONS, step, (z, lam))
    gap, dp, dn = parts(z)
    lin = _lm_linearize(residual, z, 1e3)  # the Gauss-Newton step left
    dz = damped_step(lin, 1e-12 * jnp.trace(lin.H) / lin.H.shape[0], jnp.linalg.solve)
    q, x = z[:J], z[J:]
    return Resolution(
        q=q, x=x, R_O=R_O, gap=gap, point_misfit=jnp.linalg.norm(dp, axis=-1),
        normal_misfit=jnp.linalg.norm(dn, axis=-1), step=jnp.max(jnp.abs(dz)),
        contacts=contact_state(model, radii, q, x, R_O), targets=x + p_obj @ R_O.T,
        normals=normals,
    )  # fmt: skip


def _clearance_problems(cfg: Config, model: HandModel, radii, cs, x_O, R_O) -> list[str]:
    """The clearance checks of REACHABLE (links vs the object, points of different fingers) at
    one hand state (host arrays)."""
    from .params import body_points, finger_radius, object_reach

    links, local, finger, on_obj, between, radius = body_points(model)
    pts = cs.link_p[links] + np.einsum("pab,pb->pa", cs.link_R[links], local)
    c = cfg.contact.clearance
    out = []
    o = shapes.as_shape(radii)
    semi, e = np.asarray(o.radii, np.float64), float(o.exponent)
    u = (pts[on_obj] - x_O) @ R_O / semi  # the level: |u| for an ellipsoid, its e-norm beyond
    lvl = np.linalg.norm(u, axis=-1) if e == 2.0 else np.sum(np.abs(u) ** e, -1) ** (1.0 / e)
    a_max = float(np.max(semi))
    lvl = lvl - object_reach(radius[on_obj], c) / a_max  # a thick link's near side
    if np.any(lvl < 1.0 + c / a_max):
        out.append("a link is inside the object or closer to it than contact.clearance")
    idx = np.flatnonzero(between)
    a, b = np.triu_indices(idx.size, 1)
    a, b = idx[a], idx[b]
    keep = finger[a] != finger[b]
    a, b = a[keep], b[keep]
    tip = finger_radius(on_obj, radius)
    d = np.linalg.norm(pts[a] - pts[b], axis=-1) - tip[a] - tip[b]
    if d.size and d.min() < c:
        out.append(f"two fingers come {d.min():.4f} m apart (contact.clearance {c:g} m)")
    return out


def resolve_task(cfg: Config, model: HandModel) -> Config:
    """``cfg`` with ``task.init_position`` set where it is left out (None): the object centre
    x_O (orientation ``task.init_quaternion``) at which every plate touches the ellipsoid with
    its face centre at the configured surface point (``grasp.azimuth_deg``,
    ``grasp.elevation_deg``, object frame) and its face normal along the inward surface normal
    there. A config that gives init_position is returned unchanged.

    Solved jointly over (q, x_O) by Levenberg-Marquardt (:func:`_resolve`), from
    q = ``grasp.q_guess_deg``, regularised toward it (weight RESOLVE_REG); the touch exact, the
    place and the normal in least squares (docs/local_planner.md, "The initial grasp").

    ConfigError naming ``task.init_position`` (give it explicitly) when the solve has not
    converged (Gauss-Newton step left above RESOLVE_STEP_TOL), leaves a plate off the object
    (|gap| above RESOLVE_GAP_TOL), misses the targets (RMS above RESOLVE_POINT_TOL m or
    RESOLVE_NORMAL_TOL), puts a contact off its plate, a joint outside its limits or a link
    within ``contact.clearance`` of the object or another finger, or when the grasp inverse
    kinematics from q_guess at the position found (what :func:`initial_grasp` runs) reaches
    another hand state.

    Host-side (numpy and Python; not traceable).
    """
    if cfg.task.init_position is not None:
        return cfg
    f64 = lambda v: jnp.asarray(v, jnp.float64)  # noqa: E731
    radii, q_guess = shapes.of_config(cfg.object), np.deg2rad(cfg.grasp.q_guess_deg)
    out = _resolve(
        model,
        f64(q_guess),
        radii,
        f64(cfg.task.init_quaternion),
        f64(np.deg2rad(cfg.grasp.azimuth_deg)),
        f64(np.deg2rad(cfg.grasp.elevation_deg)),
        f64(RESOLVE_REG),
    )
    out = jax.tree.map(np.asarray, out)
    q, x = out.q, out.x
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(x))):
        problems = ["the solve diverged"]
    else:
        problems = _solve_problems(out) + _hand_problems(cfg, model, out)
        problems += _clearance_problems(cfg, model, radii, out.contacts, x, out.R_O)
        if not problems:  # initial_grasp's IK (one compiled program for both) finds this hand
            problems = _ik_problems(model, f64(q_guess), radii, out)
    if problems:
        radii_s = ", ".join(f"{r:g}" for r in cfg.object.radii)
        raise ConfigError(
            cfg.path,
            "task.init_position",
            f"left out, and the grasp solve finds no initial object position for radii "
            f"({radii_s}): " + "; ".join(problems) + ". Give task.init_position explicitly "
            "(or change grasp.q_guess_deg or the grasp angles)",
        )
    return dataclasses.replace(
        cfg, task=dataclasses.replace(cfg.task, init_position=tuple(float(v) for v in x))
    )


def _solve_problems(out: Resolution) -> list[str]:
    """What is wrong with :func:`_resolve`'s answer ``out`` (host arrays) as a solve: not
    converged, targets missed, a plate off the object."""
    problems = []
    step, gap, dp, dn = out.step, out.gap, out.point_misfit, out.normal_misfit
    if step > RESOLVE_STEP_TOL:
        problems.append(
            f"the solve did not converge (Gauss-Newton step left {step:.1e} > {RESOLVE_STEP_TOL:g})"
        )
    rms_p, rms_n = float(np.sqrt(np.mean(dp**2))), float(np.sqrt(np.mean(dn**2)))
    if rms_p > RESOLVE_POINT_TOL:
        problems.append(
            f"the plates' centres miss the grasp points by {rms_p:.3f} m RMS "
            f"(> {RESOLVE_POINT_TOL:g} m)"
        )
    if rms_n > RESOLVE_NORMAL_TOL:
        problems.append(
            f"the plates' normals miss the surface normals by {rms_n:.3f} RMS "
            f"(> {RESOLVE_NORMAL_TOL:g})"
        )
    if np.max(np.abs(gap)) > RESOLVE_GAP_TOL:
        problems.append(
            f"a plate does not touch the object (|gap| {np.max(np.abs(gap)):.1e} m "
            f"> {RESOLVE_GAP_TOL:g} m)"
        )
    return problems


def _hand_problems(cfg: Config, model: HandModel, out: Resolution) -> list[str]:
    """Contacts off their plates (``contact.plate_margin`` inside) and joints outside their
    limits at :func:`_resolve`'s answer ``out``."""
    problems = []
    q, cs = out.q, out.contacts
    half = plate_half_size(model, cfg.contact.plate_margin)
    off = np.flatnonzero(np.any(np.abs(cs.uv) > half, axis=-1))
    if off.size:
        problems.append(
            "the contact lies off the plate of finger " + ", ".join(str(i + 1) for i in off)
        )
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    out_of_limits = np.flatnonzero((q < lo) | (q > hi))
    if out_of_limits.size:
        names = [
            f"{model.joint_names[j]} = {np.rad2deg(q[j]):.1f} deg not in "
            f"[{np.rad2deg(lo[j]):.0f}, {np.rad2deg(hi[j]):.0f}]"
            for j in out_of_limits[:3]
        ]
        more = out_of_limits.size - len(names)
        problems.append(
            "joints outside their limits: "
            + ", ".join(names)
            + (f" and {more} more" if more else "")
        )
    return problems


def _ik_problems(model: HandModel, q_guess, radii, out: Resolution) -> list[str]:
    """Whether the grasp IK from ``q_guess`` (what :func:`initial_grasp` runs) reaches the
    hand state :func:`_resolve` found (within RESOLVE_IK_TOL)."""
    f64 = lambda v: jnp.asarray(v, jnp.float64)  # noqa: E731
    q_ik = solve_ik(
        model, q_guess, f64(out.targets), f64(out.normals), radii, f64(out.x), f64(out.R_O)
    ).q
    q = out.q
    dq_ik = float(np.max(np.abs(np.asarray(q_ik) - q)))
    if dq_ik <= RESOLVE_IK_TOL:
        return []
    return [
        f"the grasp IK from grasp.q_guess_deg reaches another hand state ({dq_ik:.1e} "
        "rad away); set grasp.q_guess_deg to [" + ", ".join(f"{v:.2f}" for v in np.rad2deg(q)) + "]"
    ]


@dataclasses.dataclass(frozen=True)
class Grasp:
    """The initial grasp and its statics (host-side arrays, float64)."""

    q: np.ndarray  # (J,) joint angles [rad]
    ik_residual: float
    contacts: ContactState  # contact points, frames, gaps, plate coordinates
    plate_half: np.ndarray  # (F, 2) plate half extents
    force: np.ndarray  # (F, 3) contact-frame forces of finger on object (x, y tangent, z normal)
    force_world: np.ndarray  # (F, 3) the same in {U}
    margin: np.ndarray  # (F,) mu f_z - |f_t| [N]
    tau: np.ndarray  # (J,) joint torques holding the grasp [N m]
    gravity_tau: np.ndarray  # (J,) g_H(q)
    residual: float  # |G f - w| of the force solve
    feasible: bool


def statics_settings(cfg: Config) -> friction.SolverSettings:
    """Solver settings from the config's ``contact`` and ``solver`` sections, all steps run
    (one solve: the grasp's forces are the start of every plan, so take them converged rather
    than at the first step where the verdict is decided)."""
    from ..kernels._pytree import replace
    from .params import solver_settings

    return replace(solver_settings(cfg), early_exit=False)


def initial_grasp(cfg: Config, model: HandModel) -> Grasp:
    """The initial grasp of ``cfg`` (resolved first: :func:`resolve_task`), host-side: the
    hand's q (J,) by inverse kinematics (every plate centre on the object's surface point of
    ``[grasp]``, normals opposed) and its statics, the least-torque forces holding the object at
    rest (eqs. 6, 7, 10, 11 with zero velocities: :func:`~jaxmanip.kernels.friction.solve_forces`,
    converged). Returns a :class:`Grasp`."""
    return grasp_at_init(resolve_task(cfg, model), model)


def grasp_at_init(cfg: Config, model: HandModel) -> Grasp:
    """:func:`initial_grasp` of a resolved ``cfg`` (``task.init_position`` set: resolved once
    by the caller, :func:`jaxmanip.planning.task.task_from_config`). Host-side; returns a
    :class:`Grasp`."""
    dt = jnp.float64
    radii = shapes.of_config(cfg.object, dt)
    x0, R0 = initial_pose(cfg, dt)
    az = jnp.deg2rad(jnp.asarray(cfg.grasp.azimuth_deg, dt))
    el = jnp.deg2rad(jnp.asarray(cfg.grasp.elevation_deg, dt))
    targets, normals = grasp_targets(radii, x0, R0, az, el)
    q0 = jnp.deg2rad(jnp.asarray(cfg.grasp.q_guess_deg, dt))
    ik = solve_ik(model, q0, targets, normals, radii, x0, R0)
    q, ik_res = ik.q, ik.rms
    cs = contact_state(model, radii, q, x0, R0)
    G = grasp_map(cs.point, cs.frame, x0)
    Jc = hand_jacobian(model, cs)
    g = jnp.asarray(cfg.world.gravity, dt)
    I_body = shapes.inertia(radii, cfg.object.mass)
    zero = jnp.zeros(3, dt)
    w = dynamics.object_wrench(cfg.object.mass, I_body, R0, zero, zero, zero, g)
    gH = dynamics.gravity_torques(model, q, g)
    F = model.n_fingers
    sol = friction.solve_forces(
        G,
        w,
        Jc,
        gH,
        jnp.asarray(cfg.cost.torque_weights, dt),
        jnp.zeros(F, bool),
        jnp.zeros((F, 2), dt),
        statics_settings(cfg),
    )
    f = np.asarray(sol.f).reshape(F, 3)
    fw = np.einsum("fab,fb->fa", np.asarray(cs.frame), f)
    return Grasp(
        q=np.asarray(q),
        ik_residual=float(ik_res),
        contacts=jax.tree.map(np.asarray, cs),
        plate_half=plate_half_size(model),
        force=f,
        force_world=fw,
        margin=np.asarray(sol.margin),
        tau=np.asarray(sol.tau),
        gravity_tau=np.asarray(gH),
        residual=float(sol.residual),
        feasible=bool(sol.feasible),
    )


def format_grasp(g: Grasp, model: HandModel, cfg: Config, x0=None) -> str:
    """``jaxmanip grasp``'s report of the grasp ``g`` of ``cfg`` (as the user wrote it: whether
    it gives ``task.init_position`` is said); ``x0`` (3,): the object's resolved initial
    position (:class:`jaxmanip.planning.task.Task`'s), resolved here when not given. Host-side."""
    deg = np.rad2deg(g.q)
    given = cfg.task.init_position is not None
    if x0 is None:
        x0 = resolve_task(cfg, model).task.init_position
    if x0 is None:  # resolve_task sets it or raises ConfigError
        raise JaxmanipError(f"{cfg.path}: task.init_position left unresolved by resolve_task")
    lines = [
        f"initial grasp  ({cfg.path})",
        f"hand: {model.urdf_path}",
        f"object centre [m]: ({', '.join(f'{v:+.5f}' for v in x0)})  "
        + (
            "(task.init_position)"
            if given
            else "(from the grasp solve: task.init_position left out)"
        ),
        f"IK residual (RMS): {g.ik_residual:.2e}",
        "",
    ]
    lines.append("joint angles [deg]:")
    for i, idx in enumerate(model.finger_joints):
        lines.append(
            f"  finger {i + 1}: " + "  ".join(f"{model.joint_names[j]}={deg[j]:8.3f}" for j in idx)
        )
    lines.append("")
    lines.append(
        "contacts (palm frame)    point on object [m]            plate (u, v) [m]    half size      gap [m]"
    )
    for i in range(model.n_fingers):
        c, uv, h = g.contacts.point[i], g.contacts.uv[i], g.plate_half[i]
        lines.append(
            f"  finger {i + 1}: ({c[0]:+.4f}, {c[1]:+.4f}, {c[2]:+.4f})   ({uv[0]:+.4f}, {uv[1]:+.4f})"
            f"    ({h[0]:.3f}, {h[1]:.3f})   {g.contacts.gap[i]:+.1e}"
        )
    lines.append("")
    lines.append(
        "holding forces           contact frame (x, y, z) [N]    palm frame [N]              cone margin [N]"
    )
    for i in range(model.n_fingers):
        f, fw = g.force[i], g.force_world[i]
        lines.append(
            f"  finger {i + 1}: ({f[0]:+.3f}, {f[1]:+.3f}, {f[2]:+.3f})   ({fw[0]:+.3f}, {fw[1]:+.3f}, {fw[2]:+.3f})"
            f"   {g.margin[i]:+.3f}"
        )
    lines.append(
        f"  sum of forces [N]: ({', '.join(f'{x:+.3f}' for x in g.force_world.sum(0))})  "
        f"weight: {cfg.object.mass * float(np.linalg.norm(cfg.world.gravity)):.3f} N"
    )
    lines.append("")
    source = "the config's hand.effort" if cfg.hand.effort is not None else "the URDF"
    lines.append(f"joint torques [N m] (g_H + J^T f), limits from {source}:")
    for i, idx in enumerate(model.finger_joints):
        lines.append(
            f"  finger {i + 1}: " + "  ".join(f"{g.tau[j]:+.4f}/{model.effort[j]:g}" for j in idx)
        )
    lines.append("")
    lines.append(
        f"force solve: residual {g.residual:.2e}, {'FEASIBLE: the object is held' if g.feasible else 'INFEASIBLE'}"
    )
    return "\n".join(lines)
