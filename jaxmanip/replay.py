"""Replay of a plan in MuJoCo, an independent physics engine (host only; needs the ``sim`` extra).

The simulated system is built from the plan's own model (``meta.model``: the hand's URDF text,
the object's radii and mass, friction, gravity), so a plan replays anywhere. The object is a
free body with a solid-ellipsoid geom and inertia; the plates (the URDF's collision boxes)
collide with the object only. The hand is driven as a robot would drive it:

    tau = tau_plan(t) + kp (q*(t) - q) + kd (qd*(t) - qd)

with ``tau_plan`` the plan's torques (linear in time between samples, at an edge boundary the
next edge's), ``q*`` the cubic Hermite interpolant of the plan's ``q`` and ``qd``, and
``kd = 2 sqrt(kp M_ii)`` (critical damping of each joint's own inertia at the first sample).
Both terms are MuJoCo actuators (a motor carrying ``tau_plan + kd qd*``, a position servo with
gain ``kp`` and velocity gain ``kd``), so ``implicitfast`` integrates the damping implicitly and
MuJoCo clamps each joint's total actuator torque to its URDF effort, as a motor would; the torque
the controller asked for is reported beside the efforts. Feedforward alone has no stiffness
(the object drops); feedback alone fights the contact forces (NOTES.md).

Sliding contacts. MuJoCo's (complementarity) friction on a contact planned to slide chattered in
every setting tried (NOTES.md): a contact that slides at a speed set by the fingers, not by the
forces, has no stable solution of MuJoCo's soft constraint. So, during an edge in which a finger
is planned to slide, its plate-object contact is made frictionless (condim 1: MuJoCo still
solves the normal force) and Coulomb friction is applied explicitly,
``f_t = -mu f_n v_t / sqrt(|v_t|^2 + v_eps^2)`` with ``f_n`` MuJoCo's normal force (previous
step) and ``v_t`` the simulated slip of the object relative to the finger, as an equal and
opposite pair on the object and the finger at the contact point (``mj_applyFT``). It is the
regularised Coulomb law of eq. 7; with ``v_eps`` small against the planned slip speeds it is
the plan's model. Rolling contacts use MuJoCo's own elliptic-cone friction.

Settings (``[replay]``): timestep, gains, contact softness and tolerances; ``ccd_tolerance``
must be tight (1e-10): at MuJoCo's default the normal of a near-zero-penetration
plate-ellipsoid contact was 24 deg off (NOTES.md).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from .errors import JaxmanipError

# --------------------------------------------------------------------------------------------
# Perturbations
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Perturbation:
    """Model error applied in the simulator only (the plan is not changed).

    friction, mass, radii: factors on the model's mu, the object's mass (and inertia) and its
      semi-axes (the object is re-seated on the plates, see :func:`initial_state`);
    torque_noise: s, each joint's torque is multiplied by ``(1 + s xi_j)``, ``xi_j ~ N(0, 1)``
      drawn once per replay (an actuator's gain error), plus white noise of standard deviation
      ``s |tau_j|`` in every step;
    pose: the object's initial pose offset [m]: a translation of this length and a rotation of
      this arc length on the object's mean radius, in random directions, then re-seated.
    """

    friction: float = 1.0
    mass: float = 1.0
    radii: float = 1.0
    torque_noise: float = 0.0
    pose: float = 0.0

    def is_nominal(self) -> bool:
        return self == Perturbation()

    def spec(self) -> str:
        return ",".join(f"{f.name}={getattr(self, f.name):g}" for f in dataclasses.fields(self))


_FACTORS = ("friction", "mass", "radii")


def parse_perturbation(text: str) -> Perturbation:
    """``"friction=0.8,mass=1.1"`` -> :class:`Perturbation`; JaxmanipError naming the bad item."""
    names = [f.name for f in dataclasses.fields(Perturbation)]
    vals: dict[str, float] = {}
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq:
            raise JaxmanipError(f"--perturb: {item!r}: expected KEY=VALUE")
        if key not in names:
            raise JaxmanipError(
                f"--perturb: unknown key {key!r} (expected one of {', '.join(names)})"
            )
        if key in vals:
            raise JaxmanipError(f"--perturb: {key} given twice")
        try:
            v = float(value)
        except ValueError:
            raise JaxmanipError(
                f"--perturb: {key}: expected a number, got {value.strip()!r}"
            ) from None
        if not math.isfinite(v):
            raise JaxmanipError(f"--perturb: {key}: must be finite, got {value.strip()!r}")
        if key in _FACTORS and v <= 0:
            raise JaxmanipError(f"--perturb: {key}: a factor must be > 0, got {v:g}")
        if key not in _FACTORS and v < 0:
            raise JaxmanipError(f"--perturb: {key}: must be >= 0, got {v:g}")
        vals[key] = v
    return Perturbation(**vals)


def draw_perturbation(settings, rng: np.random.Generator) -> Perturbation:
    """One perturbation drawn uniformly from the ``[replay]`` ranges."""
    s = settings
    u = lambda r: float(rng.uniform(r[0], r[1]))  # noqa: E731
    return Perturbation(
        friction=u(s.robust_friction),
        mass=u(s.robust_mass),
        radii=u(s.robust_radii),
        torque_noise=u(s.robust_torque_noise),
        pose=u(s.robust_pose),
    )


# --------------------------------------------------------------------------------------------
# The MuJoCo model
# --------------------------------------------------------------------------------------------


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise JaxmanipError(
            "replay needs MuJoCo: pip install 'jaxmanip[sim]' (or pip install mujoco)"
        ) from None
    return mujoco


@dataclasses.dataclass
class SimModel:
    """The compiled MuJoCo model and the indices replay needs (F fingers, J joints)."""

    m: Any  # mujoco.MjModel (mujoco ships no type information)
    plate_geom: np.ndarray  # (F,) geom ids of the plates, in finger order
    finger_body: np.ndarray  # (F,) body ids of the plates' links
    object_body: int
    object_geom: int
    hand_qpos: np.ndarray  # (J,) qpos addresses of the hand joints, in the plan's joint order
    hand_dof: np.ndarray  # (J,) dof addresses
    object_qpos: int  # free joint: pos (3), quat w x y z (4)
    object_dof: int  # free joint: v (3, world), omega (3, body frame)
    effort: np.ndarray  # (J,)
    kp: np.ndarray  # (J,)
    kd: np.ndarray  # (J,)
    radii: np.ndarray  # (3,) simulated semi-axes
    mass: float
    mu: float


def _inertia64(radii: np.ndarray, mass: float) -> np.ndarray:
    """(3, 3) :func:`jaxmanip.ellipsoid.inertia` of the object in float64 whatever the process's
    x64 setting, back as numpy."""
    import jax
    import jax.numpy as jnp

    from . import ellipsoid

    with jax.enable_x64(True):
        return np.asarray(ellipsoid.inertia(jnp.asarray(radii, jnp.float64), mass))


def build_model(plan: dict, settings, perturbation: Perturbation = Perturbation()) -> SimModel:
    """The MuJoCo model of the plan's hand and object under ``perturbation``."""
    mujoco = _mujoco()
    from .planfile import plan_model

    _, hand = plan_model(plan)
    mm = plan["meta"]["model"]
    radii = np.asarray(mm["object_radii"], float) * perturbation.radii
    mass = float(mm["object_mass"]) * perturbation.mass
    mu = float(mm["friction"]) * perturbation.friction
    s = settings
    try:
        spec = mujoco.MjSpec.from_string(mm["urdf_xml"])
    except Exception as e:  # noqa: BLE001 - MuJoCo raises plain ValueError/Exception
        raise JaxmanipError(f"replay: MuJoCo cannot load the plan's URDF: {e}") from None
    spec.option.timestep = s.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = s.impratio
    spec.option.tolerance = s.solver_tolerance
    spec.option.iterations = s.solver_iterations
    spec.option.ccd_tolerance = s.ccd_tolerance
    spec.option.gravity = np.asarray(mm["gravity"], float)
    solref = [s.solref_timeconst, 1.0]
    solimp = [s.solimp_dmin, s.solimp_dmax, s.solimp_width, 0.5, 2.0]

    leaf_names = [hand.link_names[k] for k in hand.leaf]
    plates: dict[str, list[Any]] = {}  # leaf link name -> its mujoco geom specs
    for g in spec.geoms:
        g.contype, g.conaffinity = 2, 0  # plates touch the object only, never each other
        g.condim = 3
        g.priority = 1  # a plate's condim decides its contacts (MuJoCo mixes by max otherwise)
        g.friction = [mu, 0.0, 0.0]
        g.solref, g.solimp = solref, solimp
        plates.setdefault(g.parent.name, []).append(g)
    for k, name in enumerate(leaf_names):
        if len(plates.get(name, [])) != 1:
            raise JaxmanipError(f"replay: leaf link {name!r} must carry exactly one collision box")
        plates[name][0].name = f"plate{k}"

    body = spec.worldbody.add_body(name="object")
    body.add_freejoint(name="object_free")
    body.explicitinertial = True
    body.mass = mass
    body.inertia = np.diag(_inertia64(radii, mass))
    body.ipos = [0.0, 0.0, 0.0]
    og = body.add_geom(name="object_geom", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=radii)
    og.contype, og.conaffinity = 0, 2
    og.condim = 3
    og.friction = [mu, 0.0, 0.0]
    og.solref, og.solimp = solref, solimp
    og.density = 0.0

    for name in hand.joint_names:
        spec.add_actuator(name=f"ff_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    for name in hand.joint_names:
        act = spec.add_actuator(name=f"pd_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    m = spec.compile()

    J = hand.n_joints
    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in hand.joint_names]
    hand_qpos = np.asarray([m.jnt_qposadr[j] for j in jid])
    hand_dof = np.asarray([m.jnt_dofadr[j] for j in jid])
    # Gains: kp per joint, kd = 2 sqrt(kp M_ii) from the hand's mass matrix at the first sample.
    d = mujoco.MjData(m)
    d.qpos[hand_qpos] = plan["q"][0]
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    kp = np.full(J, s.kp)
    kd = 2.0 * np.sqrt(kp * np.diag(M)[hand_dof])
    for j in range(J):
        i = J + j
        m.actuator_gainprm[i, 0] = kp[j]
        m.actuator_biasprm[i, :3] = [0.0, -kp[j], -kd[j]]
    obj_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    ojnt = m.body_jntadr[obj_body]
    return SimModel(
        m=m,
        plate_geom=np.asarray(
            [
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"plate{k}")
                for k in range(len(leaf_names))
            ]
        ),
        finger_body=np.asarray(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in leaf_names]
        ),
        object_body=obj_body,
        object_geom=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object_geom"),
        hand_qpos=hand_qpos,
        hand_dof=hand_dof,
        object_qpos=int(m.jnt_qposadr[ojnt]),
        object_dof=int(m.jnt_dofadr[ojnt]),
        effort=np.asarray(hand.effort, float),
        kp=kp,
        kd=kd,
        radii=radii,
        mass=mass,
        mu=mu,
    )


