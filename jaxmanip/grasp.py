"""The initial grasp: inverse kinematics of the plates onto the ellipsoid, and its statics.

Each finger's plate is placed so that its face centre touches the configured surface point
(``grasp.azimuth_deg``, ``grasp.elevation_deg``) with its face normal along the inward surface
normal there (Gauss-Newton / Levenberg-Marquardt on all joints at once). The object is then held
against gravity by forces the friction-cone solver finds (minimum torque, eq. 20's integrand).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from . import dynamics, ellipsoid, friction, geometry
from .config import Config
from .contact import ContactState, contact_state, grasp_map, hand_jacobian
from .hand import HandModel, forward_kinematics, plate_frames


def initial_pose(cfg: Config, dtype=jnp.float64):
    """(x_init (3,), R_init (3,3)) of the object, from ``task``."""
    qw = jnp.asarray(cfg.task.init_quaternion, dtype)
    return jnp.asarray(cfg.task.init_position, dtype), geometry.matrix_from_quat_wxyz(
        qw / jnp.linalg.norm(qw)
    )


def goal_pose(cfg: Config, dtype=jnp.float64):
    """(x_goal, R_goal): R_goal = R_init exp(phi k^), x_goal = x_init + translation (section IV)."""
    x0, R0 = initial_pose(cfg, dtype)
    k = jnp.asarray(cfg.task.goal_axis, dtype)
    k = k / jnp.linalg.norm(k)
    phi = math.radians(cfg.task.goal_angle_deg)
    return x0 + jnp.asarray(cfg.task.goal_translation, dtype), R0 @ geometry.so3_exp(k * phi)


def grasp_targets(radii, x_O, R_O, azimuth, elevation):
    """Target contact points (F, 3) and inward normals (F, 3) in {U} from parametric angles [rad]."""
    pts, nin = [], []
    for az, el in zip(azimuth, elevation, strict=True):
        p = ellipsoid.surface_point(radii, az, el)
        n = ellipsoid.outward_normal(radii, p)
        pts.append(x_O + R_O @ p)
        nin.append(-(R_O @ n))
    return jnp.stack(pts), jnp.stack(nin)


@jax.jit
def _ik(model: HandModel, q0, targets, normals, radii, x_O, R_O):
    def residual(q):
        R, p = forward_kinematics(model, q)
        frame, face = plate_frames(model, R, p)
        gap = ellipsoid.distance_to_plane(radii, x_O, R_O, face, frame[:, :, 2])
        # the touch is exact (weight 1e3); the place on the object is matched in least squares
        return jnp.concatenate(
            [1e3 * gap, (face - targets).reshape(-1), (frame[:, :, 2] - normals).reshape(-1)]
        )

    def step(_, q):
        r = residual(q)
        Jr = jax.jacfwd(residual)(q)
        H = Jr.T @ Jr
        lam = 1e-9 + 1e-3 * jnp.trace(H) / H.shape[0] * jnp.minimum(1.0, r @ r)
        dq = jnp.linalg.solve(H + lam * jnp.eye(H.shape[0], dtype=H.dtype), Jr.T @ r)
        return q - dq

    q = jax.lax.fori_loop(0, 60, step, q0)
    r = residual(q)
    return q, jnp.sqrt(jnp.mean(r * r))


def solve_ik(model: HandModel, q0, targets, normals, radii, x_O, R_O):
    """Joint angles (J,) that make every plate touch the ellipsoid (radii, posed at x_O, R_O)
    with its face centre near ``targets`` (F,3) and its face normal near ``normals`` (F,3);
    also the RMS residual."""
    return _ik(model, q0, targets, normals, radii, x_O, R_O)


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
    from ._pytree import replace
    from .reachable import solver_settings

    return replace(solver_settings(cfg), early_exit=False)


def initial_grasp(cfg: Config, model: HandModel) -> Grasp:
    dt = jnp.float64
    radii = jnp.asarray(cfg.object.radii, dt)
    x0, R0 = initial_pose(cfg, dt)
    az = jnp.deg2rad(jnp.asarray(cfg.grasp.azimuth_deg, dt))
    el = jnp.deg2rad(jnp.asarray(cfg.grasp.elevation_deg, dt))
    targets, normals = grasp_targets(radii, x0, R0, az, el)
    q0 = jnp.deg2rad(jnp.asarray(cfg.grasp.q_guess_deg, dt))
    q, ik_res = solve_ik(model, q0, targets, normals, radii, x0, R0)
    cs = contact_state(model, radii, q, x0, R0)
    G = grasp_map(cs.point, cs.frame, x0)
    Jc = hand_jacobian(model, cs)
    g = jnp.asarray(cfg.world.gravity, dt)
    I_body = ellipsoid.inertia(radii, cfg.object.mass)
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
        plate_half=np.asarray(model.plate_size)[:, :2] / 2,
        force=f,
        force_world=fw,
        margin=np.asarray(sol.margin),
        tau=np.asarray(sol.tau),
        gravity_tau=np.asarray(gH),
        residual=float(sol.residual),
        feasible=bool(sol.feasible),
    )


def format_grasp(g: Grasp, model: HandModel, cfg: Config) -> str:
    deg = np.rad2deg(g.q)
    lines = [
        f"initial grasp  ({cfg.path})",
        f"hand: {model.urdf_path}",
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
        f"weight: {cfg.object.mass * 9.81:.3f} N"
    )
    lines.append("")
    lines.append("joint torques [N m] (g_H + J^T f), limits from the URDF:")
    for i, idx in enumerate(model.finger_joints):
        lines.append(
            f"  finger {i + 1}: " + "  ".join(f"{g.tau[j]:+.4f}/{model.effort[j]:g}" for j in idx)
        )
    lines.append("")
    lines.append(
        f"force solve: residual {g.residual:.2e}, {'FEASIBLE: the object is held' if g.feasible else 'INFEASIBLE'}"
    )
    return "\n".join(lines)