# --------------------------------------------------------------------------------------------
# Reference trajectory and initial state
# --------------------------------------------------------------------------------------------


def reference(plan: dict, times: np.ndarray):
    """The tracked references at ``times`` (N,): ``q*``, ``qd*`` (N, J) cubic Hermite from the
    plan's q and qd, ``tau`` (N, J) linear, ``edge`` (N,) int. Between two samples of one edge;
    at an edge boundary (its node appears twice) the next edge's samples; after the end, the
    last sample held."""
    t, q, qd, tau = plan["t"], plan["q"], plan["qd"], plan["tau"]
    K = t.shape[0]
    k = np.clip(np.searchsorted(t, times, side="right") - 1, 0, K - 2)
    h = t[k + 1] - t[k]
    h = np.where(h > 0, h, 1.0)
    u = np.clip((times - t[k]) / h, 0.0, 1.0)[:, None]
    hh = h[:, None]
    h00, h10, h01, h11 = (
        2 * u**3 - 3 * u**2 + 1,
        u**3 - 2 * u**2 + u,
        -2 * u**3 + 3 * u**2,
        u**3 - u**2,
    )
    q_ref = h00 * q[k] + h10 * hh * qd[k] + h01 * q[k + 1] + h11 * hh * qd[k + 1]
    d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
    qd_ref = (d00 * q[k] + d01 * q[k + 1]) / hh + d10 * qd[k] + d11 * qd[k + 1]
    tau_ref = (1 - u) * tau[k] + u * tau[k + 1]
    return q_ref, qd_ref, tau_ref, plan["edge"][k]


def _seat(sim: SimModel, d, pos: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The object position nearest ``pos`` (least squares) at which every plate's face plane
    touches the ellipsoid of orientation ``R``: each face gives one linear equation
    ``z_i . x = z_i . c_i + h_i``, ``h_i = |A R^T z_i|`` the support distance."""
    mujoco = _mujoco()
    mujoco.mj_kinematics(sim.m, d)
    rows, rhs = [], []
    A = np.diag(sim.radii)
    for g in sim.plate_geom:
        Rg = d.geom_xmat[g].reshape(3, 3)
        z = Rg[:, 2]
        c = d.geom_xpos[g] + z * sim.m.geom_size[g][2]
        rows.append(z)
        rhs.append(z @ c + np.linalg.norm(A @ R.T @ z))
    N, b = np.asarray(rows), np.asarray(rhs)
    # minimise |x - pos| subject to N x = b (minimum-norm correction)
    return pos + np.linalg.lstsq(N, b - N @ pos, rcond=None)[0]


def initial_state(sim: SimModel, plan: dict, perturbation: Perturbation, rng) -> tuple:
    """(qpos, qvel) at the plan's first sample; under a radii or pose perturbation the object is
    offset (pose) and re-seated so that every plate touches it (hand unchanged)."""
    mujoco = _mujoco()
    m = sim.m
    d = mujoco.MjData(m)
    d.qpos[sim.hand_qpos] = plan["q"][0]
    pos = np.array(plan["object_pos"][0], float)
    R = np.array(plan["object_rot"][0], float)
    if perturbation.pose > 0:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        ang = perturbation.pose / float(np.mean(sim.radii))
        R = _geometry64("so3_exp", axis * ang) @ R
        off = rng.normal(size=3)
        pos = pos + perturbation.pose * off / np.linalg.norm(off)
    if perturbation.pose > 0 or perturbation.radii != 1.0:
        pos = _seat(sim, d, pos, R)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, R.reshape(-1))
    d.qpos[sim.object_qpos : sim.object_qpos + 3] = pos
    d.qpos[sim.object_qpos + 3 : sim.object_qpos + 7] = quat
    d.qvel[:] = 0.0
    d.qvel[sim.hand_dof] = plan["qd"][0]
    return d.qpos.copy(), d.qvel.copy()


# --------------------------------------------------------------------------------------------
# Simulation
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Trace:
    """What one replay recorded, N+1 states at ``time`` (0, dt, ..., N dt); F fingers, J joints.

    object_pos (N+1, 3), object_rot (N+1, 3, 3), q (N+1, J); per step (N,): normal_force
    (N, F) [N] and force (N, F, 3) of each plate on the object (MuJoCo's, summed over the pair's
    contacts; for a sliding plate with the explicit friction added), contact_point (N, F, 3)
    (the pair's last contact; NaN without contact), touching (N, F) bool, slip (N, F) tangential slip speed of the object relative to
    the finger at the contact [m/s], torque (N, J) the torque the controller asked for (before
    MuJoCo's effort clamp), edge (N,); and sample (K,) the state index of each plan sample
    (clipped to the last state after a drop: mask samples with ``t > time[-1]``). Step n's
    forces act between states n and n + 1, so the final state has none of its own.
    """

    time: np.ndarray
    object_pos: np.ndarray
    object_rot: np.ndarray
    q: np.ndarray
    normal_force: np.ndarray
    force: np.ndarray
    contact_point: np.ndarray
    touching: np.ndarray
    slip: np.ndarray
    torque: np.ndarray
    edge: np.ndarray
    sample: np.ndarray
    dropped_at: float | None
    wall_s: float


def simulate(
    sim: SimModel, plan: dict, settings, perturbation: Perturbation = Perturbation(), seed: int = 0
) -> Trace:
    """Run the plan in ``sim`` under ``perturbation`` (deterministic for a seed)."""
    mujoco = _mujoco()
    s = settings
    m = sim.m
    rng = np.random.default_rng(seed)
    t_end = float(plan["t"][-1])
    dt = float(m.opt.timestep)
    N = int(math.ceil(t_end / dt - 1e-9))
    times = np.arange(N + 1) * dt
    q_ref, qd_ref, tau_ref, edge = reference(plan, times)
    J, F = len(sim.hand_dof), len(sim.plate_geom)
    gain = 1.0 + perturbation.torque_noise * rng.normal(size=J)
    ff = tau_ref * gain + perturbation.torque_noise * np.abs(tau_ref) * rng.normal(
        size=tau_ref.shape
    )
    ctrl = np.concatenate([ff + sim.kd * qd_ref, q_ref], axis=1)  # (N+1, 2J)
    sliding_mode = np.asarray(plan["mode"], bool)  # (E, F)
    x_plan = _interp_positions(plan, times)

    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = initial_state(sim, plan, perturbation, rng)
    mujoco.mj_forward(m, d)

    pos = np.zeros((N + 1, 3))
    quat = np.zeros((N + 1, 4))
    qs = np.zeros((N + 1, J))
    fn = np.zeros((N, F))
    fvec = np.zeros((N, F, 3))
    cpt = np.full((N, F, 3), np.nan)
    touching = np.zeros((N, F), bool)
    slip = np.zeros((N, F))
    torque = np.zeros((N, J))
    oq = sim.object_qpos
    pos[0], quat[0], qs[0] = d.qpos[oq : oq + 3], d.qpos[oq + 3 : oq + 7], d.qpos[sim.hand_qpos]
    finger_of_geom = {int(g): i for i, g in enumerate(sim.plate_geom)}
    ogeom, obody = sim.object_geom, sim.object_body
    jac_o, jac_f = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    f6 = np.zeros(6)
    last_fn = np.zeros(F)
    cur_edge = -1
    slides = np.zeros(F, bool)
    v_eps = s.slip_regularisation
    dropped_at = None
    t0 = time.perf_counter()
    n_done = N
    try:
        for n in range(N):
            e = int(edge[n])
            if e != cur_edge:
                cur_edge = e
                slides = sliding_mode[e]
                for i in range(F):
                    m.geom_condim[sim.plate_geom[i]] = 1 if slides[i] else 3
            # contacts of the current state: forces, slip, and the explicit friction of sliding plates
            d.qfrc_applied[:] = 0.0
            for ci in range(d.ncon):
                con = d.contact[ci]
                g1, g2 = int(con.geom1), int(con.geom2)
                if g1 == ogeom and g2 in finger_of_geom:
                    i, sign = finger_of_geom[g2], -1.0
                elif g2 == ogeom and g1 in finger_of_geom:
                    i, sign = finger_of_geom[g1], 1.0
                else:
                    continue
                mujoco.mj_contactForce(m, d, ci, f6)
                frame = con.frame.reshape(3, 3)
                f_obj = sign * (frame.T @ f6[:3])  # force of the plate on the object
                normal = sign * frame[0]  # into the object
                p = con.pos.copy()
                mujoco.mj_jac(m, d, jac_o, None, p, obody)
                mujoco.mj_jac(m, d, jac_f, None, p, sim.finger_body[i])
                v = (jac_o - jac_f) @ d.qvel
                vt = v - (v @ normal) * normal
                speed = float(np.linalg.norm(vt))
                touching[n, i] = True
                fn[n, i] += f6[0]
                fvec[n, i] += f_obj
                cpt[n, i] = p
                slip[n, i] = max(slip[n, i], speed)
                if slides[i] and last_fn[i] > 0:
                    ft = -sim.mu * last_fn[i] * vt / math.sqrt(speed * speed + v_eps * v_eps)
                    fvec[n, i] += ft
                    mujoco.mj_applyFT(m, d, ft, np.zeros(3), p, obody, d.qfrc_applied)
                    mujoco.mj_applyFT(
                        m, d, -ft, np.zeros(3), p, int(sim.finger_body[i]), d.qfrc_applied
                    )
            last_fn = fn[n].copy()
            d.ctrl[:] = ctrl[n]
            mujoco.mj_step(m, d)
            torque[n] = d.actuator_force[:J] + d.actuator_force[J:]
            pos[n + 1], quat[n + 1] = d.qpos[oq : oq + 3], d.qpos[oq + 3 : oq + 7]
            qs[n + 1] = d.qpos[sim.hand_qpos]
            if (
                not np.all(np.isfinite(pos[n + 1]))
                or np.linalg.norm(pos[n + 1] - x_plan[n + 1]) > s.drop_distance
            ):
                dropped_at = (n + 1) * dt
                n_done = n + 1
                break
    finally:
        for i in range(F):  # leave the model as built
            m.geom_condim[sim.plate_geom[i]] = 3
    wall = time.perf_counter() - t0
    rot = np.zeros((n_done + 1, 9))
    for k in range(n_done + 1):
        mujoco.mju_quat2Mat(rot[k], quat[k])
    sample = np.minimum(np.rint(plan["t"] / dt).astype(int), n_done)
    return Trace(
        time=times[: n_done + 1],
        object_pos=pos[: n_done + 1],
        object_rot=rot.reshape(-1, 3, 3),
        q=qs[: n_done + 1],
        normal_force=fn[:n_done],
        force=fvec[:n_done],
        contact_point=cpt[:n_done],
        touching=touching[:n_done],
        slip=slip[:n_done],
        torque=torque[:n_done],
        edge=edge[:n_done],
        sample=sample,
        dropped_at=dropped_at,
        wall_s=wall,
    )


def _interp_positions(plan: dict, times: np.ndarray) -> np.ndarray:
    t, x = plan["t"], plan["object_pos"]
    return np.stack([np.interp(times, t, x[:, a]) for a in range(3)], axis=1)


def plan_slip(sim: SimModel, plan: dict) -> np.ndarray:
    """(K, F) the plan's own tangential slip speed of the object relative to each finger at its
    contact point [m/s], from MuJoCo's kinematics of the planned states (object velocity by
    the plan check's differences within each edge): the sliding the plan asks for."""
    mujoco = _mujoco()
    from .check import angular_velocity, sample_derivative

    m = sim.m
    d = mujoco.MjData(m)
    t, edge = plan["t"], plan["edge"]
    x, R = plan["object_pos"], plan["object_rot"]
    v, w = sample_derivative(x, t, edge), angular_velocity(R, t, edge)
    K, F = plan["contact_point"].shape[:2]
    out = np.zeros((K, F))
    jac_o, jac_f = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    quat = np.zeros(4)
    oq, od = sim.object_qpos, sim.object_dof
    for k in range(K):
        d.qpos[sim.hand_qpos] = plan["q"][k]
        mujoco.mju_mat2Quat(quat, R[k].reshape(-1))
        d.qpos[oq : oq + 3], d.qpos[oq + 3 : oq + 7] = x[k], quat
        d.qvel[:] = 0.0
        d.qvel[sim.hand_dof] = plan["qd"][k]
        d.qvel[od : od + 3], d.qvel[od + 3 : od + 6] = v[k], R[k].T @ w[k]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        for i in range(F):
            p = plan["contact_point"][k, i]
            n = plan["contact_normal"][k, i]
            mujoco.mj_jac(m, d, jac_o, None, p, sim.object_body)
            mujoco.mj_jac(m, d, jac_f, None, p, int(sim.finger_body[i]))
            vr = (jac_o - jac_f) @ d.qvel
            out[k, i] = np.linalg.norm(vr - (vr @ n) * n)
    return out


# --------------------------------------------------------------------------------------------
# Figures of a replay
# --------------------------------------------------------------------------------------------


def _geometry64(name: str, *args) -> np.ndarray:
    """``jaxmanip.geometry.<name>(*args)`` on host arrays, in float64 whatever the process's x64
    setting (as check_plan does), back as numpy."""
    import jax

    from . import geometry

    with jax.enable_x64(True):
        return np.asarray(getattr(geometry, name)(*(np.asarray(a, np.float64) for a in args)))


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """(K,) angle of Ra^T Rb [deg] (geometry.rotation_angle: accurate near 0 and pi)."""
    return np.degrees(_geometry64("rotation_angle", Ra, Rb))


def errors(plan: dict, trace: Trace) -> dict:
    """Per plan sample (K,): object position error [m] and orientation error [deg] of the
    simulated object against the plan (NaN after a drop), and per (K, F) the simulated and planned
    normal forces [N]."""
    k = trace.sample
    n_states = trace.object_pos.shape[0]
    alive = plan["t"] <= trace.time[-1] + 1e-12
    ks = np.minimum(k, n_states - 1)
    pos = np.linalg.norm(trace.object_pos[ks] - plan["object_pos"], axis=1)
    rot = _angle_deg(trace.object_rot[ks], plan["object_rot"])
    pos[~alive], rot[~alive] = np.nan, np.nan
    kf = np.clip(k, 0, max(trace.normal_force.shape[0] - 1, 0))
    fn_plan = np.einsum("kfa,kfa->kf", plan["contact_force"], plan["contact_normal"])
    fn_sim = trace.normal_force[kf] if trace.normal_force.shape[0] else np.zeros_like(fn_plan)
    return {"pos": pos, "rot": rot, "fn_sim": fn_sim, "fn_plan": fn_plan, "alive": alive}


def _finite_max(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.max(x)) if x.size else float("nan")


def _worst_median(rel: np.ndarray) -> float:
    """The largest per-finger median of (K, F) relative errors (NaN ignored)."""
    med = [np.median(c[np.isfinite(c)]) for c in rel.T if np.isfinite(c).any()]
    return float(max(med)) if med else float("nan")


def evaluate(plan: dict, trace: Trace, sim: SimModel, settings, plan_slip_speed=None) -> dict:
    """The replay's figures, per edge and at the goal (JSON-ready), and whether they are within
    the ``[replay]`` tolerances (``within``, with the ``failures`` named).

    Normal-force error: ``|f_sim - f_plan| / max(f_plan, f_floor)`` per (sample, finger),
    ``f_floor`` a tenth of the plan's median normal force (so that samples near zero force do
    not dominate a relative figure); ``force_err_median``
    is the worst finger's median, ``force_err_p90`` the 90th percentile over all. Slip: the
    simulated slip distance of each contact (integral of its tangential slip speed), while it is
    planned rolling, and while it is planned sliding beside the plan's own.
    """
    s = settings
    err = errors(plan, trace)
    dt = float(sim.m.opt.timestep)
    mode = np.asarray(plan["mode"], bool)
    E, F = mode.shape
    ps = plan_slip(sim, plan) if plan_slip_speed is None else plan_slip_speed
    floor = 0.1 * float(np.median(err["fn_plan"]))
    rel = np.abs(err["fn_sim"] - err["fn_plan"]) / np.maximum(err["fn_plan"], floor)
    rel[~err["alive"]] = np.nan
    ratio = np.abs(trace.torque) / sim.effort[None, :]
    edges: list[dict[str, Any]] = []
    for e in range(E):
        ks = np.nonzero(plan["edge"] == e)[0]
        steps = trace.edge == e
        t_e = plan["t"][ks]
        # None where the contact is not in that mode on this edge
        slip_roll: list[float | None] = []
        slip_sim: list[float | None] = []
        slip_plan: list[float | None] = []
        for i in range(F):
            dist = float(np.sum(trace.slip[steps, i]) * dt)
            planned = float(np.trapezoid(ps[ks, i], t_e)) if ks.size > 1 else 0.0
            if mode[e, i]:
                slip_roll.append(None)
                slip_sim.append(dist)
                slip_plan.append(planned)
            else:
                slip_roll.append(dist)
                slip_sim.append(None)
                slip_plan.append(None)
        lost = (~trace.touching[steps]).mean(axis=0) if steps.any() else np.zeros(F)
        edges.append(
            {
                "edge": e,
                "mode": "".join("S" if x else "R" for x in mode[e]),
                "pos_err_max": _finite_max(err["pos"][ks]),
                "pos_err_final": float(err["pos"][ks[-1]]),
                "rot_err_max_deg": _finite_max(err["rot"][ks]),
                "rot_err_final_deg": float(err["rot"][ks[-1]]),
                "force_err_median": float(np.nanmedian(rel[ks]))
                if np.isfinite(rel[ks]).any()
                else float("nan"),
                "slip_rolling": slip_roll,
                "slip_sliding": slip_sim,
                "slip_sliding_plan": slip_plan,
                "contact_lost": [float(x) for x in lost],
                "torque_ratio_max": _finite_max(ratio[steps]) if steps.any() else float("nan"),
            }
        )
    finite = rel[np.isfinite(rel)]
    out = {
        "pos_err_final": float(err["pos"][-1]),
        "rot_err_final_deg": float(err["rot"][-1]),
        "pos_err_max": _finite_max(err["pos"]),
        "rot_err_max_deg": _finite_max(err["rot"]),
        "force_err_median": _worst_median(rel),
        "force_err_p90": float(np.percentile(finite, 90)) if finite.size else float("nan"),
        "slip_rolling_max": max(
            [x for ed in edges for x in ed["slip_rolling"] if x is not None] or [0.0]
        ),
        "contact_lost": [float(x) for x in (~trace.touching).mean(axis=0)],
        "dropped": trace.dropped_at is not None,
        "dropped_at": trace.dropped_at,
        "torque_ratio_max": _finite_max(ratio),
        "saturated_steps": float(np.mean(np.any(ratio > 1.0, axis=1))) if ratio.size else 0.0,
        "plan_duration_s": float(plan["t"][-1]),
        "wall_s": trace.wall_s,
        "edges": edges,
    }
    failures = []
    if out["dropped"]:
        failures.append(f"dropped at t = {trace.dropped_at:.3f} s")
    elif not out["pos_err_final"] <= s.pos_tol:
        failures.append(
            f"final position error {out['pos_err_final'] * 1e3:.2f} mm > {s.pos_tol * 1e3:g} mm"
        )
    if not out["dropped"] and not out["rot_err_final_deg"] <= s.rot_tol_deg:
        failures.append(
            f"final orientation error {out['rot_err_final_deg']:.2f} deg > {s.rot_tol_deg:g} deg"
        )
    if not out["force_err_median"] <= s.force_tol:
        failures.append(
            f"normal-force error {100 * out['force_err_median']:.1f} % median > {100 * s.force_tol:g} %"
        )
    if not out["torque_ratio_max"] <= s.effort_tol:
        failures.append(f"torque {out['torque_ratio_max']:.2f} x effort > {s.effort_tol:g}")
    out["within"] = not failures
    out["failures"] = failures
    out["within_robust"] = (
        not out["dropped"]
        and out["pos_err_final"] <= s.robust_pos_tol
        and out["rot_err_final_deg"] <= s.robust_rot_tol_deg
    )
    return out


def series(plan: dict, trace: Trace) -> dict:
    """The replay at the plan's K samples, JSON-ready (for figures): ``t`` (K,), object
    position error [m] and orientation error [deg] (K,), simulated and planned normal forces
    (K, F) [N], simulated slip speed (K, F) [m/s], touching (K, F); NaN after a drop."""
    err = errors(plan, trace)
    kf = np.clip(trace.sample, 0, max(trace.slip.shape[0] - 1, 0))

    def lst(a):  # NaN -> None (JSON null)
        a = np.asarray(a, float)
        out = a.astype(object)
        out[~np.isfinite(a)] = None
        return out.tolist()

    alive = err["alive"][:, None]
    return {
        "t": plan["t"].tolist(),
        "edge": plan["edge"].tolist(),
        "pos_err": lst(err["pos"]),
        "rot_err_deg": lst(err["rot"]),
        "fn_sim": lst(np.where(alive, err["fn_sim"], np.nan)),
        "fn_plan": lst(err["fn_plan"]),
        "slip": lst(np.where(alive, trace.slip[kf], np.nan)),
        "touching": np.where(alive, trace.touching[kf], False).tolist(),
    }


def replay(plan: dict, settings=None, perturbation: Perturbation = Perturbation(), seed: int = 0):
    """Replay ``plan`` (a :func:`~jaxmanip.planfile.read_plan` dict) in MuJoCo.

    ``settings``: a :class:`~jaxmanip.config.ReplaySection` (default: the plan's own config's).
    Returns ``(report, trace)``: :func:`evaluate`'s mapping (plus ``perturbation`` and ``seed``)
    and the :class:`Trace`. Deterministic for a seed (the seed draws the torque noise and the
    pose offset).

    Host-side (numpy and Python; not traceable).
    """
    if settings is None:
        from .planfile import plan_model

        settings = plan_model(plan)[0].replay
    sim = build_model(plan, settings, perturbation)
    trace = simulate(sim, plan, settings, perturbation, seed)
    report = evaluate(plan, trace, sim, settings)
    report["series"] = series(plan, trace)
    report["perturbation"] = dataclasses.asdict(perturbation)
    report["seed"] = seed
    return report, trace


def robustness(plan: dict, settings, n: int, seed: int = 0, on_run=None) -> dict:
    """``n`` replays under perturbations drawn from the ``[replay]`` ranges (run ``r`` uses
    ``numpy.random.default_rng([seed, r])``): the fraction within the robust tolerances and the
    worst run (largest final position error; a drop is worst)."""
    runs = []
    for r in range(n):
        rng = np.random.default_rng([seed, r])
        pert = draw_perturbation(settings, rng)
        rep, _ = replay(plan, settings, pert, seed=int(rng.integers(2**31)))
        row = summary(rep)
        row["perturbation"] = rep["perturbation"]
        row["within_robust"] = rep["within_robust"]
        runs.append(row)
        if on_run is not None:
            on_run(r, row)
    key = lambda row: (row["dropped"], np.nan_to_num(row["pos_err_final"], nan=np.inf))  # noqa: E731
    worst = max(runs, key=key) if runs else None
    return {
        "runs": runs,
        "n": n,
        "seed": seed,
        "within": int(sum(r["within_robust"] for r in runs)),
        "fraction": float(np.mean([r["within_robust"] for r in runs])) if runs else float("nan"),
        "worst": worst,
        "tolerance": {"pos": settings.robust_pos_tol, "rot_deg": settings.robust_rot_tol_deg},
    }


_SUMMARY_KEYS = (
    "within",
    "failures",
    "pos_err_final",
    "rot_err_final_deg",
    "pos_err_max",
    "rot_err_max_deg",
    "force_err_median",
    "dropped",
    "torque_ratio_max",
    "wall_s",
)


def summary(rep: dict) -> dict:
    """The headline figures of a replay report (what a sweep record and a robustness run
    keep): verdict, failures, goal and worst errors, force agreement, drop, torque, wall time."""
    return {k: rep[k] for k in _SUMMARY_KEYS}


def format_report(rep: dict) -> str:
    """The one-line summary of a replay."""
    verdict = (
        "within tolerance"
        if rep["within"]
        else "OUTSIDE tolerance (" + "; ".join(rep["failures"]) + ")"
    )
    lost = 100 * max(rep["contact_lost"]) if rep["contact_lost"] else 0.0
    return (
        f"replay: {verdict} | goal {rep['pos_err_final'] * 1e3:.3f} mm / {rep['rot_err_final_deg']:.3f} deg "
        f"(max {rep['pos_err_max'] * 1e3:.3f} mm / {rep['rot_err_max_deg']:.3f} deg), normal forces "
        f"{100 * rep['force_err_median']:.2f} % median ({100 * rep['force_err_p90']:.2f} % p90), "
        f"slip while rolling <= {rep['slip_rolling_max'] * 1e3:.3f} mm, contact lost <= {lost:.1f} % "
        f"of steps, torque <= {rep['torque_ratio_max']:.2f} x effort, "
        f"{rep['wall_s']:.2f} s wall for {rep['plan_duration_s']:.2f} s"
    )


def format_edges(rep: dict) -> str:
    """A per-edge table of a replay's figures."""
    lines = [
        "edge mode  pos max/final [mm]  rot max/final [deg]  force med  slip roll [mm]  slide sim/plan [mm]  lost [%]  torque/effort"
    ]
    for ed in rep["edges"]:
        roll = max([x for x in ed["slip_rolling"] if x is not None] or [0.0])
        slide = (
            ", ".join(
                f"{a * 1e3:.1f}/{b * 1e3:.1f}"
                for a, b in zip(ed["slip_sliding"], ed["slip_sliding_plan"], strict=True)
                if a is not None
            )
            or "-"
        )
        lines.append(
            f"{ed['edge']:>4} {ed['mode']:<4}  {ed['pos_err_max'] * 1e3:8.3f}/{ed['pos_err_final'] * 1e3:<8.3f}  "
            f"{ed['rot_err_max_deg']:8.3f}/{ed['rot_err_final_deg']:<8.3f}  {100 * ed['force_err_median']:7.2f} %  "
            f"{roll * 1e3:12.3f}  {slide:>19}  {100 * max(ed['contact_lost']):7.1f}  {ed['torque_ratio_max']:12.2f}"
        )
    return "\n".join(lines)


def format_robustness(rob: dict) -> str:
    w = rob["worst"]
    tol = rob["tolerance"]
    worst = (
        f"worst: {'DROPPED, ' if w['dropped'] else ''}{w['pos_err_final'] * 1e3:.2f} mm / "
        f"{w['rot_err_final_deg']:.2f} deg under "
        + ",".join(f"{k}={v:.3g}" for k, v in w["perturbation"].items())
        if w
        else "no runs"
    )
    return (
        f"robustness: {rob['within']}/{rob['n']} replays within {tol['pos'] * 1e3:g} mm / "
        f"{tol['rot_deg']:g} deg ({100 * rob['fraction']:.0f} %); {worst}"
    )
